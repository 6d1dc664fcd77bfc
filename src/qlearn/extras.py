"""qlearn's optional extras that bring env families in (pyproject.toml), and the sentence when one is missing.

    box2d    Gymnasium's Box2D envs (LunarLander-v3, BipedalWalker-v3, CarRacing-v3)
    mujoco   Gymnasium's MuJoCo envs (HalfCheetah-v5, Hopper-v5, ...)
    atari    the Arcade Learning Environment (ale-py, whose wheels carry the game ROMs): ALE/Pong-v5

Gymnasium registers its Box2D and MuJoCo ids itself and says which dependency is missing when one
is made (`qlearn.envs.registry` turns that into the extra's pip command). ALE ids are registered
by ale-py when it is imported (Gymnasium 1.x loads no plugins), so an ALE id imports it first:
`register_family`. This module imports no JAX: the CLI checks an id with it before anything starts.
"""

from __future__ import annotations

import importlib.util
import re

import gymnasium

from qlearn.errors import QlearnError

# Gymnasium's env families (the module prefix of their entry points) whose dependencies an extra installs.
GYMNASIUM_FAMILIES = {"gymnasium.envs.box2d": "box2d", "gymnasium.envs.mujoco": "mujoco"}
# The ALE's ids as Gymnasium spells them (`ALE/Pong-v5`) and the older ones ale-py registers too
# (`PongNoFrameskip-v4`, `BreakoutDeterministic-v4`); a plain `Pong-v4` is ALE's only when ale-py says so.
ALE_ID = re.compile(r"ALE/.+|[A-Z][A-Za-z0-9]*(NoFrameskip|Deterministic)-v[04]")


def pip_command(extra: str) -> str:
    """The command that installs qlearn's extra `extra`: "pip install 'qlearn[atari]'"."""
    return f"pip install 'qlearn[{extra}]'"


def extra_for_entry_point(entry_point) -> str | None:
    """The extra that installs what a Gymnasium entry point (a "module:Class" string or a class) needs."""
    module = entry_point.split(":")[0] if isinstance(entry_point, str) else getattr(entry_point, "__module__", "")
    return next((extra for prefix, extra in GYMNASIUM_FAMILIES.items() if module.startswith(prefix)), None)


def is_ale_id(env_id: str) -> bool:
    """Whether `env_id` is spelled as an Arcade Learning Environment id (`ALE/Pong-v5`, `PongNoFrameskip-v4`)."""
    return ALE_ID.fullmatch(env_id) is not None


def register_family(env_id: str) -> None:
    """Let Gymnasium know `env_id` when a family that registers on import has it: an ALE id (or any
    id Gymnasium does not know, while ale-py is installed) imports ale-py; an ALE id without it is
    one sentence naming `qlearn[atari]`. Other ids are left to the caller (known or not)."""
    if env_id in gymnasium.registry:
        return
    if is_ale_id(env_id) or importlib.util.find_spec("ale_py") is not None:
        register_ale_envs(env_id)


def register_ale_envs(env_id: str) -> None:
    """Import ale-py, which registers every ALE id with Gymnasium; without it, one sentence."""
    try:
        import ale_py
    except ImportError:
        raise QlearnError(f"{env_id} is an Atari game of the Arcade Learning Environment, which needs ale-py "
                          f"(its wheels carry the game ROMs) and it is not installed; {pip_command('atari')}.") from None
    gymnasium.register_envs(ale_py)  # a no-op that says why the import is there (Gymnasium's idiom)
