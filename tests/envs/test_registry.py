"""make(): native ids, aliases, unknown ids and kwargs, time limits, host envs."""

import logging

import gymnasium
import numpy as np
import pytest

from qlearn.envs import HostEnv, Taxi, make, native_ids
from qlearn.envs.core import NO_TIME_LIMIT
from qlearn.envs.registry import is_native
from qlearn.errors import QlearnError


def test_the_native_ids_gymnasium_lacks_are_gyms_algorithmic_tasks_and_minatar():
    from qlearn.envs.algorithmic import TASKS
    from qlearn.envs.minatar.registration import MINATAR

    # MinAtar's ids are the minatar package's, in Gymnasium's registry only once minatar.gym registers them
    assert [i for i in native_ids() if i not in gymnasium.registry and i not in MINATAR] == list(TASKS)


@pytest.mark.parametrize("env_id", [i for i in native_ids() if i in gymnasium.registry])
def test_native_spec_matches_gymnasium_registry(env_id):
    env = make(env_id)
    registered = gymnasium.spec(env_id)
    assert env.spec.id == env_id and is_native(env) and is_native(env_id)
    assert env.spec.max_steps == registered.max_episode_steps
    assert env.spec.reward_threshold == registered.reward_threshold
    gym_env = gymnasium.make(env_id, **env.spec.kwargs)
    obs_space, action_space = gym_env.observation_space, gym_env.action_space
    if env.spec.is_tabular:
        assert env.spec.n_states == obs_space.n
    else:
        assert env.spec.obs_shape == obs_space.shape and env.spec.n_states is None
        np.testing.assert_array_equal(np.float32(env.spec.obs_low), obs_space.low)
        np.testing.assert_array_equal(np.float32(env.spec.obs_high), obs_space.high)
    if isinstance(action_space, gymnasium.spaces.Discrete):
        assert env.spec.n_actions == action_space.n and env.spec.action_shape == ()
    else:
        assert env.spec.n_actions is None and env.spec.action_shape == action_space.shape
        np.testing.assert_array_equal(np.float32(env.spec.action_low), action_space.low)
        np.testing.assert_array_equal(np.float32(env.spec.action_high), action_space.high)


@pytest.mark.parametrize(
    "old, new",
    [("Taxi-v2", "Taxi-v4"), ("Taxi-v3", "Taxi-v4"), ("CliffWalking-v0", "CliffWalking-v1"),
     ("FrozenLake-v0", "FrozenLake-v1"), ("FrozenLake8x8-v0", "FrozenLake8x8-v1")],
)
def test_alias_resolves_with_a_one_line_notice(old, new, caplog):
    with caplog.at_level(logging.WARNING, logger="qlearn"):
        env = make(old)
    assert env.spec.id == new
    (record,) = caplog.records
    assert record.getMessage() == f"qlearn: {old!r} is now {new!r}; using {new}."


def test_unknown_id_lists_close_matches():
    with pytest.raises(QlearnError, match="'Taxi-v4'") as error:
        make("Taxi-v9")
    assert "\n" not in str(error.value)
    with pytest.raises(QlearnError, match="FrozenLake"):
        make("FrozenLak-v1")


def test_unknown_kwarg_names_the_allowed_ones():
    with pytest.raises(QlearnError, match="is_rainy, fickle_passenger"):
        make("Taxi-v4", raining=True)
    with pytest.raises(QlearnError, match="to_gymnasium"):
        make("CliffWalking-v1", render_mode="ansi")


def test_bad_values_raise_qlearn_error():
    with pytest.raises(QlearnError, match="rainy_probability"):
        Taxi(rainy_probability=1.5)
    with pytest.raises(QlearnError, match="max_episode_steps"):
        make("Taxi-v4", max_episode_steps=0)
    with pytest.raises(QlearnError, match="is_slippery"):
        make("FrozenLake-v1", is_slippery="yes")
    with pytest.raises(QlearnError):
        make(42)


def test_max_episode_steps_override_recreates_in_gymnasium():
    env = make("Taxi-v4", max_episode_steps=50, is_rainy=True)
    assert env.spec.max_steps == 50 and int(env.default_params.max_steps) == 50
    assert env.spec.kwargs == {"max_episode_steps": 50, "is_rainy": True}
    assert gymnasium.make(env.spec.id, **env.spec.kwargs).spec.max_episode_steps == 50


def test_frozen_lake_limits_follow_gymnasium_make():
    assert make("FrozenLake-v1", map_name="8x8").spec.max_steps == 100  # as gymnasium.make does
    assert make("FrozenLake8x8-v1").spec.max_steps == 200
    random_map = make("FrozenLake-v1", map_name=None)
    assert random_map.spec.n_states == 64 and len(random_map.spec.kwargs["desc"]) == 8
    recreated = gymnasium.make(random_map.spec.id, **random_map.spec.kwargs).unwrapped
    assert ["".join(c.decode() for c in row) for row in recreated.desc] == random_map.desc


def test_cliff_walking_has_no_time_limit_by_default():
    env = make("CliffWalking-v1")
    assert env.spec.max_steps is None and int(env.default_params.max_steps) == NO_TIME_LIMIT
    assert gymnasium.make("CliffWalking-v1").spec.max_episode_steps is None
    assert make("CliffWalking-v1", max_episode_steps=100).spec.max_steps == 100


def test_host_env_for_blackjack():
    env = make("Blackjack-v1")
    assert isinstance(env, HostEnv) and not is_native(env)
    # Its Tuple(Discrete(32), Discrete(11), Discrete(2)) observation is one mixed-radix state index.
    assert env.spec.id == "Blackjack-v1" and env.spec.n_actions == 2 and env.spec.n_states == 32 * 11 * 2
    obs, info = env.reset(seed=0)
    raw, _ = gymnasium.make("Blackjack-v1").reset(seed=0)
    assert obs == (raw[0] * 11 + raw[1]) * 2 + raw[2] == env.observation(raw)
    obs, reward, terminated, truncated, info = env.step(0)
    assert isinstance(terminated, bool)
    env.close()


def test_host_env_spec_from_spaces():
    cartpole = make(gymnasium.make("CartPole-v1"))
    assert isinstance(cartpole, HostEnv) and cartpole.spec.obs_shape == (4,) and cartpole.spec.n_actions == 2 and cartpole.spec.max_steps == 500
    pendulum = make(gymnasium.make("Pendulum-v1"))
    assert pendulum.spec.n_actions is None and pendulum.spec.action_shape == (1,)
    assert pendulum.spec.action_low == (-2.0,) and pendulum.spec.action_high == (2.0,)
    assert make(cartpole) is cartpole


class _NeedsMuJoCo(gymnasium.Env):
    def __init__(self):
        raise gymnasium.error.DependencyNotInstalled('MuJoCo is not installed, run `pip install "gymnasium[mujoco]"`')


def test_a_missing_dependency_is_one_sentence_with_its_pip_command():
    gymnasium.register("QlearnNeedsMuJoCo-v0", entry_point=_NeedsMuJoCo)
    try:
        with pytest.raises(QlearnError) as refusal:
            make("QlearnNeedsMuJoCo-v0")
        assert str(refusal.value) == ("QlearnNeedsMuJoCo-v0 needs MuJoCo, which is not installed; "
                                      "pip install 'gymnasium[mujoco]'.")
    finally:
        del gymnasium.registry["QlearnNeedsMuJoCo-v0"]


def test_box2d_envs_name_qlearns_extra():
    try:
        import Box2D  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("Box2D is installed here: LunarLander-v3 makes")
    for env_id in ("LunarLander-v3", "CarRacing-v3"):
        with pytest.raises(QlearnError) as refusal:
            make(env_id)
        assert str(refusal.value) == f"{env_id} needs Box2D, which is not installed; pip install 'qlearn[box2d]'."
