"""CartPole, MountainCar, Acrobot and Pendulum: step for step against Gymnasium's own classes.

Gymnasium computes in float64, the native envs in float32 by default (rtol = atol = 1e-5 per
step). Under `jax.enable_x64` the native envs compute in float64 and then equal Gymnasium
exactly, over whole trajectories with episode ends, auto-resets and time limits.
"""

import math

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from classic_parity import (
    IDS,
    balancing_action,
    native_state,
    random_action,
    random_states,
    stack_states,
    termination_margin,
)
from qlearn.envs import make

N_STATES = 400
TOL = 1e-5


def _step_from_states(env_id, states, actions, params=None):
    """The native step (no reset) from each Gymnasium state: obs [n, d], reward, terminated, success."""
    env = make(env_id)
    params = env.default_params if params is None else params
    batch = stack_states([native_state(env_id, s) for s in states])
    step = jax.jit(jax.vmap(lambda s, a: env.step_env(jnp.zeros(env.noise_size), s, a, params)))
    moved, reward, terminated, success = step(batch, jnp.asarray(np.stack(actions)))
    return np.asarray(jax.vmap(env.observe)(moved)), np.asarray(reward), np.asarray(terminated), np.asarray(success)


def _gymnasium_steps(env_id, states, actions, **kwargs):
    """Gymnasium's unwrapped step from each state: obs [n, d], reward, terminated, and margins."""
    gym_env = gymnasium.make(env_id, **kwargs).unwrapped
    rows = []
    for state, action in zip(states, actions):
        gym_env.reset(seed=0)  # CartPole pays 0 for steps after a termination until reset
        gym_env.state = state.copy()
        obs, reward, terminated, _, _ = gym_env.step(action)
        rows.append((obs, reward, terminated, termination_margin(env_id, gym_env)))
    obs, reward, terminated, margin = zip(*rows)
    return np.stack(obs), np.asarray(reward), np.asarray(terminated), np.asarray(margin)


def _assert_flags_agree(terminated, gym_terminated, margin):
    """Terminated agrees except where float32 rounding sits right at the bound (at most 2 states)."""
    flips = terminated != gym_terminated
    assert (margin[flips] < TOL).all() and flips.sum() <= 2, np.flatnonzero(flips)


@pytest.mark.parametrize("env_id", IDS)
def test_step_from_random_states_matches_gymnasium(env_id):
    env = make(env_id)
    rng = np.random.default_rng(len(env_id))
    states = random_states(env_id, rng, N_STATES)
    actions = [random_action(env, rng) for _ in range(N_STATES)]
    obs, reward, terminated, success = _step_from_states(env_id, states, actions)
    gym_obs, gym_reward, gym_terminated, margin = _gymnasium_steps(env_id, states, actions)
    np.testing.assert_allclose(obs, gym_obs, rtol=TOL, atol=TOL)
    np.testing.assert_allclose(reward, gym_reward, rtol=TOL, atol=TOL)
    _assert_flags_agree(terminated, gym_terminated, margin)
    if env_id in ("MountainCar-v0", "Acrobot-v1"):
        assert 20 < int(gym_terminated.sum()) < N_STATES - 20, "the sample should cross the goal both ways"
        np.testing.assert_array_equal(success, terminated)


def test_acrobot_at_its_velocity_bounds_is_close():
    """Near 4 pi / 9 pi rad/s one RK4 step turns a link by several radians: float32 loses ~3e-4."""
    env = make("Acrobot-v1")
    rng = np.random.default_rng(3)
    states = random_states("Acrobot-v1", rng, N_STATES, fast=True)
    actions = [random_action(env, rng) for _ in range(N_STATES)]
    obs, _, terminated, _ = _step_from_states("Acrobot-v1", states, actions)
    gym_obs, _, gym_terminated, margin = _gymnasium_steps("Acrobot-v1", states, actions)
    np.testing.assert_allclose(obs, gym_obs, rtol=1e-3, atol=1e-3)
    with jax.enable_x64(True):
        obs64, _, terminated64, _ = _step_from_states("Acrobot-v1", states, actions)
    np.testing.assert_allclose(obs64, gym_obs, rtol=1e-6, atol=1e-6)
    _assert_flags_agree(terminated64, gym_terminated, margin)


def _gymnasium_episodes(env_id, seed, steps):
    """Gymnasium (with its TimeLimit) for `steps` steps: its reset states and per-step results,
    with the state each step started from and the steps taken in the episode before it."""
    gym_env = gymnasium.make(env_id)
    env = make(env_id)
    rng = np.random.default_rng(seed)
    obs, _ = gym_env.reset(seed=seed)
    resets = [np.asarray(gym_env.unwrapped.state, np.float64).copy()]
    rows = {k: [] for k in ("action", "episode", "before", "elapsed", "obs", "final_obs", "reward",
                            "terminated", "truncated")}
    elapsed = 0
    for _ in range(steps):
        balancing = env_id == "CartPole-v1" and len(resets) % 2 == 1  # every other episode lasts
        action = balancing_action(obs, rng) if balancing else random_action(env, rng)
        rows["before"].append(np.asarray(gym_env.unwrapped.state, np.float64).copy())
        rows["elapsed"].append(elapsed)
        final_obs, reward, terminated, truncated, _ = gym_env.step(action)
        rows["episode"].append(len(resets) - 1)
        obs, elapsed = final_obs, elapsed + 1
        if terminated or truncated:
            obs, _ = gym_env.reset()
            resets.append(np.asarray(gym_env.unwrapped.state, np.float64).copy())
            elapsed = 0
        for key, value in [("action", action), ("obs", obs), ("final_obs", final_obs), ("reward", reward),
                           ("terminated", terminated), ("truncated", truncated)]:
            rows[key].append(value)
    resets.append(resets[-1])  # the reset after the last step is never used
    return resets, {k: np.asarray(v) for k, v in rows.items()}


def _native_run(env_id, resets, gym):
    """The native env, free-running on Gymnasium's actions from its first reset state, moving to
    Gymnasium's next reset state at each episode end."""
    env = make(env_id)
    states = stack_states([native_state(env_id, s) for s in resets])
    next_resets = jax.tree.map(lambda x: x[gym["episode"] + 1], states)
    first = jax.tree.map(lambda x: x[0], states)
    noise = jnp.zeros(env.noise_size)

    @jax.jit
    def run(first, next_resets, actions):
        def body(state, xs):
            reset_state, action = xs
            obs, state, reward, terminated, truncated, info = env.step_with_reset(
                noise, state, action, env.default_params, reset_state)
            return state, (obs, info["final_observation"], reward, terminated, truncated, info["success"])

        return jax.lax.scan(body, first, (next_resets, actions))[1]

    return [np.asarray(x) for x in run(first, next_resets, jnp.asarray(gym["action"]))]


LONG_STEPS = {"CartPole-v1": 1500, "MountainCar-v0": 800, "Acrobot-v1": 1500, "Pendulum-v1": 800}


@pytest.mark.parametrize("env_id", IDS)
def test_long_runs_match_gymnasium_at_every_step(env_id):
    """Each step of long Gymnasium runs, from Gymnasium's state and step count: the observation
    (the next episode's first after an end), final observation, reward and both flags."""
    env = make(env_id)
    resets, gym = _gymnasium_episodes(env_id, seed=11, steps=LONG_STEPS[env_id])
    before = stack_states([native_state(env_id, s, int(t)) for s, t in zip(gym["before"], gym["elapsed"])])
    next_resets = stack_states([native_state(env_id, resets[e + 1]) for e in gym["episode"]])
    step = jax.jit(jax.vmap(lambda s, a, r: env.step_with_reset(jnp.zeros(env.noise_size), s, a, env.default_params, r)))
    obs, state, reward, terminated, truncated, info = step(before, jnp.asarray(gym["action"]), next_resets)
    np.testing.assert_allclose(info["final_observation"], gym["final_obs"], rtol=TOL, atol=TOL)
    np.testing.assert_allclose(obs, gym["obs"], rtol=TOL, atol=TOL)
    np.testing.assert_allclose(reward, gym["reward"], rtol=TOL, atol=TOL)
    np.testing.assert_array_equal(terminated, gym["terminated"])
    np.testing.assert_array_equal(truncated, gym["truncated"])
    ended = gym["terminated"] | gym["truncated"]
    np.testing.assert_array_equal(np.asarray(state.time), np.where(ended, 0, gym["elapsed"] + 1))
    limit = gymnasium.spec(env_id).max_episode_steps
    assert gym["truncated"].sum() >= 2 and (gym["elapsed"][gym["truncated"]] == limit - 1).all()
    success = np.asarray(info["success"])
    if env_id == "CartPole-v1":
        assert gym["terminated"].any()
        np.testing.assert_array_equal(success, gym["truncated"] & ~gym["terminated"])
    elif env_id != "Pendulum-v1":
        np.testing.assert_array_equal(success, gym["terminated"])


# Free-running, rounding differences grow: the upright pole (and the swung-up pendulum) is
# unstable, errors grow ~e^(0.08 t) per step, so float32's 1e-7 reaches 1e-5 after ~60 steps and
# even float64's 1e-16 becomes visible after a few hundred.
FREE_STEPS = {False: (50, TOL), True: (200, 1e-6)}


@pytest.mark.parametrize("x64", [False, True], ids=["float32", "float64"])
@pytest.mark.parametrize("env_id", IDS)
def test_free_running_trajectories_match_gymnasium(env_id, x64):
    steps, tol = FREE_STEPS[x64]
    resets, gym = _gymnasium_episodes(env_id, seed=5, steps=steps)
    with jax.enable_x64(x64):
        obs, final_obs, reward, terminated, truncated, _ = _native_run(env_id, resets, gym)
    first = gym["episode"] == 0
    np.testing.assert_allclose(final_obs[first], gym["final_obs"][first], rtol=tol, atol=tol)
    np.testing.assert_allclose(reward[first], gym["reward"][first], rtol=tol, atol=tol)
    np.testing.assert_array_equal(terminated[first], gym["terminated"][first])
    np.testing.assert_array_equal(truncated[first], gym["truncated"][first])


RESET_BOUNDS = {  # per state variable, Gymnasium's reset ranges
    "CartPole-v1": [(-0.05, 0.05)] * 4,
    "MountainCar-v0": [(-0.6, -0.4), (0.0, 0.0)],
    "Acrobot-v1": [(-0.1, 0.1)] * 4,
    "Pendulum-v1": [(-math.pi, math.pi), (-1.0, 1.0)],
}


@pytest.mark.parametrize("env_id", IDS)
def test_reset_distribution_matches_gymnasium(env_id):
    env = make(env_id)
    n = 20_000
    _, states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(7), n))
    native = np.stack([np.asarray(x) for name, x in vars(states).items() if name != "time"], 1)
    gym_env = gymnasium.make(env_id).unwrapped
    gym_states = []
    for seed in range(2000):
        gym_env.reset(seed=seed)
        gym_states.append(np.asarray(gym_env.state, np.float64))
    gym_states = np.stack(gym_states)
    assert (np.asarray(states.time) == 0).all()
    for dim, (low, high) in enumerate(RESET_BOUNDS[env_id]):
        for values in (native[:, dim], gym_states[:, dim]):
            assert values.min() >= low and values.max() <= high
        if low == high:
            continue
        width = high - low
        standard_error = width / math.sqrt(12 * n)
        assert abs(native[:, dim].mean() - (low + high) / 2) < 4 * standard_error
        assert abs(native[:, dim].std() - width / math.sqrt(12)) < 0.02 * width
        assert native[:, dim].min() < low + 0.01 * width and native[:, dim].max() > high - 0.01 * width
        assert abs(gym_states[:, dim].mean() - (low + high) / 2) < 4 * width / math.sqrt(12 * len(gym_states))


def test_step_auto_resets_and_keeps_the_final_observation():
    env = make("CartPole-v1")
    falling = native_state("CartPole-v1", [0.0, 0.0, 0.2, 2.0], time=7)
    obs, state, reward, terminated, truncated, info = jax.jit(env.step)(jax.random.key(3), falling, 1)
    assert bool(terminated) and not bool(truncated) and float(reward) == 1.0 and not bool(info["success"])
    assert float(info["final_observation"][2]) > env.default_params.theta_threshold
    assert int(state.time) == 0 and np.abs(np.asarray(obs)).max() <= 0.05
    np.testing.assert_array_equal(obs, env.observe(state))
    assert obs.dtype == jnp.float32 and info["penalty"].dtype == jnp.bool_


def test_time_limit_truncates_and_counts_as_success_for_cartpole():
    env = make("CartPole-v1", max_episode_steps=3)
    assert env.spec.max_steps == 3 and env.spec.kwargs == {"max_episode_steps": 3}
    _, state = env.reset(jax.random.key(0))
    step = jax.jit(env.step)
    flags = []
    for t in range(3):
        obs, state, reward, terminated, truncated, info = step(jax.random.key(t), state, t % 2)
        flags.append((bool(terminated), bool(truncated), bool(info["success"]), int(state.time)))
    assert flags == [(False, False, False, 1), (False, False, False, 2), (False, True, True, 0)]


@pytest.mark.parametrize("env_id, kwargs, field, value", [
    ("CartPole-v1", {"sutton_barto_reward": True}, "sutton_barto_reward", True),
    ("MountainCar-v0", {"goal_velocity": 0.01}, "goal_velocity", 0.01),
    ("Pendulum-v1", {"g": 9.81}, "g", 9.81),
])
def test_gymnasium_kwargs(env_id, kwargs, field, value):
    env = make(env_id, **kwargs)
    assert env.spec.kwargs == kwargs and np.isclose(getattr(env.default_params, field), value)
    rng = np.random.default_rng(0)
    states = random_states(env_id, rng, 200)
    actions = [random_action(env, rng) for _ in range(200)]
    obs, reward, terminated, _ = _step_from_states(env_id, states, actions, env.default_params)
    gym_obs, gym_reward, gym_terminated, margin = _gymnasium_steps(env_id, states, actions, **kwargs)
    np.testing.assert_allclose(obs, gym_obs, rtol=TOL, atol=TOL)
    np.testing.assert_allclose(reward, gym_reward, rtol=TOL, atol=TOL)
    _assert_flags_agree(terminated, gym_terminated, margin)
    assert len(set(gym_reward.tolist())) > 1 or env_id == "MountainCar-v0"


def test_params_are_vmappable():
    env = make("Pendulum-v1")
    params = jax.tree.map(lambda x: jnp.stack([x, x]), env.default_params).replace(g=jnp.asarray([10.0, 0.0]))
    _, state = env.reset(jax.random.key(0))
    step = jax.vmap(lambda p: env.step(jax.random.key(1), state, jnp.zeros(1), p))
    obs = step(params)[0]
    assert obs.shape == (2, 3) and float(obs[1, 2]) == pytest.approx(float(state.thdot))  # no gravity, no torque
    assert float(obs[0, 2]) != pytest.approx(float(state.thdot))


def test_bad_kwargs_are_one_sentence():
    from qlearn.errors import QlearnError

    with pytest.raises(QlearnError, match="g='strong'"):
        make("Pendulum-v1", g="strong")
    with pytest.raises(QlearnError, match="sutton_barto_reward"):
        make("CartPole-v1", sutton_barto_reward=1)
    with pytest.raises(QlearnError, match="allowed: max_episode_steps"):
        make("Acrobot-v1", torque_noise_max=0.1)
