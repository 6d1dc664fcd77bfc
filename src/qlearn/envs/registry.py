"""`make(id, **kwargs)`: native envs by Gymnasium id, old ids as aliases, anything else host-side.

Native ids follow `gymnasium.make` exactly: the registered kwargs and time limit apply unless given,
so `gymnasium.make(env.spec.id, **env.spec.kwargs)` recreates the same env in Gymnasium (e.g.
`make("FrozenLake-v1", map_name="8x8")` keeps FrozenLake-v1's 100-step limit, as Gymnasium does).
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import logging
import re
from typing import Any, Callable, NamedTuple

import gymnasium
from gymnasium.utils import seeding

from qlearn.envs.acrobot import Acrobot
from qlearn.envs.cartpole import CartPole
from qlearn.envs.cliff_walking import CliffWalking
from qlearn.envs.core import NativeEnv, TabularEnv
from qlearn.envs.frozen_lake import FrozenLake
from qlearn.envs.gymnasium import HostEnv, NativeGymnasiumEnv
from qlearn.envs.mountain_car import MountainCar
from qlearn.envs.pendulum import Pendulum
from qlearn.envs.taxi import Taxi
from qlearn.errors import QlearnError

logger = logging.getLogger("qlearn")


class _Native(NamedTuple):
    constructor: Callable[..., NativeEnv]
    kwargs: dict[str, Any]
    max_episode_steps: int | None
    reward_threshold: float | None


# Gymnasium 1.x's registrations of the toy-text and classic-control envs (gymnasium/envs/__init__.py).
NATIVE = {
    "Taxi-v4": _Native(Taxi, {}, 200, 8.0),
    "FrozenLake-v1": _Native(FrozenLake, {"map_name": "4x4"}, 100, 0.70),
    "FrozenLake8x8-v1": _Native(FrozenLake, {"map_name": "8x8"}, 200, 0.85),
    "CliffWalking-v1": _Native(CliffWalking, {}, None, None),
    "CliffWalkingSlippery-v1": _Native(CliffWalking, {"is_slippery": True}, None, None),
    "CartPole-v1": _Native(CartPole, {}, 500, 475.0),
    "CartPole-v0": _Native(CartPole, {}, 200, 195.0),
    "MountainCar-v0": _Native(MountainCar, {}, 200, -110.0),
    "Acrobot-v1": _Native(Acrobot, {}, 500, -100.0),
    "Pendulum-v1": _Native(Pendulum, {}, 200, None),
}
# Ids from older Gymnasium / Gym releases (and the book) and the id that replaced each.
ALIASES = {
    "Taxi-v2": "Taxi-v4",
    "Taxi-v3": "Taxi-v4",
    "CliffWalking-v0": "CliffWalking-v1",
    "FrozenLake-v0": "FrozenLake-v1",
    "FrozenLake8x8-v0": "FrozenLake8x8-v1",
}


def native_ids() -> tuple[str, ...]:
    """The ids `make` builds as native (compiled) envs."""
    return tuple(NATIVE)


def is_native(env) -> bool:
    """Whether `env` (an env object or an id, aliases included) runs natively."""
    if isinstance(env, str):
        return env in NATIVE or env in ALIASES
    return isinstance(env, NativeEnv)


def _allowed_kwargs(constructor) -> list[str]:
    return [name for name in inspect.signature(constructor).parameters if not name.startswith("_")]


def _make_native(env_id: str, kwargs: dict) -> NativeEnv:
    native = NATIVE[env_id]
    allowed = _allowed_kwargs(native.constructor)
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        hint = " (render with to_gymnasium(env, render_mode=...))" if "render_mode" in unknown else ""
        raise QlearnError(f"make({env_id!r}) got unknown keyword(s) {', '.join(unknown)}; allowed: {', '.join(allowed)}{hint}.")
    call = {**native.kwargs, "max_episode_steps": native.max_episode_steps, **kwargs}
    env = native.constructor(**call)
    spec_kwargs = dict(kwargs)
    if isinstance(env, FrozenLake) and call.get("desc") is None and call.get("map_name") is None:
        spec_kwargs["desc"] = list(env.desc)  # a random map: Gymnasium would draw another one
    env.spec = dataclasses.replace(env.spec, id=env_id, reward_threshold=native.reward_threshold, kwargs=spec_kwargs)
    return env


def _unknown_id(env_id: str) -> QlearnError:
    candidates = list(dict.fromkeys([*NATIVE, *ALIASES, *gymnasium.registry.keys()]))
    close = difflib.get_close_matches(env_id, candidates, n=5, cutoff=0.5)
    hint = f"did you mean {', '.join(repr(c) for c in close)}?" if close else f"native ids are {', '.join(NATIVE)}."
    return QlearnError(f"{env_id!r} is neither a qlearn nor a Gymnasium env id; {hint}")


def make(env_id_or_env, **kwargs):
    """A native env for the toy-text and classic-control ids (and old aliases), else a `HostEnv`.

    Args:
        env_id_or_env: a Gymnasium id (`"Taxi-v4"`, `"CartPole-v1"`), an old id (`"Taxi-v3"`, which
            resolves with a one-line notice), a `gymnasium.Env`, or an env `make` already returned.
        **kwargs: the env's options (`is_rainy=True`, `map_name="8x8"`, `max_episode_steps=50`);
            for host envs they go to `gymnasium.make`.
    """
    env = env_id_or_env
    if isinstance(env, (NativeEnv, HostEnv, gymnasium.Env)):
        if kwargs:
            raise QlearnError(f"make got an env object and the options {sorted(kwargs)}; options only go with an id such as make('Taxi-v4', is_rainy=True).")
        return HostEnv(env) if isinstance(env, gymnasium.Env) else env
    if not isinstance(env, str):
        raise QlearnError(f"make got {type(env).__name__}; give an env id such as 'Taxi-v4' or a gymnasium.Env.")
    if env in ALIASES:
        logger.warning("qlearn: %r is now %r; using %s.", env, ALIASES[env], ALIASES[env])
        env = ALIASES[env]
    if env in NATIVE:
        return _make_native(env, kwargs)
    if env in gymnasium.registry:
        return HostEnv(_gymnasium_make(env, kwargs))
    raise _unknown_id(env)


# Gymnasium's env families whose dependencies one of qlearn's extras installs (pyproject.toml).
EXTRAS = {"gymnasium.envs.box2d": "box2d"}


def _gymnasium_make(env_id: str, kwargs: dict) -> gymnasium.Env:
    """`gymnasium.make(env_id, **kwargs)`; a missing dependency is one sentence with the pip command
    (qlearn's extra where one installs it, else the command Gymnasium's message gives)."""
    try:
        return gymnasium.make(env_id, **kwargs)
    except gymnasium.error.DependencyNotInstalled as error:
        raise QlearnError(f"{env_id} needs {missing_dependency(str(error))}, which is not installed; "
                          f"{install_command(env_id, str(error))}.") from None


def missing_dependency(message: str) -> str:
    """What a Gymnasium `DependencyNotInstalled` message says is missing ("Box2D", "MuJoCo", ...)."""
    match = re.match(r"\s*(.+?) is not installed", message)
    return match.group(1) if match else "a package"


def install_command(env_id: str, message: str) -> str:
    """The pip command that installs what `env_id` misses (`message`: Gymnasium's)."""
    entry_point = gymnasium.spec(env_id).entry_point
    module = entry_point.split(":")[0] if isinstance(entry_point, str) else getattr(entry_point, "__module__", "")
    for package, extra in EXTRAS.items():
        if module.startswith(package):
            return f"pip install 'qlearn[{extra}]'"
    package = re.search(r"pip install [\"']?([\w\-\[\],.=<>]+)", message)
    return f"pip install '{package.group(1)}'" if package else "install the package Gymnasium names for it"


def to_gymnasium(env: NativeEnv, params=None, render_mode: str | None = None, seed: int | None = None) -> gymnasium.Env:
    """A native env as a `gymnasium.Env` with Gymnasium's single-env semantics.

    Args:
        env: a native env (`make("Taxi-v4")`, `make("CartPole-v1")`).
        params: env params to run with (default `env.default_params`). Rendering always draws with
            Gymnasium's env for `env.spec.id` and `env.spec.kwargs`, whatever the params.
        render_mode: None, "ansi" or "rgb_array" for tabular envs; Gymnasium's render modes for
            classic-control envs.
        seed: seeds the env's generator, as a first `reset(seed=seed)` would.

    Tabular envs run their compiled native step with Discrete spaces; the time limit is part of the
    env (truncated is set by the native step), so no TimeLimit wrapper is needed. Calling `step`
    after an episode ended, without `reset`, raises `ResetNeeded`: the native step has already
    started the next episode. Classic-control envs come back as `gymnasium.make(env.spec.id,
    **env.spec.kwargs)`, which has the same dynamics but cannot take other params.
    """
    if isinstance(env, NativeEnv) and not isinstance(env, TabularEnv) and _is_plain_native(env):
        if params is not None:
            raise QlearnError(f"to_gymnasium({env!r}) runs Gymnasium's own {env.spec.id}, which cannot take params; "
                              "leave params out, or set the constants on the returned env's .unwrapped.")
        render = {} if render_mode is None else {"render_mode": render_mode}
        gym_env = gymnasium.make(env.spec.id, **render, **env.spec.kwargs)
        if seed is not None:
            gym_env.unwrapped.np_random = seeding.np_random(seed)[0]
        return gym_env
    return NativeGymnasiumEnv(env, params=params, render_mode=render_mode, seed=seed)


def _is_plain_native(env: NativeEnv) -> bool:
    """Whether `env` is a registered native env class itself (not a wrapper around one)."""
    return any(type(env) is native.constructor for native in NATIVE.values())
