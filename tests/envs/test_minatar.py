"""MinAtar's games against the `minatar` package: the same start, actions and random outcomes
give the same observations, rewards and terminations, step for step, over many episodes."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import qlearn
from qlearn.errors import QlearnError
from tests.envs.minatar_reference import qlearn_rollout, reference

pytest.importorskip("minatar")

GAMES = {"MinAtar/Breakout-v1": "breakout", "MinAtar/Asterix-v1": "asterix", "MinAtar/Freeway-v1": "freeway",
         "MinAtar/SpaceInvaders-v1": "space_invaders"}
STEPS = 3000
# Freeway's random play never crosses the road: mostly "up" makes the runs score.
ACTION_PROBABILITIES = {"MinAtar/Freeway-v1": [0.2, 0.7, 0.1]}


def split_noise(env, row: np.ndarray):
    """(sticky, game step's, reset's) uniforms of one step's noise row."""
    game_end = 1 + env.step_noise
    return row[:1], row[1:game_end], row[game_end:]


def check_parity(env_id: str, seed: int, steps: int = STEPS, **options):
    env = qlearn.make(env_id, **options)
    rng = np.random.default_rng(seed)
    noise = rng.random((steps + 1, env.noise_size), dtype=np.float32)
    actions = rng.choice(env.spec.n_actions, steps, p=ACTION_PROBABILITIES.get(env_id))
    first_obs, (obs, final_obs, rewards, terminated, truncated) = qlearn_rollout(env, noise, actions)
    ref, scripted = reference(GAMES[env_id], **{k: v for k, v in options.items() if k != "max_episode_steps"})
    action_set = np.asarray(env.action_set)

    scripted.feed(split_noise(env, noise[0])[2])
    ref.reset()
    np.testing.assert_array_equal(first_obs, ref.state())
    episodes = 0
    for t in range(steps):
        sticky, game, reset_noise = split_noise(env, noise[t + 1])
        scripted.feed([*sticky, *game])
        reward, done = ref.act(int(action_set[actions[t]]))
        np.testing.assert_array_equal(final_obs[t], ref.state(), err_msg=f"seed {seed} step {t}")
        assert rewards[t] == reward, f"seed {seed} step {t}"
        assert bool(terminated[t]) == bool(done), f"seed {seed} step {t}"
        if done or truncated[t]:
            episodes += 1
            scripted.feed(reset_noise)
            ref.reset()
            # minatar 1.0.15 keeps the last action across reset; its repository since resets it
            # to no-op (kenjyoung/MinAtar, tests/test_sticky_reset.py), as qlearn does.
            ref.last_action = 0
        np.testing.assert_array_equal(obs[t], ref.state(), err_msg=f"seed {seed} step {t} (after reset)")
    return episodes, float(rewards.sum())


@pytest.mark.parametrize("env_id", list(GAMES))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_steps_match_minatar(env_id, seed):
    episodes, total_reward = check_parity(env_id, seed)
    assert episodes >= 1 and total_reward > 0  # the run crossed a reset and scored


def test_sticky_actions_off_and_time_limit_match_minatar():
    episodes, _ = check_parity("MinAtar/Breakout-v1", 3, steps=600, sticky_action_prob=0.0, max_episode_steps=7)
    assert episodes >= 600 // 7


def test_observation_is_the_grid_of_channels():
    env = qlearn.make("MinAtar/Breakout-v1")
    assert env.spec.obs_shape == (10, 10, 4) and env.spec.n_actions == 3 and env.spec.max_steps == 1000


def test_bad_sticky_probability_is_one_sentence():
    with pytest.raises(QlearnError, match="sticky_action_prob=1.5"):
        qlearn.make("MinAtar/Breakout-v1", sticky_action_prob=1.5)


def random_breakout_state(rng: np.random.Generator):
    """A Breakout state anywhere on the grid: ball, direction, paddle, a random wall, strike."""
    ball_x, ball_y = int(rng.integers(0, 10)), int(rng.integers(0, 9))
    bricks = rng.random((10, 10)) < 0.3
    bricks[ball_y, ball_x] = False
    bricks[9] = False
    if rng.random() < 0.2:
        bricks[:] = False  # the wall comes back at the bottom row
    return {"ball_x": ball_x, "ball_y": ball_y, "ball_dir": int(rng.integers(0, 4)), "pos": int(rng.integers(0, 10)),
            "brick_map": bricks.astype(float), "strike": bool(rng.random() < 0.5), "last_x": ball_x,
            "last_y": ball_y, "terminal": False}


def test_breakout_one_step_from_any_state_matches_minatar():
    import jax.numpy as jnp

    from qlearn.envs.minatar.breakout import BreakoutState

    env = qlearn.make("MinAtar/Breakout-v1", sticky_action_prob=0.0)
    params = env.default_params
    step = jax.jit(lambda s, a: env.step_env(jnp.zeros(env.noise_size), s, a, params))
    ref, scripted = reference("breakout", sticky_action_prob=0.0)
    rng = np.random.default_rng(7)
    for case in range(400):
        fields, action = random_breakout_state(rng), int(rng.integers(0, 3))
        state = BreakoutState(ball_x=jnp.int32(fields["ball_x"]), ball_y=jnp.int32(fields["ball_y"]),
                              ball_dir=jnp.int32(fields["ball_dir"]), paddle=jnp.int32(fields["pos"]),
                              last_x=jnp.int32(fields["last_x"]), last_y=jnp.int32(fields["last_y"]),
                              bricks=jnp.asarray(fields["brick_map"] > 0), strike=jnp.bool_(fields["strike"]),
                              last_action=jnp.int32(0), time=jnp.int32(0))
        for name, value in fields.items():
            setattr(ref.env, name, value.copy() if isinstance(value, np.ndarray) else value)
        scripted.feed([0.5])
        reward, done = ref.act(int(env.action_set[action]))
        next_state, q_reward, q_terminated, _ = step(state, action)
        np.testing.assert_array_equal(np.asarray(env.observe(next_state)), ref.state(), err_msg=f"case {case}")
        assert (float(q_reward), bool(q_terminated)) == (reward, done), f"case {case}"
        assert bool(next_state.strike) == ref.env.strike, f"case {case}"


def test_every_minatar_game_has_its_dqn_preset_by_default():
    from qlearn.envs.minatar.registration import MINATAR
    from qlearn.presets import default_preset, preset_algos

    for env_id in MINATAR:
        name = default_preset("dqn", env_id)
        assert name == f"minatar-{env_id.split('/')[1][:-3].lower()}" and preset_algos(name) == ("dqn",)
