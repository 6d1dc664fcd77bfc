"""PQN (Gallici et al. 2024, "Simplifying Deep Temporal Difference Learning"): Q-learning with
lambda-returns over many parallel envs, no replay buffer and no target network.

One learning round of a lane, after `train_frequency` steps of its `num_envs` envs:

    G_t = r_t + gamma (1 - terminated_t) [(1 - lambda) max_a Q(s'_t, a) + lambda G_{t+1}]

backwards over the rollout (`lambda_returns`; where an episode ends or the rollout does, G_{t+1}
is replaced by max_a Q(s'_t, a): a time limit bootstraps, a termination does not), then `epochs`
shuffled passes of `minibatches` gradient steps on (Q(s_t, a_t) - G_t)^2 / 2. The network is an
MLP with LayerNorm, which is what keeps bootstrapping from its own, moving, estimates stable.

`PQNAgent` speaks the DQN's protocol (`observe` each env step, `update_target` then
`gradient_steps` x `update` each round), so the compiled deep loop (`qlearn.training.deep_loop`,
one program over seeds and grid points), the host loop, run folders, checkpoints and greedy
evaluation drive it unchanged. Its "target" is the rollout's lambda-returns: `update_target`
computes them once per round, with the epochs' shuffles, and the gradient steps read them.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

import qlearn.agents.td as td
from qlearn.agents.base import Transition
from qlearn.agents.dqn import DQNAgent, DQNState
from qlearn.agents.pqn_config import validate_pqn


def lambda_returns(reward, terminated, continues, next_value, gamma, lam):
    """[T, ...] the lambda-returns of a rollout, computed backwards (a reverse `lax.scan`).

        G_t = r_t + gamma (1 - terminated_t) [(1 - lam) v_t + lam G_{t+1}]  where continues_t,
        G_t = r_t + gamma (1 - terminated_t) v_t                              elsewhere,

    with v_t = max_a Q(s'_t, a) the value of the step's next state (its final observation where
    the episode ended).

    Args:
        reward, next_value: [T, ...] float32. terminated: [T, ...] bool, no bootstrap from s'_t.
        continues: [T, ...] bool, step t + 1 continues step t's episode inside the rollout (False
            where the episode ended, terminated or truncated, and at the rollout's last step).
        gamma, lam: the discount and lambda (may be traced).
    """
    def backward(later, step):
        r, term, cont, value = step
        bootstrap = jnp.where(cont, (1.0 - lam) * value + lam * later, value)
        g = r + gamma * (1.0 - term.astype(jnp.float32)) * bootstrap
        return g, g

    _, returns = jax.lax.scan(backward, jnp.zeros_like(reward[-1]), (reward, terminated, continues, next_value),
                              reverse=True)
    return returns


@struct.dataclass
class Rollout:
    """The latest rollout of a lane and what its learning round reads.

    Attributes:
        transitions: [T, E] the rollout's transitions, row t the envs' step t.
        cursor: int32 the row the next live step goes to (steps of an idle lane are not kept).
        filled: int32 rows of the rollout the round learns from (the cursor when it began).
        targets: [T, E] float32 the lambda-returns of the rollout.
        order: [epochs, T * E] int32 each epoch's shuffle of the rollout's transitions.
    """

    transitions: Transition
    cursor: jax.Array
    filled: jax.Array
    targets: jax.Array
    order: jax.Array


@dataclasses.dataclass(frozen=True, eq=False)
class PQNAgent(DQNAgent):
    """A PQN agent (see the module docstring); `config` is a `PQNConfig`, numbers live in its
    `DQNState` (whose `buffer` holds the `Rollout`; it keeps no target parameters)."""

    rule: str = "pqn"

    def __post_init__(self):
        validate_pqn(self.config)
        super().__post_init__()

    @property
    def update_noise_size(self) -> int:
        """Uniforms a gradient step takes: none (the round's shuffles come from the state's key)."""
        return 0

    def init(self, key: jax.Array, spec=None, numbers=None) -> DQNState:
        """Fresh network weights, an empty rollout, counters at zero."""
        state = super().init(key, spec, numbers)
        c = self.config
        rows = lambda x: jnp.zeros((c.train_frequency, *x.shape), x.dtype)  # noqa: E731
        rollout = Rollout(transitions=jax.tree.map(rows, state.recent), cursor=jnp.int32(0), filled=jnp.int32(0),
                          targets=jnp.zeros((c.train_frequency, c.num_envs), jnp.float32),
                          order=jnp.zeros((c.epochs, c.kept_transitions()), jnp.int32))
        return state.replace(buffer=rollout, target_params=None)

    def observe(self, state: DQNState, t: Transition) -> DQNState:
        """Keep the [E] transitions of one step as the rollout's next row (an idle lane's are
        written where the next live step will overwrite them) and count them."""
        live = t.mask[0] > 0
        rollout = state.buffer
        row = jnp.minimum(rollout.cursor, self.config.train_frequency - 1)
        transitions = jax.tree.map(lambda rows, x: rows.at[row].set(x), rollout.transitions, t)
        rollout = rollout.replace(transitions=transitions, cursor=rollout.cursor + live.astype(jnp.int32))
        return super().observe(state, t).replace(buffer=rollout)

    def update_target(self, state: DQNState) -> DQNState:
        """Begin a learning round: the rollout's lambda-returns (`lambda_returns`, under the
        current network) and each epoch's shuffle; the next rollout starts at row 0."""
        rollout, c = state.buffer, self.config
        t = rollout.transitions
        next_q = self.q_values(state.params, t.next_obs.reshape(-1, *t.next_obs.shape[2:]))
        next_value = jnp.max(next_q, axis=-1).reshape(t.reward.shape)
        rows = jnp.arange(c.train_frequency)[:, None]
        continues = ~(t.terminated | t.truncated) & (rows + 1 < rollout.cursor)
        targets = lambda_returns(t.reward * c.reward_scale, t.terminated, continues, next_value,
                                 state.gamma(state.step, state.episode), c.td_lambda)
        key, shuffle_key = jax.random.split(jax.random.wrap_key_data(state.key_data))
        order = jax.vmap(lambda k: jax.random.permutation(k, c.kept_transitions()))(
            jax.random.split(shuffle_key, c.epochs)).astype(jnp.int32)
        rollout = rollout.replace(targets=jax.lax.stop_gradient(targets), order=order, filled=rollout.cursor,
                                  cursor=jnp.int32(0))
        return state.replace(buffer=rollout, key_data=jax.random.key_data(key))

    def update(self, state: DQNState, active, u=None) -> DQNState:
        """One gradient step: minibatch `updates mod minibatches` of this round's epoch, (Q(s, a) -
        G)^2 / 2 on its transitions (`td.td_loss` with the config's loss), when `ready`."""
        del u
        rollout, c = state.buffer, self.config
        step_in_round = state.updates % c.gradient_steps
        size = c.minibatch_size
        index = jax.lax.dynamic_slice(rollout.order[step_in_round // c.minibatches],
                                      ((step_in_round % c.minibatches) * size,), (size,))
        flat = lambda x: x.reshape(-1, *x.shape[2:])[index]  # noqa: E731
        batch = jax.tree.map(flat, rollout.transitions)
        target = flat(rollout.targets)
        kept = (index // c.num_envs < rollout.filled).astype(jnp.float32)  # rows of this round's rollout

        def loss_fn(params):
            return td.td_loss(self.q_values(params, batch.obs), batch.action, target, kept, c.loss)

        (loss, _), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
        return state.replace(**self.gradient_step(state, grads, loss, self.ready(state, active)))
