"""`make(id, **kwargs)`: native envs by Gymnasium id, old ids as aliases, anything else host-side.

Native ids follow `gymnasium.make` exactly: the registered kwargs and time limit apply unless given,
so `gymnasium.make(env.spec.id, **env.spec.kwargs)` recreates the same env in Gymnasium (e.g.
`make("FrozenLake-v1", map_name="8x8")` keeps FrozenLake-v1's 100-step limit, as Gymnasium does).
"""

from __future__ import annotations

import dataclasses
import difflib
from importlib import import_module
import inspect
import logging
import re
from typing import Any, Callable, NamedTuple

import gymnasium
from gymnasium.utils import seeding

import qlearn.envs.atari as atari
from qlearn.envs.acrobot import Acrobot
from qlearn.envs.algorithmic.gymnasium_face import AlgorithmicGymnasiumEnv
from qlearn.envs.algorithmic.registration import REGISTERED_STEPS, constructor as algorithmic_constructor
from qlearn.envs.algorithmic.tape import AlgorithmicEnv
from qlearn.envs.algorithmic.tasks import TASKS
from qlearn.envs.cartpole import CartPole
from qlearn.envs.cliff_walking import CliffWalking
from qlearn.envs.core import NativeEnv, TabularEnv
from qlearn.envs.frozen_lake import FrozenLake
from qlearn.envs.gymnasium import HostEnv, NativeGymnasiumEnv
from qlearn.envs.minatar.game import MinAtarGame
from qlearn.envs.minatar.gymnasium_face import minatar_gymnasium
from qlearn.envs.minatar.registration import MINATAR
from qlearn.envs.mountain_car import MountainCar
from qlearn.envs.pendulum import Pendulum
from qlearn.envs.tabular_table import from_gymnasium as compiled_from_table, has_table
from qlearn.envs.taxi import Taxi
from qlearn.errors import QlearnError
from qlearn.extras import extra_for_entry_point, is_ale_id, pip_command, register_family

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
# gym 0.19's algorithmic tasks (removed from gym in 0.20, never in Gymnasium): native only.
NATIVE.update({task_id: _Native(algorithmic_constructor(task_id), {}, REGISTERED_STEPS, task.reward_threshold)
               for task_id, task in TASKS.items()})
# MinAtar's games under the `minatar` package's Gymnasium ids (minimal action sets).
NATIVE.update({game_id: _Native(constructor, {}, max_steps, None) for game_id, (constructor, max_steps) in MINATAR.items()})
# Ids from older Gymnasium / Gym releases (and the book) and the id that replaced each.
ALIASES = {
    "Taxi-v2": "Taxi-v4",
    "Taxi-v3": "Taxi-v4",
    "CliffWalking-v0": "CliffWalking-v1",
    "FrozenLake-v0": "FrozenLake-v1",
    "FrozenLake8x8-v0": "FrozenLake8x8-v1",
}


def register(env_id: str, constructor: Callable[..., NativeEnv], *, max_episode_steps: int | None = None,
             reward_threshold: float | None = None, kwargs: dict[str, Any] | None = None) -> None:
    """Register a native env of your own, so `make(env_id)` builds it; a module that calls this when
    imported is named on the command line as `module:env_id`.

    Args:
        env_id: the id, without a colon (`"Corridor-v0"`).
        constructor: builds the env from keyword options; it takes `max_episode_steps`, which
            `make` passes (`max_episode_steps` below unless the caller gives one).
        max_episode_steps, reward_threshold, kwargs: as in `gymnasium.register`.
    """
    if not isinstance(env_id, str) or not env_id or ":" in env_id:
        raise QlearnError(f"register got env_id={env_id!r}; give an id without a colon, such as 'Corridor-v0'.")
    if not callable(constructor) or "max_episode_steps" not in _allowed_kwargs(constructor):
        raise QlearnError(f"register({env_id!r}) got {constructor!r}; give a callable that takes max_episode_steps "
                          "(and the env's other options) and returns a qlearn.envs.NativeEnv.")
    if env_id in NATIVE and NATIVE[env_id].constructor is not constructor:
        raise QlearnError(f"{env_id!r} is already a native env id; register yours under another id.")
    NATIVE[env_id] = _Native(constructor, dict(kwargs or {}), max_episode_steps, reward_threshold)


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
    """A native env for the toy-text, classic-control and algorithmic ids (and old aliases), else a `HostEnv`.

    A Gymnasium env (an id or an object) with Discrete spaces and a toy-text `P` table is compiled
    from its table when the table matches its own `step` (`qlearn.envs.tabular_table`); one whose
    table disagrees trains through the host loop, after a one-sentence notice.

    Args:
        env_id_or_env: a Gymnasium id (`"Taxi-v4"`, `"CartPole-v1"`), gym's algorithmic ids
            (`"Copy-v0"`), an old id (`"Taxi-v3"`, which resolves with a one-line notice), an
            Atari id as Gymnasium spells it (`"ALE/Pong-v5"`, which imports ale-py first),
            `"module:EnvId"` (imports `module`, which registers `EnvId` with Gymnasium or
            `qlearn.envs.register`, then makes it), a `gymnasium.Env`, or an env `make` already
            returned.
        **kwargs: the env's options (`is_rainy=True`, `map_name="8x8"`, `max_episode_steps=50`);
            for host envs they go to `gymnasium.make`.
    """
    env = env_id_or_env
    if isinstance(env, (NativeEnv, HostEnv, gymnasium.Env)):
        if kwargs:
            raise QlearnError(f"make got an env object and the options {sorted(kwargs)}; options only go with an id such as make('Taxi-v4', is_rainy=True).")
        return from_gymnasium_env(env) if isinstance(env, gymnasium.Env) else env
    if not isinstance(env, str):
        raise QlearnError(f"make got {type(env).__name__}; give an env id such as 'Taxi-v4' or a gymnasium.Env.")
    if env in ALIASES:
        logger.warning("qlearn: %r is now %r; using %s.", env, ALIASES[env], ALIASES[env])
        env = ALIASES[env]
    if env in NATIVE:
        return _make_native(env, kwargs)
    if ":" in env:
        env_id = _import_registering(env)
        if env_id in NATIVE:  # a native env of the user's own (`register`)
            native = _make_native(env_id, kwargs)
            native.spec = dataclasses.replace(native.spec, id=env)
            return native
        return from_gymnasium_env(_gymnasium_make(env_id, kwargs), env, kwargs)
    register_family(env)  # ALE ids: ale-py registers them when imported
    if is_ale_id(env) and env in gymnasium.registry and kwargs.get("obs_type", "rgb") != "ram":
        return _make_atari(env, kwargs)
    if env in gymnasium.registry:
        return from_gymnasium_env(_gymnasium_make(env, kwargs))
    raise _unknown_id(env)


def _make_atari(env_id: str, kwargs: dict) -> HostEnv:
    """An ALE game's screens inside the DQN papers' preprocessing (`qlearn.envs.atari`)."""
    base = _gymnasium_make(env_id, atari.atari_kwargs(env_id, kwargs))
    return HostEnv(base, (atari.preprocess,)) if atari.is_image_space(base.observation_space) else HostEnv(base)


def _import_registering(module_and_id: str) -> str:
    """Import the module of `"module:EnvId"` (which registers `EnvId` with Gymnasium): the `EnvId`."""
    module, _, env_id = module_and_id.partition(":")
    try:
        import_module(module)
    except Exception as exc:  # any failure inside a user's module is theirs to see, in one line
        raise QlearnError(f"{module_and_id!r}: importing the module {module!r} failed ({type(exc).__name__}: {exc}); "
                          "check that it is installed or on PYTHONPATH and imports on its own.") from None
    if env_id not in gymnasium.registry and env_id not in NATIVE:
        close = difflib.get_close_matches(env_id, [*gymnasium.registry, *NATIVE], n=3, cutoff=0.5)
        hint = f"did you mean {', '.join(repr(f'{module}:{c}') for c in close)}?" if close else \
            "it must call gymnasium.register(id=..., entry_point=...) or qlearn.envs.register when imported."
        raise QlearnError(f"{module_and_id!r}: the module {module!r} imported but registers no env {env_id!r} (with Gymnasium or "
                          f"qlearn.envs.register); {hint}")
    return env_id


def from_gymnasium_env(gym_env: gymnasium.Env, env_id: str | None = None, kwargs: dict | None = None):
    """A Gymnasium env as qlearn trains it: compiled from its toy-text `P` table when it has one that
    matches its own step (`tabular_table.from_gymnasium`), else a `HostEnv`; `env_id` (a
    `module:EnvId` string) is what the spec and a run's record call it."""
    if has_table(gym_env):
        compiled = compiled_from_table(gym_env, env_id, kwargs)
        if compiled is not None:
            return compiled
    host = HostEnv(gym_env)
    if env_id is not None:
        host.spec = dataclasses.replace(host.spec, id=env_id, kwargs=dict(kwargs or {}))
    return host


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
    extra = extra_for_entry_point(gymnasium.spec(env_id).entry_point)
    if extra is not None:
        return pip_command(extra)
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
    if isinstance(env, AlgorithmicEnv):  # gym's Tuple actions and text render
        return AlgorithmicGymnasiumEnv(env, params=params, render_mode=render_mode, seed=seed)
    if isinstance(env, MinAtarGame):  # the minatar package's own env (qlearn[minatar])
        return minatar_gymnasium(env, params=params, render_mode=render_mode, seed=seed)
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
