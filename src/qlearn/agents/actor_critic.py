"""What TD3 and SAC share: actor and twin-critic networks, the rescaling to a Box's bounds, a replay
buffer of continuous actions, and the agent that drives either update (`ActorCriticAgent`).

The actor acts in [-1, 1]^A; the env gets `to_box(a)`, the action rescaled to its Box's bounds,
and replay stores the actor's own [-1, 1] action (`from_box` of what the env got), so the
critics always see actions on one scale, whatever the env's units.

The agent keeps the DQN's protocol, so the training loops, checkpoints, greedy evaluations and
run folders drive it as they drive a DQN:

    action = agent.act(state, obs, u, explore)    # u: [A] uniforms (the exploration noise)
    state = agent.observe(state, transitions)     # [E] transitions into the replay buffer
    state = agent.update(state, active, u)        # one gradient step on uniforms u [update_noise_size]

Every random number enters as a uniform: Gaussian noise is `ndtri(u)` (the normal's inverse CDF),
so a lane's block of noise is drawn at once, as for the DQN. The update rules themselves are small
pure functions in `qlearn.agents.td3` and `qlearn.agents.sac`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

import qlearn.agents.replay as replay_lib
import qlearn.agents.sac as sac
import qlearn.agents.td3 as td3
import qlearn.limits as limits
from qlearn.agents.base import Transition
from qlearn.agents.continuous_config import ContinuousConfig, validate_continuous
from qlearn.agents.dqn_config import DQNConfig
from qlearn.agents.td import polyak
from qlearn.errors import QlearnError
from qlearn.schedules import Schedule, as_schedule

# A uniform of exactly 0 would be an infinite normal: the smallest uniform used is 2^-25.
_SMALLEST_UNIFORM = 2.0**-25


# -- networks --------------------------------------------------------------------------------------
def _body(x: jax.Array, hidden: Sequence[int]) -> jax.Array:
    for units in hidden:
        x = nn.relu(nn.Dense(units)(x))
    return x


class DeterministicActor(nn.Module):
    """TD3's actor: obs [B, *obs_shape] -> action [B, A] in [-1, 1] (tanh)."""

    action_dim: int
    hidden: Sequence[int] = (400, 300)

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.tanh(nn.Dense(self.action_dim)(_body(obs.reshape(obs.shape[0], -1), self.hidden)))


class GaussianActor(nn.Module):
    """SAC's actor: obs [B, *obs_shape] -> (mean [B, A], log_std [B, A]) of the Gaussian before tanh;
    log_std clipped to [-20, 2] (as Stable-Baselines3)."""

    action_dim: int
    hidden: Sequence[int] = (256, 256)

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = _body(obs.reshape(obs.shape[0], -1), self.hidden)
        return nn.Dense(self.action_dim, name="mean")(x), jnp.clip(nn.Dense(self.action_dim, name="log_std")(x), -20, 2)


class TwinCritic(nn.Module):
    """Two independent Q-networks: (obs [B, *obs_shape], action [B, A]) -> Q [B, 2]."""

    hidden: Sequence[int] = (256, 256)

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([obs.reshape(obs.shape[0], -1), action], axis=-1)
        return jnp.concatenate([nn.Dense(1, name=f"q{i}_out")(_body(x, self.hidden)) for i in (1, 2)], axis=-1)


# -- actions on a Box --------------------------------------------------------------------------------
def to_box(a: jax.Array, low, high) -> jax.Array:
    """The actor's action a in [-1, 1]^A rescaled to [low, high]: low + (a + 1) / 2 * (high - low)."""
    low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
    return low + (a + 1.0) * 0.5 * (high - low)


def from_box(action: jax.Array, low, high) -> jax.Array:
    """The inverse of `to_box`: an env action in [low, high] as the actor's [-1, 1] (clipped there)."""
    low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
    return jnp.clip(2.0 * (action - low) / (high - low) - 1.0, -1.0, 1.0)


def normals(u: jax.Array) -> jax.Array:
    """Standard normal draws from uniforms in [0, 1) (the inverse CDF)."""
    return jax.scipy.special.ndtri(jnp.clip(u, _SMALLEST_UNIFORM, 1.0 - _SMALLEST_UNIFORM))


def continuous_replay_init(capacity: int, num_envs: int, obs_shape: tuple, action_dim: int) -> replay_lib.ReplayBuffer:
    """An empty replay buffer whose actions are [T, E, A] float32 (the DQN's are int32 indices)."""
    buffer = replay_lib.replay_init(capacity, num_envs, obs_shape)
    return buffer.replace(action=jnp.zeros((*buffer.reward.shape, action_dim), jnp.float32))


# -- the agent ---------------------------------------------------------------------------------------
@struct.dataclass
class ActorCriticNumbers:
    """A lane's numeric hyperparameters ([L] stacked for a grid): the learning rate (actor, critics
    and temperature alike), the discount schedule and the Polyak weights (tau, 1 - tau)."""

    learning_rate: jax.Array
    gamma: Schedule
    target_weights: jax.Array


@struct.dataclass
class ActorCriticState:
    """Everything a TD3 or SAC lane learns and counts (a pytree).

    Attributes:
        params: {"actor": ..., "critic": ...} the online networks' parameters.
        target_params: {"critic": ...} the target critics (TD3 also {"actor": ...}).
        opt_state: {"actor", "critic", "temperature"} Adam states (the learning rate injected).
        log_temperature: float32 log alpha, SAC's entropy temperature (TD3: unused, 0).
        buffer: the replay buffer ([T, E] rows, actions [T, E, A] in [-1, 1]).
        gamma: the discount schedule; target_weights: [2] float32 (tau, 1 - tau).
        step: int32 env steps taken; episode: int32 episodes finished; updates: int32 gradient steps.
        loss: float32 the latest critic loss; actor_loss: float32 the latest actor loss.
        key_data: uint32 raw key for the host loop's updates (the compiled loop passes uniforms).
    """

    params: Any
    target_params: Any
    opt_state: Any
    log_temperature: jax.Array
    buffer: Any
    gamma: Schedule
    target_weights: jax.Array
    step: jax.Array
    episode: jax.Array
    updates: jax.Array
    loss: jax.Array
    actor_loss: jax.Array
    key_data: jax.Array


@dataclasses.dataclass(frozen=True, eq=False)
class ActorCriticAgent:
    """TD3 (`rule` "td3") or SAC ("sac") on a Box action space of any dimension.

    Attributes:
        config: the replay and network settings (`DQNConfig` fields the two share with the DQN).
        continuous: TD3's and SAC's own settings.
        spec: the env spec (a Box action space: `action_shape`, `action_low`, `action_high`).
        gamma: the discount (a number or a Schedule).
        rule: "td3" or "sac".
    """

    config: DQNConfig
    continuous: ContinuousConfig
    spec: Any
    gamma: float | Schedule = 0.99
    rule: str = "td3"

    def __post_init__(self):
        validate_continuous(self.rule, self.config, self.continuous)
        spec = self.spec
        if spec.n_actions is not None or not spec.action_shape:
            raise QlearnError(f"{spec.id} has discrete actions and {self.rule} acts in a continuous (Box) action "
                              "space; use --algo dqn for discrete actions.")
        if not all(math.isfinite(x) for x in (*spec.action_low, *spec.action_high)):
            raise QlearnError(f"{spec.id}'s action space is unbounded, and {self.rule} rescales its actions to the "
                              "Box's bounds; give an env whose Box actions have finite low and high.")
        if spec.n_states is not None:
            raise QlearnError(f"{spec.id} has discrete observations; {self.rule} takes Box observations "
                              "(use --algo dqn on it).")
        check_memory(self, lanes=1)

    # -- the protocol the training loops and evaluation use ------------------------------------------
    name = property(lambda self: self.rule)
    skips_idle_rounds = True  # a learn round with no lane `ready` is skipped (see `deep_loop.learn_round`)
    needs_next_action = False
    tie_break = "first"

    @property
    def action_dim(self) -> int:
        return int(math.prod(self.spec.action_shape))

    @property
    def act_noise_shape(self) -> tuple[int, ...]:
        """The uniforms `act` takes for one env step: one per action dimension."""
        return (self.action_dim,)

    @property
    def noise_size(self) -> int:
        return self.action_dim

    @property
    def num_envs(self) -> int:
        return self.config.num_envs

    @property
    def actor(self) -> nn.Module:
        make = DeterministicActor if self.rule == "td3" else GaussianActor
        return make(action_dim=self.action_dim, hidden=tuple(self.config.hidden))

    @property
    def critic(self) -> nn.Module:
        return TwinCritic(hidden=tuple(self.config.hidden))

    @property
    def target_entropy(self) -> float:
        """SAC's entropy target: the config's, else -dim(A)."""
        given = self.continuous.target_entropy
        return -float(self.action_dim) if given is None else float(given)

    @property
    def update_noise_size(self) -> int:
        """Uniforms of one gradient step: the batch's rows, then B x A per Gaussian draw (TD3: the
        target smoothing noise; SAC: the next and the current action)."""
        draws = 1 if self.rule == "td3" else 2
        return self.config.batch_size * (1 + draws * self.action_dim)

    def optimizer(self, learning_rate) -> optax.GradientTransformation:
        return optax.inject_hyperparams(optax.adam)(learning_rate=learning_rate)

    def numbers(self) -> ActorCriticNumbers:
        c = self.config
        return ActorCriticNumbers(learning_rate=jnp.float32(c.learning_rate), gamma=as_schedule(self.gamma),
                                  target_weights=jnp.float32([c.tau, 1.0 - c.tau]))

    def init(self, key: jax.Array, spec=None, numbers: ActorCriticNumbers | None = None) -> ActorCriticState:
        """Fresh networks (targets = online), an empty buffer, counters at zero."""
        del spec
        numbers = self.numbers() if numbers is None else numbers
        actor_key, critic_key, replay_key = jax.random.split(key, 3)
        obs = jnp.zeros((1, *self.spec.obs_shape), jnp.float32)
        params = {"actor": self.actor.init(actor_key, obs),
                  "critic": self.critic.init(critic_key, obs, jnp.zeros((1, self.action_dim), jnp.float32))}
        target = {"critic": params["critic"], **({"actor": params["actor"]} if self.rule == "td3" else {})}
        opt = self.optimizer(numbers.learning_rate)
        log_temperature = jnp.float32(math.log(self.continuous.init_temperature) if self.rule == "sac" else 0.0)
        c = self.config
        return ActorCriticState(
            params=params, target_params=target,
            opt_state={"actor": opt.init(params["actor"]), "critic": opt.init(params["critic"]),
                       "temperature": opt.init(log_temperature)},
            log_temperature=log_temperature,
            buffer=continuous_replay_init(c.buffer_size, c.num_envs, self.spec.obs_shape, self.action_dim),
            gamma=numbers.gamma, target_weights=numbers.target_weights, step=jnp.int32(0), episode=jnp.int32(0),
            updates=jnp.int32(0), loss=jnp.float32(0), actor_loss=jnp.float32(0),
            key_data=jax.random.key_data(replay_key))

    def act(self, state: ActorCriticState, obs, u, explore: bool = True) -> jax.Array:
        """[A] float32 env action for one observation, in the Box's bounds.

        Greedy: the actor's action (SAC: tanh of the mean). Exploring: TD3 adds Gaussian noise of
        std `action_noise` and clips; SAC samples its squashed Gaussian; before `learning_starts`
        env steps both act uniformly at random. `u` [A] are the uniforms of the noise.
        """
        obs = jnp.asarray(obs, jnp.float32)[None]
        out = self.actor.apply(state.params["actor"], obs)
        if not explore:
            a = out[0] if self.rule == "td3" else jnp.tanh(out[0][0])
            return to_box(a, self.spec.action_low, self.spec.action_high)
        u = jnp.broadcast_to(jnp.asarray(u, jnp.float32), (self.action_dim,))
        if self.rule == "td3":
            a = jnp.clip(out[0] + self.continuous.action_noise * normals(u), -1.0, 1.0)
        else:
            a = sac.squashed_gaussian(out[0][0], out[1][0], normals(u))[0]
        a = jnp.where(state.step < self.config.learning_starts, 2.0 * u - 1.0, a)
        return to_box(a, self.spec.action_low, self.spec.action_high)

    def observe(self, state: ActorCriticState, t: Transition) -> ActorCriticState:
        """Store the [E] transitions of one step (actions back in [-1, 1]) and count them; an idle
        lane's (`t.mask` 0) are neither stored nor counted."""
        live = t.mask > 0
        a = from_box(jnp.reshape(t.action, (-1, self.action_dim)), self.spec.action_low, self.spec.action_high)
        buffer = replay_lib.replay_add(state.buffer, t.obs, a, t.reward, t.next_obs, t.terminated, t.truncated,
                                       live=live[0])
        done = (t.terminated | t.truncated) & live
        return state.replace(buffer=buffer, step=state.step + jnp.sum(live).astype(jnp.int32),
                             episode=state.episode + jnp.sum(done).astype(jnp.int32))

    def ready(self, state: ActorCriticState, active) -> jax.Array:
        """bool: whether gradient steps run now (an active lane past `learning_starts`)."""
        return active & (state.step >= self.config.learning_starts)

    def update_target(self, state: ActorCriticState) -> ActorCriticState:
        """Nothing: the targets move by Polyak averaging inside each (delayed) gradient step."""
        return state

    def update(self, state: ActorCriticState, active, u=None) -> ActorCriticState:
        """One gradient step of TD3 or SAC on a replay batch, when `ready`.

        `u` [update_noise_size] uniforms: the batch's rows, then the Gaussian draws; None draws
        them from the state's key (the host loop).
        """
        if u is None:
            key, sample_key = jax.random.split(jax.random.wrap_key_data(state.key_data))
            state = state.replace(key_data=jax.random.key_data(key))
            u = jax.random.uniform(sample_key, (self.update_noise_size,))
        c = self.config
        batch_size, a_dim = c.batch_size, self.action_dim
        gamma = state.gamma(state.step, state.episode)
        batch = replay_lib.replay_sample(state.buffer, None, batch_size, n_step=1, gamma=gamma,
                                         uniforms=u[:batch_size])[0]
        noise = normals(u[batch_size:]).reshape(-1, batch_size, a_dim)
        step = td3_step if self.rule == "td3" else sac_step
        learned = step(self, state, batch, noise)
        ready = self.ready(state, active)
        current = {name: getattr(state, name) for name in learned}
        return state.replace(**jax.tree.map(lambda new, old: jnp.where(ready, new, old), learned, current))

    def adam_step(self, loss_fn, params, opt_state):
        """(loss, new params, new opt_state) of one Adam step on `loss_fn(params)`."""
        loss, grads = jax.value_and_grad(loss_fn)(params)
        # The learning rate is read from `opt_state` (injected at init), whatever this one says.
        updates, opt_state = self.optimizer(self.config.learning_rate).update(grads, opt_state, params)
        return loss, optax.apply_updates(params, updates), opt_state

    def q_values(self, params, obs: jax.Array) -> jax.Array:
        """[B, 1] the first critic's value of the greedy action (what a DQN's Q-values stand for)."""
        obs = jnp.asarray(obs, jnp.float32)
        out = self.actor.apply(params["actor"], obs)
        a = out if self.rule == "td3" else jnp.tanh(out[0])
        return self.critic.apply(params["critic"], obs, a)[:, :1]


def td3_step(agent: ActorCriticAgent, state: ActorCriticState, batch, noise) -> dict[str, Any]:
    """TD3's gradient step: the critics on the smoothed clipped double-Q target; every
    `policy_delay`-th step the actor on -Q1(s, pi(s)) and both targets by Polyak averaging."""
    c = agent.continuous
    params, target = state.params, state.target_params
    next_action = td3.smoothed_action(agent.actor.apply(target["actor"], batch.next_obs), noise[0],
                                      c.policy_noise, c.noise_clip)
    y = td3.clipped_double_q_target(batch.reward, batch.discount,
                                    agent.critic.apply(target["critic"], batch.next_obs, next_action))
    loss, critic, critic_opt = agent.adam_step(
        lambda p: td3.critic_loss(agent.critic.apply(p, batch.obs, batch.action), y),
        params["critic"], state.opt_state["critic"])
    actor_loss, actor, actor_opt = agent.adam_step(
        lambda p: td3.actor_loss(agent.critic.apply(critic, batch.obs, agent.actor.apply(p, batch.obs))),
        params["actor"], state.opt_state["actor"])
    updates = state.updates + 1
    delayed = updates % c.policy_delay == 0
    keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(delayed, n, o), new, old)  # noqa: E731
    actor, actor_opt = keep(actor, params["actor"]), keep(actor_opt, state.opt_state["actor"])
    online = {"actor": actor, "critic": critic}
    moved = polyak(target, online, state.target_weights[0], state.target_weights[1])
    return {"params": online, "target_params": keep(moved, target),
            "opt_state": {**state.opt_state, "actor": actor_opt, "critic": critic_opt},
            "updates": updates, "loss": loss, "actor_loss": jnp.where(delayed, actor_loss, state.actor_loss)}


def sac_step(agent: ActorCriticAgent, state: ActorCriticState, batch, noise) -> dict[str, Any]:
    """SAC's gradient step (Stable-Baselines3's order): the temperature towards the target
    entropy, the critics on the soft clipped double-Q target, the actor on alpha log pi - min Q,
    the target critics by Polyak averaging."""
    params, target = state.params, state.target_params
    mean, log_std = agent.actor.apply(params["actor"], batch.obs)
    _, log_prob = sac.squashed_gaussian(mean, log_std, noise[1])
    temperature = jnp.exp(state.log_temperature)  # the value before this step's update
    log_temperature, temperature_opt = state.log_temperature, state.opt_state["temperature"]
    if agent.continuous.learn_temperature:
        _, log_temperature, temperature_opt = agent.adam_step(
            lambda t: sac.temperature_loss(t, log_prob, agent.target_entropy), log_temperature, temperature_opt)
    next_mean, next_log_std = agent.actor.apply(params["actor"], batch.next_obs)
    next_action, next_log_prob = sac.squashed_gaussian(next_mean, next_log_std, noise[0])
    y = sac.soft_target(batch.reward, batch.discount, agent.critic.apply(target["critic"], batch.next_obs, next_action),
                        next_log_prob, temperature)
    loss, critic, critic_opt = agent.adam_step(
        lambda p: sac.critic_loss(agent.critic.apply(p, batch.obs, batch.action), y),
        params["critic"], state.opt_state["critic"])

    def actor_objective(p):
        action, log_pi = sac.squashed_gaussian(*agent.actor.apply(p, batch.obs), noise[1])
        return sac.actor_loss(log_pi, agent.critic.apply(critic, batch.obs, action), temperature)

    actor_loss, actor, actor_opt = agent.adam_step(actor_objective, params["actor"], state.opt_state["actor"])
    moved = polyak(target, {"critic": critic}, state.target_weights[0], state.target_weights[1])
    return {"params": {"actor": actor, "critic": critic}, "target_params": moved, "log_temperature": log_temperature,
            "opt_state": {"actor": actor_opt, "critic": critic_opt, "temperature": temperature_opt},
            "updates": state.updates + 1, "loss": loss, "actor_loss": actor_loss}


# -- memory ------------------------------------------------------------------------------------------
def lane_bytes(agent: ActorCriticAgent) -> tuple[float, float]:
    """(replay buffer bytes, network bytes) of one lane: the buffer's observations and [-1, 1]
    actions; the actor and twin critics with their targets, gradients and Adam's two moments."""
    obs_size = int(math.prod(agent.spec.obs_shape))
    a_dim, hidden = agent.action_dim, [int(units) for units in agent.config.hidden]
    buffer = limits.replay_buffer_bytes(agent.config.buffer_size, obs_size) + \
        float(agent.config.buffer_size) * a_dim * limits.FLOAT32
    outputs = a_dim * (1 if agent.rule == "td3" else 2)
    actor = limits.dense_parameters([obs_size, *hidden, outputs])
    critics = 2 * limits.dense_parameters([obs_size + a_dim, *hidden, 1])
    activations = float(agent.config.batch_size) * sum(hidden) * limits.FLOAT32 * 8
    return buffer, limits.network_bytes(actor + critics, copies=5.0) + activations


def check_memory(agent: ActorCriticAgent, lanes: int = 1) -> None:
    """Refuse, in one sentence, `lanes` replay buffers and networks that cannot fit in memory."""
    if not agent.config.hidden or any(int(units) < 1 for units in agent.config.hidden):
        raise QlearnError(f"hidden layers need at least 1 unit each, got {list(agent.config.hidden)}; "
                          "e.g. --hidden 256,256.")
    buffer, weights = lane_bytes(agent)
    lane_text = f"{lanes:,} lanes (seeds x grid points) of " if lanes > 1 else ""
    limits.check_fits((buffer + weights) * lanes,
                      f"{agent.rule.upper()} with {lane_text}a replay buffer of {agent.config.buffer_size:,} transitions "
                      f"({limits.format_bytes(buffer)}) and networks of {limits.format_bytes(weights)}",
                      "give a smaller --buffer-size or smaller --hidden layers" + (", or fewer seeds" if lanes > 1 else ""))
