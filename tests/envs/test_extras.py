"""The extras that bring env families in: ALE ids through ale-py, MuJoCo and Box2D ids naming qlearn's extra."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium
import pytest

from qlearn.errors import QlearnError
from qlearn.extras import is_ale_id

ROOT = Path(__file__).resolve().parents[2]
ATARI_SENTENCE = ("{} is an Atari game of the Arcade Learning Environment, which needs ale-py (its wheels carry "
                  "the game ROMs) and it is not installed; pip install 'qlearn[atari]'.")


def fresh_python(script: str) -> dict:
    """Run `script` in a fresh interpreter (ale-py not imported yet, so Gymnasium has no ALE id);
    the JSON it prints last."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT / "src"), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=180, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("env_id, ale", [("ALE/Pong-v5", True), ("ALE/MontezumaRevenge-v5", True),
                                         ("PongNoFrameskip-v4", True), ("BreakoutDeterministic-v4", True),
                                         ("CartPole-v1", False), ("Taxy-v3", False), ("HalfCheetah-v5", False)])
def test_ale_ids_are_known_by_their_spelling(env_id, ale):
    assert is_ale_id(env_id) is ale


def test_an_ale_id_resolves_to_a_host_env_with_gymnasiums_spaces():
    pytest.importorskip("ale_py")
    made = fresh_python(
        "import json, gymnasium, qlearn\n"
        "before = 'ALE/Pong-v5' in gymnasium.registry\n"
        "env = qlearn.make('ALE/Pong-v5')\n"
        "gym_env = gymnasium.make('ALE/Pong-v5')\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(json.dumps({'before': before, 'host': env.is_host, 'id': env.spec.id, 'n_actions': env.spec.n_actions,\n"
        "    'obs_shape': list(env.spec.obs_shape), 'obs': [list(obs.shape), str(obs.dtype)],\n"
        "    'gym_actions': int(gym_env.action_space.n), 'gym_obs': list(gym_env.observation_space.shape),\n"
        "    'old_id': qlearn.make('PongNoFrameskip-v4').spec.obs_shape}))\n")
    assert made["before"] is False  # Gymnasium 1.x knows ALE ids only once ale-py is imported
    assert made["host"] and made["id"] == "ALE/Pong-v5"
    assert made["n_actions"] == made["gym_actions"] == 6
    # The screens [210, 160, 3] train as the DQN papers' 4 stacked 84x84 gray frames (qlearn.envs.atari).
    assert made["gym_obs"] == [210, 160, 3]
    assert made["obs_shape"] == [84, 84, 4] and made["obs"] == [[84, 84, 4], "uint8"]
    assert made["old_id"] == [84, 84, 4]


def test_the_cli_accepts_an_ale_id_before_jax_starts():
    pytest.importorskip("ale_py")
    checked = fresh_python("import json, sys\nfrom qlearn.cli import _api\n_api.check_env_id('ALE/Breakout-v5')\n"
                           "print(json.dumps({'jax': 'jax' in sys.modules}))\n")
    assert checked == {"jax": False}


@pytest.fixture
def without_ale_py(monkeypatch):
    """As if ale-py were not installed: its import fails and Gymnasium has no ALE id."""
    monkeypatch.setitem(sys.modules, "ale_py", None)  # `import ale_py` raises ImportError
    registry = type(gymnasium.registry)({env_id: spec for env_id, spec in gymnasium.registry.items()
                                         if not str(spec.entry_point).startswith("ale_py")})
    monkeypatch.setattr(gymnasium, "registry", registry)


@pytest.mark.parametrize("env_id", ["ALE/Pong-v5", "BreakoutNoFrameskip-v4"])
def test_a_missing_ale_py_is_one_sentence_naming_the_atari_extra(without_ale_py, env_id):
    from qlearn.cli import _api
    from qlearn.envs import make

    for resolve in (make, _api.check_env_id):
        with pytest.raises(QlearnError) as refusal:
            resolve(env_id)
        assert str(refusal.value) == ATARI_SENTENCE.format(env_id)


def test_an_unknown_id_without_ale_py_is_still_an_unknown_id(without_ale_py):
    from qlearn.envs import make

    with pytest.raises(QlearnError, match="neither a qlearn nor a Gymnasium env id; did you mean 'Taxi-v3'"):
        make("Taxy-v3")


def test_a_missing_mujoco_is_one_sentence_naming_the_mujoco_extra(monkeypatch):
    from qlearn.envs import make

    # As if mujoco were not installed: its import fails, and Gymnasium's MuJoCo modules import afresh.
    monkeypatch.setitem(sys.modules, "mujoco", None)
    for name in [name for name in sys.modules if name.startswith("gymnasium.envs.mujoco")]:
        monkeypatch.delitem(sys.modules, name)
    for env_id in ("HalfCheetah-v5", "Hopper-v5"):
        with pytest.raises(QlearnError) as refusal:
            make(env_id)
        assert str(refusal.value) == f"{env_id} needs MuJoCo, which is not installed; pip install 'qlearn[mujoco]'."
