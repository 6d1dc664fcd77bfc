"""The DQN family (Mnih et al. 2015) and the book's Q-network, as pure functions over one state.

One `DQNAgent` covers them all; its `DQNConfig` switches the parts on and off:

- experience replay (`replay`), uniform or prioritized (`prioritized`, Schaul et al. 2016), with
  importance weights; without replay the agent learns from the latest transitions only;
- a target network (`target_update` env steps between updates, `tau` for Polyak averaging);
- double DQN targets (`double`, van Hasselt et al. 2016), a dueling head (`dueling`);
- n-step returns (`n_step`), Huber or MSE loss, gradient clipping, several parallel envs.

The training loop (`qlearn.training`) drives the agent with three pure functions per lane:

    action = agent.act(state, obs, u)                 # one observation, one uniform
    state = agent.observe(state, transitions)         # [E] transitions of the parallel envs
    state = agent.update(state, active)               # one gradient step (held back until ready)

Terminated is not truncated: the replay buffer keeps both flags, and a target bootstraps from
`next_obs` unless the episode terminated there (`qlearn.agents.td`).

A grid over the numbers (`NUMERIC_FIELDS`, and TrainConfig's gamma and epsilon) trains as one
compiled program: each lane's `DQNState` holds its own (`DQNNumbers`), and the compiled step reads
them there. A grid over any other field is one program per value (`structural_grid`).

Chapter 5's Q-network is this agent with a bias-free linear layer on one-hot states, no replay,
no target network and plain SGD (`q_network_config`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

import qlearn.exploration as exploration
import qlearn.agents.frame_replay as frame_replay
import qlearn.agents.replay as replay_lib
import qlearn.agents.distributional as distributional
import qlearn.agents.td as td
from qlearn.agents.base import Transition
from qlearn.agents.conv_networks import is_stacked_frames
from qlearn.agents.memory import check_dqn_memory
from qlearn.agents.networks import config_network, encode_observations
from qlearn.agents.dqn_config import (  # noqa: F401 (re-exported: their home before the jax-free module)
    LOSSES, NUMERIC_FIELDS, OPTIMIZERS, DQNConfig, point_config, q_network_config, structural_grid, validate_dqn)
from qlearn.errors import QlearnError
from qlearn.schedules import Schedule, as_schedule


def distributional_kind(network) -> str | None:
    """"c51" or "qr" for a built-in distributional network, else None."""
    return getattr(network, "kind", None) if hasattr(network, "distribution") else None


@struct.dataclass
class DQNNumbers:
    """The numeric hyperparameters of a lane, as arrays ([L] stacked for a grid of lanes).

    Attributes:
        learning_rate: float32 the optimiser's step size.
        gamma, epsilon: the discount and exploration rate schedules.
        target_weights: [2] float32 (tau, 1 - tau): the online and target networks' weights in a
            target update, each rounded from double precision (see `td.polyak`).
        target_update: int32 env steps between target updates (0: no target network).
        n_step: int32 steps summed before bootstrapping (read when the agent has an `n_step_window`).
    """

    learning_rate: jax.Array
    gamma: Schedule
    epsilon: Schedule
    target_weights: jax.Array
    target_update: jax.Array
    n_step: jax.Array


def stack_numbers(agents, repeats: int) -> DQNNumbers:
    """[len(agents) * repeats] the agents' numbers, each repeated `repeats` times in a row (the
    lanes of a grid: point major, seed minor). Raises ValueError for schedules of unequal kinds."""
    # numpy: these are the compiled programs' inputs, and jnp would compile a stack and a repeat
    # for every leaf (nine small programs) before the first real one.
    return jax.tree.map(lambda *xs: np.repeat(np.stack([np.asarray(x) for x in xs]), repeats, axis=0),
                        *[a.numbers() for a in agents])


@struct.dataclass
class DQNState:
    """Everything a DQN lane learns and counts (a pytree; every number an array).

    Attributes:
        params: the online network's parameters; target_params: the target network's (the same
            object as `params` is not kept: without a target network they are simply unused).
        opt_state: the optimiser's state (the learning rate lives in it, injected).
        buffer: the replay buffer ([T, E] rows), or None without replay.
        recent: the latest [E] transitions (what the agent learns from without replay).
        gamma, epsilon: discount and exploration rate schedules.
        target_weights, target_update, n_step: as in `DQNNumbers`. They, gamma, epsilon and the
            learning rate (injected into `opt_state`) are the lane's numbers, which the compiled
            step reads here, so lanes of a grid over them share one program.
        step: int32 env steps taken (all envs of the lane); episode: int32 episodes finished.
        updates: int32 gradient steps taken; target_step: int32 env step of the last target update.
        loss: float32 the latest gradient step's loss.
        key_data: uint32 raw PRNG key for sampling the replay buffer.
    """

    params: Any
    target_params: Any
    opt_state: Any
    buffer: Any
    recent: Transition
    gamma: Schedule
    epsilon: Schedule
    target_weights: jax.Array
    target_update: jax.Array
    n_step: jax.Array
    step: jax.Array
    episode: jax.Array
    updates: jax.Array
    target_step: jax.Array
    loss: jax.Array
    key_data: jax.Array


@dataclasses.dataclass(frozen=True, eq=False)
class DQNAgent:
    """A deep Q-learning agent; static choices here, numbers in its `DQNState`.

    Attributes:
        config: the DQN's parts and sizes.
        spec: the env spec it acts in (observation shape, actions).
        gamma: discount (a number or a Schedule); epsilon: exploration rate (number or Schedule).
        steps: the step budget the PER beta anneals over (None: beta stays at `per_beta`).
        network: a network with Flax's `init` / `apply` (None: the built-in one of `config`).
        tie_break: greedy ties, "random" or "first".
        n_step_window: None: every replay sample sums `config.n_step` steps, a static length.
            A number: each sample gathers this many steps and sums the first `n_step` of its
            lane's state, so a grid over n_step (the window its largest) is one program. The
            masking costs a little and changes XLA's fusion (so float results differ in the last
            bits), hence it is used only for such a grid.
    """

    config: DQNConfig
    spec: Any
    gamma: float | Schedule = 0.99
    epsilon: float | Schedule = 0.05
    steps: int | None = None
    network: Any = None
    tie_break: str = "random"
    rule: str = "dqn"
    n_step_window: int | None = None

    def __post_init__(self):
        validate_dqn(self.config)
        c = self.config
        window = self.n_step_window
        if window is not None and (window < c.n_step or (c.replay and c.buffer_size // c.num_envs <= window)):
            raise QlearnError(f"n_step_window {self.n_step_window} must be at least n_step {c.n_step} and fewer "
                              f"than the replay buffer's {c.buffer_size // c.num_envs} rows per env.")
        if self.spec.n_actions is None:
            raise QlearnError(f"{self.spec.id} has a continuous action space; a DQN picks one of finitely many "
                              "actions, so wrap it with qlearn.envs.wrappers.discrete_actions(env, n=5).")
        if self.stacks_frames and (c.prioritized or c.n_step > 1 or window is not None):
            raise QlearnError(f"{self.spec.id}'s stacked frames are replayed from a buffer of single frames, which "
                              "samples uniformly one step at a time; leave --prioritized and --n-step out.")
        if self.network is None:
            object.__setattr__(self, "network", config_network(self.config, self.spec.n_actions, self.spec.obs_shape))
        if c.distributional is not None and distributional_kind(self.network) != c.distributional:
            raise QlearnError(f"--distributional {c.distributional} needs qlearn's distributional network; a network "
                              "of your own gives Q-values only, so leave network= out.")
        check_dqn_memory(self.config, self.spec, self.network)  # one lane; the training code checks all

    # -- the protocol the training loop and evaluation use ---------------------------------------
    name = property(lambda self: self.rule)
    needs_next_action = False

    @property
    def noise_size(self) -> int:
        """Uniforms per env step: one for the epsilon-greedy decision."""
        return 1

    @property
    def num_envs(self) -> int:
        return self.config.num_envs

    @property
    def stacks_frames(self) -> bool:
        """Whether observations are stacked uint8 frames (Atari's), replayed a frame at a time
        (`qlearn.agents.frame_replay`)."""
        return is_stacked_frames(self.spec.obs_shape)

    def _encode(self, obs):
        return encode_observations(obs, self.spec.n_states)

    def q_values(self, params, obs: jax.Array) -> jax.Array:
        """[B, A] Q-values of a batch of observations [B, *obs_shape]."""
        return self.network.apply(params, self._encode(obs))

    def optimizer(self, learning_rate=None) -> optax.GradientTransformation:
        """The optimiser of the network's parameters; those its `trainable_mask` marks False
        (a Keras model's non-trainable weights) get zero updates and no optimiser state.

        The learning rate is injected into the optimiser state at `init` (`learning_rate`, may be
        traced; None: the config's), and `update` reads it from there, whatever this one says.
        """
        make = optax.adam if self.config.optimizer == "adam" else optax.sgd
        learning_rate = self.config.learning_rate if learning_rate is None else learning_rate
        inner = optax.inject_hyperparams(make)(learning_rate=learning_rate)
        if self.config.max_grad_norm is not None:
            inner = optax.chain(optax.clip_by_global_norm(self.config.max_grad_norm), inner)
        mask = getattr(self.network, "trainable_mask", None)
        if mask is None:
            return inner
        labels = lambda params: jax.tree.map(lambda train: "train" if train else "frozen", mask(params))  # noqa: E731
        return optax.multi_transform({"train": inner, "frozen": optax.set_to_zero()}, labels)

    def numbers(self) -> DQNNumbers:
        """This agent's own numeric hyperparameters (its config's, its gamma and epsilon)."""
        c = self.config
        return DQNNumbers(learning_rate=jnp.float32(c.learning_rate), gamma=as_schedule(self.gamma),
                          epsilon=as_schedule(self.epsilon), target_weights=jnp.float32([c.tau, 1.0 - c.tau]),
                          target_update=jnp.int32(c.target_update), n_step=jnp.int32(c.n_step))

    def init(self, key: jax.Array, spec=None, numbers: DQNNumbers | None = None) -> DQNState:
        """Fresh network weights (target = online), an empty buffer, counters at zero.

        `numbers`: the lane's hyperparameters (may be traced, so one compiled init starts every
        lane of a grid); None: `self.numbers()`.
        """
        del spec  # the agent was built for its spec
        numbers = self.numbers() if numbers is None else numbers
        init_key, replay_key = jax.random.split(key)
        obs_dtype = jnp.int32 if self.spec.n_states is not None else jnp.uint8 if self.stacks_frames else jnp.float32
        sample = jnp.zeros((1, *self.spec.obs_shape), obs_dtype)
        params = self.network.init(init_key, self._encode(sample))
        c = self.config
        buffer = None
        if c.replay and self.stacks_frames:
            buffer = frame_replay.frame_replay_init(c.buffer_size, c.num_envs, self.spec.obs_shape[:-1])
        elif c.replay:
            buffer = replay_lib.replay_init(c.buffer_size, c.num_envs, self.spec.obs_shape, obs_dtype)
        zeros_obs = jnp.zeros((c.num_envs, *self.spec.obs_shape), obs_dtype)
        recent = Transition(obs=zeros_obs, action=jnp.zeros(c.num_envs, jnp.int32), reward=jnp.zeros(c.num_envs),
                            next_obs=zeros_obs, terminated=jnp.zeros(c.num_envs, bool),
                            truncated=jnp.zeros(c.num_envs, bool), next_action=jnp.full(c.num_envs, -1, jnp.int32),
                            mask=jnp.zeros(c.num_envs))
        return DQNState(
            params=params, target_params=params, opt_state=self.optimizer(numbers.learning_rate).init(params),
            buffer=buffer, recent=recent, gamma=numbers.gamma, epsilon=numbers.epsilon,
            target_weights=numbers.target_weights, target_update=numbers.target_update, n_step=numbers.n_step,
            step=jnp.int32(0), episode=jnp.int32(0), updates=jnp.int32(0), target_step=jnp.int32(0),
            loss=jnp.float32(0), key_data=jax.random.key_data(replay_key),
        )

    def act(self, state: DQNState, obs, u, explore: bool = True):
        """int32 action for one observation: epsilon-greedy on the online network, or greedy."""
        q_row = self.q_values(state.params, jnp.asarray(obs)[None])[0]
        if not explore:
            return exploration.greedy(q_row, u, self.tie_break)
        epsilon = state.epsilon(state.step, state.episode)
        return exploration.epsilon_greedy(q_row, u, epsilon, self.tie_break)

    def policy_probs(self, state: DQNState, n_states: int | None = None, explore: bool = False):
        """[S, A] the greedy policy over every discrete state (tabular envs only; exact evaluation)."""
        del explore
        n_states = self.spec.n_states if n_states is None else n_states
        q = self.q_values(state.params, jnp.arange(n_states))
        return jax.vmap(lambda row: exploration.greedy_probs(row, self.tie_break))(q)

    def q_table(self, state: DQNState) -> jax.Array:
        """[S, A] the Q-values of every discrete state (tabular envs only)."""
        return self.q_values(state.params, jnp.arange(self.spec.n_states))

    def observe(self, state: DQNState, t: Transition) -> DQNState:
        """Store the [E] transitions of one step of the parallel envs and count them.

        `t.mask` [E] is 0 for an idle lane (one that has used its budget): its transitions are
        neither stored nor counted.
        """
        live = t.mask > 0
        if self.config.terminal_reward is not None:
            t = t.replace(reward=jnp.where(t.terminated, jnp.float32(self.config.terminal_reward), t.reward))
        if self.config.replay and self.stacks_frames:
            state = state.replace(buffer=frame_replay.frame_replay_add(
                state.buffer, t.obs, t.action, t.reward, t.terminated, t.truncated, live=live[0]))
        elif self.config.replay:
            state = state.replace(buffer=replay_lib.replay_add(
                state.buffer, t.obs, t.action, t.reward, t.next_obs, t.terminated, t.truncated, live=live[0]))
        done = (t.terminated | t.truncated) & live
        return state.replace(recent=t, step=state.step + jnp.sum(live).astype(jnp.int32),
                             episode=state.episode + jnp.sum(done).astype(jnp.int32))

    def ready(self, state: DQNState, active) -> jax.Array:
        """bool: whether gradient steps run now (an active lane past `learning_starts`)."""
        return active & (state.step >= self.config.learning_starts)

    @property
    def update_noise_size(self) -> int:
        """Uniforms one gradient step draws its batch with (none without replay)."""
        return self.config.batch_size if self.config.replay else 0

    def update(self, state: DQNState, active, u=None) -> DQNState:
        """One gradient step on a batch (replay) or the latest transitions, when `ready`.

        `u` [update_noise_size] are the uniforms that pick the batch; None draws them from the
        state's own key (slower: random bits generated inside the step).
        """
        if u is None and self.update_noise_size:
            key, sample_key = jax.random.split(jax.random.wrap_key_data(state.key_data))
            state = state.replace(key_data=jax.random.key_data(key))
            u = jax.random.uniform(sample_key, (self.update_noise_size,))
        batch, index, weights = self._batch(state, u)
        # Without a target network (target_update 0) the online network bootstraps itself.
        has_target = state.target_update > 0
        target_params = jax.tree.map(lambda target, online: jnp.where(has_target, target, online),
                                     state.target_params, state.params)

        def loss_fn(params):
            if self.config.distributional is not None:
                return self._distributional_loss(params, target_params, batch, weights)
            q = self.q_values(params, batch.obs)
            q_next_target = self.q_values(target_params, batch.next_obs)
            q_next_online = self.q_values(params, batch.next_obs) if self.config.double else None
            target = td.dqn_target(batch.reward, batch.discount, q_next_target, q_next_online, self.config.double,
                                   batch.terminated, self.config.target_scale)
            return td.td_loss(q, batch.action, target, weights, self.config.loss)

        (loss, td_error), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
        ready = self.ready(state, active)
        selected = self.gradient_step(state, grads, loss, ready)
        if self.config.prioritized:
            selected["buffer"] = replay_lib.replay_update_priorities(
                state.buffer, index, td_error, self.config.per_alpha, ready=ready)
        return state.replace(**selected)

    def gradient_step(self, state: DQNState, grads, loss, ready) -> dict[str, Any]:
        """The fields one optimiser step on `grads` changes, where `ready`, else as they were.

        Only what a gradient step changes is selected on `ready`, not the whole state, whose
        replay buffer would otherwise be copied at every step.
        """
        updates, opt_state = self.optimizer().update(grads, state.opt_state, state.params)
        learned = {"params": optax.apply_updates(state.params, updates), "opt_state": opt_state,
                   "updates": state.updates + 1, "loss": loss}
        current = {name: getattr(state, name) for name in learned}
        return jax.tree.map(lambda new, old: jnp.where(ready, new, old), learned, current)

    def distribution(self, params, obs: jax.Array) -> jax.Array:
        """[B, A, atoms] a distributional network's head: C51's logits or QR-DQN's quantiles."""
        return self.network.apply(params, self._encode(obs), method="distribution")

    def _distributional_loss(self, params, target_params, batch, weights):
        """(loss, priority signal [B]) of C51 or QR-DQN on a batch (`qlearn.agents.distributional`);
        C51's signal is the cross-entropy (Rainbow's priority), QR's the error of the means."""
        head_next = self.distribution(target_params, batch.next_obs)
        if self.config.double:  # Rainbow: the online network's means pick a', the target's values it
            values_next = self.q_values(params, batch.next_obs)
        else:
            values_next = distributional.expected_values(head_next, self.network.kind, self.network.support)
        next_head = distributional.greedy_next(values_next, head_next)
        head = self.distribution(params, batch.obs)
        if self.config.distributional == "qr":
            target = batch.reward[:, None] + batch.discount[:, None] * next_head
            return distributional.quantile_huber_loss(head, batch.action, target, weights)
        target = distributional.c51_projection(batch.reward, batch.discount, jax.nn.softmax(next_head, axis=-1),
                                               self.network.support)
        return distributional.c51_loss(head, batch.action, target, weights)

    def update_target(self, state: DQNState) -> DQNState:
        """Move the target network toward the online one once `target_update` env steps passed
        (never with target_update 0). tau = 1 copies: 1 * online + 0 * target is exact."""
        due = ((state.target_update > 0) & (state.step - state.target_step >= state.target_update)
               & (state.updates > 0))
        tau, keep = state.target_weights[0], state.target_weights[1]
        moved = td.polyak(state.target_params, state.params, tau, keep)
        return state.replace(target_params=td.hard_update(state.target_params, moved, due),
                             target_step=jnp.where(due, state.step, state.target_step))

    def _batch(self, state: DQNState, u):
        """(batch, index, weights) to learn from: sampled with uniforms `u` [B] from the replay,
        or the latest [E] transitions."""
        gamma = state.gamma(state.step, state.episode)
        c = self.config
        if c.replay and self.stacks_frames:
            return frame_replay.frame_replay_sample(state.buffer, c.batch_size, u, gamma, self.spec.obs_shape[-1])
        if c.replay:
            n_step = c.n_step if self.n_step_window is None else state.n_step
            return replay_lib.replay_sample(state.buffer, None, c.batch_size, n_step=n_step, gamma=gamma,
                                            prioritized=c.prioritized, alpha=c.per_alpha, beta=self._beta(state),
                                            uniforms=u, window=self.n_step_window)
        t = state.recent
        discount = gamma * (1.0 - t.terminated.astype(jnp.float32))
        batch = replay_lib.NStepBatch(obs=t.obs, action=t.action, reward=t.reward, next_obs=t.next_obs,
                                      discount=discount, terminated=t.terminated, truncated=t.truncated)
        return batch, None, t.mask

    def _beta(self, state: DQNState):
        """The PER importance exponent: `per_beta` rising linearly to 1 over the step budget."""
        if self.steps is None:
            return jnp.float32(self.config.per_beta)
        fraction = jnp.clip(state.step / self.steps, 0.0, 1.0)
        return self.config.per_beta + (1.0 - self.config.per_beta) * fraction
