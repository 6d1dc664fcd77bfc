"""Everything the CLI takes from the rest of qlearn, in one place, imported only when asked for.

The `qlearn` command must print help, list runs and refuse bad input without importing JAX, so no
module of `qlearn.cli` imports the library at module level: they call the functions here. When a
module moves (the training package, the jax-free configs), this file is the one to change.

The "jax-free stand-ins" at the bottom repeat a few facts the library keeps in modules that import
JAX today (the algo names, the env ids, reading a run record); `tests/cli/test_api_catalog.py`
checks that they agree with the library, and they give way to the library's own once its config
and run-record modules import no JAX.
"""

from __future__ import annotations

import dataclasses
import difflib
from pathlib import Path
from typing import Any

from qlearn.errors import QlearnError
from qlearn.timings import phase


# -- the config dataclasses (read for the options of `train` and `tune`) -------------------------
def train_config_class():
    """`TrainConfig` (jax-free)."""
    from qlearn.training.config import TrainConfig

    return TrainConfig


def dqn_config_class():
    """`DQNConfig` (jax-free)."""
    from qlearn.agents.dqn_config import DQNConfig

    return DQNConfig


def continuous_config_class():
    """`ContinuousConfig`, TD3's and SAC's own settings (jax-free)."""
    from qlearn.agents.continuous_config import ContinuousConfig

    return ContinuousConfig


def default_deep_config(algo: str):
    """The settings a deep `algo` starts from (chapter 5's Q-network, a DQN's, PQN's, TD3's or SAC's)."""
    from qlearn.training.config import default_deep_config as build

    return build(algo)


def pqn_config_class():
    """`PQNConfig` (jax-free)."""
    from qlearn.agents.pqn_config import PQNConfig

    return PQNConfig


def deep_config_class(algo: str):
    """The config class of a deep algo's `dqn` field (jax-free): PQNConfig for pqn, else DQNConfig."""
    from qlearn.training.config import deep_config_class as config_class

    return config_class(algo)


def deep_field_names() -> set[str]:
    """The names of every deep agent's config fields (DQNConfig's and PQN's own)."""
    return {f.name for cls in (dqn_config_class(), pqn_config_class()) for f in dataclasses.fields(cls)}


def check_deep_options(algo: str, given: dict) -> None:
    """Refuse deep options the algo has no use for (`qlearn.agents.pqn_config.check_given`)."""
    from qlearn.agents.pqn_config import check_given

    check_given(algo, given)


def grid_params() -> tuple[str, ...]:
    """The TrainConfig fields a list turns into a grid axis."""
    from qlearn.training.config import GRID_PARAMS

    return tuple(GRID_PARAMS)


def q_network_config():
    """The book's chapter 5 Q-network's `DQNConfig`."""
    from qlearn.agents.dqn_config import q_network_config as build

    return build()


def presets():
    """The presets module (jax-free): `PRESETS`, `DEFAULT_PRESETS`, `apply_preset`."""
    import qlearn.presets as module

    return module


# -- the heavy library (imported when a command does its work) ----------------------------------
def library(name: str):
    """The module `name`, its import timed as the job's `import` phase (`qlearn.timings`)."""
    import importlib

    with phase("import"):
        return importlib.import_module(name)


def training():
    """`prepare`, `train`, `run`."""
    return library("qlearn.training")


def runs():
    """The run folder module: `load`, `evaluate_run`, checkpoints, `save_result`."""
    return library("qlearn.runs")


def trackers():
    return library("qlearn.trackers")


def tune_module():
    """`parse_grid`, `tune`."""
    return library("qlearn.tune")


def native_env_constructor(env_id: str):
    """The constructor of a native env id (aliases resolved), or None for a Gymnasium-only id."""
    from qlearn.envs import registry

    native = registry.NATIVE.get(ENV_ALIASES.get(env_id, env_id))
    return None if native is None else native.constructor


def solve_optimal(env: str, gamma: float, **env_kwargs):
    optimal = library("qlearn.mdp").optimal
    with phase("evaluate"):
        return optimal(env, gamma=gamma, **env_kwargs)


def play(*args, **kwargs):
    from qlearn.watch import play as play_run

    return play_run(*args, **kwargs)


# -- the names the CLI checks before JAX starts ---------------------------------------------------
# The algos, explorations and tie breaks come from the library's own names module; the env ids
# below are stand-ins, because qlearn.envs.registry imports the (JAX) envs themselves.
from qlearn.agents.algos import ALGOS, CONTINUOUS_ALGOS, DEEP_ALGOS, EXPLORATIONS, TABULAR_RULES, TIE_BREAKS  # noqa: E402,F401

TUNABLE_ALGOS = (*TABULAR_RULES, *DEEP_ALGOS)
# qlearn.envs.registry: the native ids (gym's algorithmic tasks are qlearn's alone); the older ids are aliases.
NATIVE_ENV_IDS = ("Taxi-v4", "FrozenLake-v1", "FrozenLake8x8-v1", "CliffWalking-v1", "CliffWalkingSlippery-v1",
                  "CartPole-v1", "CartPole-v0", "MountainCar-v0", "Acrobot-v1", "Pendulum-v1",
                  "Copy-v0", "RepeatCopy-v0", "DuplicatedInput-v0", "Reverse-v0", "ReversedAddition-v0",
                  "ReversedAddition3-v0", "MinAtar/Asterix-v1", "MinAtar/Breakout-v1", "MinAtar/Freeway-v1", "MinAtar/Seaquest-v1",
                  "MinAtar/SpaceInvaders-v1")
ENV_ALIASES = {"Taxi-v2": "Taxi-v4", "Taxi-v3": "Taxi-v4", "CliffWalking-v0": "CliffWalking-v1",
               "FrozenLake-v0": "FrozenLake-v1", "FrozenLake8x8-v0": "FrozenLake8x8-v1"}


def check_env_id(env_id: str) -> None:
    """Refuse an id that is neither qlearn's nor registered with Gymnasium (registry.make's sentence)."""
    if env_id in ENV_ALIASES or env_id in NATIVE_ENV_IDS or ":" in env_id:
        return  # `module:EnvId`: make() imports the module and names what is wrong
    import gymnasium  # its registry of ids imports no JAX

    from qlearn.extras import register_family

    register_family(env_id)  # ALE ids: ale-py registers them when imported (or says it is missing)
    if env_id in gymnasium.registry:
        return
    candidates = list(dict.fromkeys([*NATIVE_ENV_IDS, *ENV_ALIASES, *gymnasium.registry.keys()]))
    close = difflib.get_close_matches(env_id, candidates, n=5, cutoff=0.5)
    hint = f"did you mean {', '.join(repr(c) for c in close)}?" if close else f"native ids are {', '.join(NATIVE_ENV_IDS)}."
    raise QlearnError(f"{env_id!r} is neither a qlearn nor a Gymnasium env id; {hint}")


def read_record(path: Path) -> dict[str, Any]:
    """run.json of `path`, or a one-sentence error for a missing, corrupt or foreign folder (jax-free)."""
    from qlearn.runs.listing import read_record as read

    return read(path)


def list_runs(root: Path):
    """The runs under `root`, newest first, and a sentence per broken folder (`RunListing`, jax-free)."""
    from qlearn.runs.listing import list_runs as listing

    return listing(Path(root))


def check_settings(values: dict[str, Any]) -> None:
    """The checks of `training.validate` that need nothing built, with its sentences, so that a bad
    --algo, --seeds or rate stops before JAX starts (MERGE: `validate(TrainConfig(**values))`).

    Args:
        values: TrainConfig fields as parsed from the flags (missing: not given).
    """
    if values.get("algo", "q-learning") not in ALGOS:
        raise QlearnError(f"Unknown algo {values['algo']!r}; choose one of {', '.join(ALGOS)}.")
    for name in ("episodes", "seeds", "eval_episodes", "chunk_steps", "solve_episodes"):
        least = 0 if name == "eval_episodes" else 1
        if values.get(name) is not None and values[name] < least:
            raise QlearnError(f"{name} must be a whole number >= {least}, got {values[name]!r}.")
    for name in ("alpha", "gamma", "epsilon", "epsilon_min"):
        given = values.get(name)
        for v in given if isinstance(given, list) else [given]:
            if v is not None and not 0.0 <= v <= 1.0:
                raise QlearnError(f"{name} must be between 0 and 1, got {v!r}.")
    if values.get("exploration", EXPLORATIONS[0]) not in EXPLORATIONS:
        raise QlearnError(f"Unknown exploration {values['exploration']!r}; choose epsilon-greedy, boltzmann or greedy.")
    if values.get("tie_break", TIE_BREAKS[0]) not in TIE_BREAKS:
        raise QlearnError(f"tie_break must be 'random' or 'first', got {values['tie_break']!r}.")
