"""MinAtar's games against the `minatar` package: the same start, actions and random outcomes
give the same observations, rewards and terminations, step for step, over many episodes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import qlearn
from qlearn.errors import QlearnError
from tests.envs.minatar_reference import qlearn_rollout, reference

pytest.importorskip("minatar")

GAMES = {"MinAtar/Breakout-v1": "breakout", "MinAtar/Asterix-v1": "asterix", "MinAtar/Freeway-v1": "freeway",
         "MinAtar/Seaquest-v1": "seaquest", "MinAtar/SpaceInvaders-v1": "space_invaders"}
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


def seaquest_lists(state) -> dict:
    """The package's lists of a qlearn Seaquest state: active slots in list order."""
    def listed(objects, *fields):
        slots = [int(i) for i in np.argsort(np.asarray(objects.order)) if bool(objects.active[i])]
        return [[int(getattr(objects, f)[i]) if f not in ("rightward",) else bool(objects.rightward[i]) for f in fields]
                for i in slots]

    return {"f_bullets": listed(state.friendly, "x", "y", "rightward"),
            "e_bullets": listed(state.enemy_bullets, "x", "y", "rightward"),
            "e_fish": listed(state.fish, "x", "y", "rightward", "timer"),
            "e_subs": listed(state.subs, "x", "y", "rightward", "timer", "shot"),
            "divers": listed(state.divers, "x", "y", "rightward", "timer")}


def seaquest_scalars(state) -> dict:
    names = {"oxygen": "oxygen", "diver_count": "divers_held", "sub_x": "sub_x", "sub_y": "sub_y",
             "sub_or": "sub_right", "e_spawn_speed": "spawn_speed", "e_spawn_timer": "spawn_timer",
             "d_spawn_timer": "diver_timer", "move_speed": "move_speed", "ramp_index": "ramp_index",
             "shot_timer": "shot_timer", "surface": "surface"}
    return {ref_name: getattr(state, name).item() for ref_name, name in names.items()}


def stirred_seaquest(state, rng: np.random.Generator):
    """`state` with its rare moments made likely: timers at zero (moves, shots and spawns at once),
    5 or 6 divers held, little oxygen, the sub at the surface, a ramped speed."""
    zero_some = lambda timers: jnp.where(jnp.asarray(rng.random(timers.shape) < 0.5), 0, timers)  # noqa: E731
    subs = state.subs.replace(timer=zero_some(state.subs.timer), shot=zero_some(state.subs.shot))
    divers = np.flatnonzero(np.asarray(state.divers.active))
    if divers.size and rng.random() < 0.5:  # the sub where a diver is (pick-ups with 5 or 6 held)
        i = rng.choice(divers)
        x = state.divers.x[i]  # facing away from a wall it touches, as play leaves it
        state = state.replace(sub_x=x, sub_y=state.divers.y[i],
                              sub_right=jnp.where(x == 9, True, jnp.where(x == 0, False, state.sub_right)))
    enemies = np.flatnonzero(np.asarray(subs.active))
    if enemies.size and rng.random() < 0.5:
        # a friendly bullet on an enemy sub, going its way: both move, and the sub meets it in its
        # own turn, where it still shoots
        i = rng.choice(enemies)
        bullet = int(np.argmin(np.asarray(state.friendly.active)))
        friendly = state.friendly
        friendly = friendly.replace(active=friendly.active.at[bullet].set(True), x=friendly.x.at[bullet].set(subs.x[i]),
                                    y=friendly.y.at[bullet].set(subs.y[i]),
                                    rightward=friendly.rightward.at[bullet].set(subs.rightward[i]),
                                    order=friendly.order.at[bullet].set(state.next_order))
        state = state.replace(friendly=friendly, next_order=state.next_order + 1)
    return state.replace(
        subs=subs, fish=state.fish.replace(timer=zero_some(state.fish.timer)),
        divers=state.divers.replace(timer=zero_some(state.divers.timer)),
        divers_held=jnp.int32(rng.choice([-1, 0, 1, 5, 6])), oxygen=jnp.int32(rng.choice([0, 1, 3, 150, 200])),
        sub_y=jnp.int32(rng.choice([0, 1, int(state.sub_y)])), surface=jnp.bool_(rng.random() < 0.3),
        spawn_timer=jnp.int32(rng.choice([0, 1])), diver_timer=jnp.int32(rng.choice([0, 1])),
        move_speed=jnp.int32(rng.integers(2, 6)), spawn_speed=jnp.int32(rng.integers(1, 21)),
        ramp_index=jnp.int32(rng.integers(0, 6)), shot_timer=jnp.int32(rng.choice([0, 2])))


@pytest.mark.slow
def test_seaquest_one_step_from_stirred_states_matches_minatar():
    """Random play rarely holds 5 divers or has a sub shoot as it leaves the screen: step both
    from states where such moments are likely, and compare the whole state after the step."""
    env = qlearn.make("MinAtar/Seaquest-v1")
    params = env.default_params
    step = jax.jit(lambda u, s, a: env.step_env(u, s, a, params))
    rng = np.random.default_rng(11)
    noise = rng.random((2001, env.noise_size), dtype=np.float32)
    _, states = seaquest_states(env, noise, rng.integers(0, 6, 2000))
    ref, scripted = reference("seaquest")
    compared = 0
    for t in rng.choice(2000, 300, replace=False):
        state = stirred_seaquest(jax.tree.map(lambda x: x[t], states), rng)
        for name, value in {**seaquest_scalars(state), **seaquest_lists(state)}.items():
            setattr(ref.env, name, value)
        ref.env.terminal = False
        ref.last_action = int(state.last_action)
        u, action = noise[t + 1], int(rng.integers(0, 6))
        scripted.feed(u[:1 + env.step_noise])
        reward, done = ref.act(int(env.action_set[action]))
        next_state, q_reward, q_terminated, _ = step(jnp.asarray(u), state, action)
        np.testing.assert_array_equal(np.asarray(env.observe(next_state)), ref.state(), err_msg=f"step {t}")
        assert (float(q_reward), bool(q_terminated)) == (reward, done), f"step {t}"
        assert seaquest_scalars(next_state) == {k: getattr(ref.env, k) for k in seaquest_scalars(next_state)}
        assert seaquest_lists(next_state) == {k: [[bool(v) if isinstance(v, (bool, np.bool_)) else int(v) for v in item]
                                                  for item in getattr(ref.env, k)] for k in seaquest_lists(next_state)}
        compared += 1
    assert compared == 300


def seaquest_states(env, noise, actions):
    """Every state of a Seaquest rollout (stacked), after its first reset."""
    params = env.default_params
    _, state = env.reset_with_noise(jnp.asarray(noise[0]), params)

    def one(state, xs):
        u, a = xs
        _, state, *_ = env.step_with_noise(u, state, a, params)
        return state, state

    return jax.lax.scan(one, state, (jnp.asarray(noise[1:]), jnp.asarray(actions)))


def test_to_gymnasium_is_the_minatar_packages_env_with_the_same_game():
    from qlearn.envs.registry import to_gymnasium

    env = qlearn.make("MinAtar/Asterix-v1", sticky_action_prob=0.0, max_episode_steps=50)
    gym_env = to_gymnasium(env, seed=3)
    assert gym_env.action_space.n == 5 and gym_env.observation_space.shape == (10, 10, 4)
    assert gym_env.unwrapped.game.sticky_action_prob == 0.0 and gym_env.spec.max_episode_steps == 50
    obs, _ = gym_env.reset(seed=3)
    np.testing.assert_array_equal(obs, np.asarray(env.reset(jax.random.key(0))[0]))  # Asterix starts fixed


def test_the_gymnasium_face_draws_uint8_pictures_for_gifs():
    from qlearn.envs.registry import to_gymnasium

    pytest.importorskip("seaborn")  # minatar's palette
    gym_env = to_gymnasium(qlearn.make("MinAtar/Breakout-v1"), render_mode="rgb_array")
    gym_env.reset(seed=0)
    frame = gym_env.render()
    assert frame.dtype == np.uint8 and frame.shape == (160, 160, 3)
    # the paddle's cell (row 9, column 4) is drawn in its channel's colour, the empty cell above it black
    assert frame[9 * 16 + 8, 4 * 16 + 8].any() and not frame[8 * 16 + 8, 4 * 16 + 8].any()
