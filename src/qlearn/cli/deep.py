"""The deep-agent side of `qlearn train`: presets, DQN options and env wrappers from the flags.

`qlearn train CartPole-v1 --algo dqn` with no DQN option trains the env's tuned preset; any flag
the user gives wins over the preset's value.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Optional

import qlearn.cli._api as _api
from qlearn.errors import QlearnError

PANEL = "Deep Q-learning (--algo q-network / dqn / pqn)"
PQN_PANEL = "PQN (--algo pqn)"
WRAPPERS_PANEL = "Environment wrappers"
# Defaults when neither the user nor a preset sets them.
TABULAR_DEFAULTS = {"gamma": 0.9, "epsilon": 0.1, "episodes": 10_000}
DEEP_DEFAULTS = {"gamma": 0.99, "epsilon": 1.0, "epsilon_min": 0.05, "steps": 100_000, "episodes": 100_000}
Q_NETWORK_DEFAULTS = {"gamma": 0.9, "epsilon": 0.1, "episodes": 10_000}
CONTINUOUS_DEFAULTS = {"gamma": 0.99, "steps": 100_000, "episodes": 100_000}
CONTINUOUS_PANEL = "Continuous control (--algo td3 / sac)"


def parse_bins(text: Optional[str]) -> list[int] | int | None:
    """"6,6,12,12" (bins per observation dimension) or "10" (every dimension: an int)."""
    if text is None:
        return None
    try:
        bins = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise QlearnError(f"--discretize {text!r} is not a bin count or a comma list of them; e.g. --discretize 6,6,12,12.") from None
    if not bins or min(bins) < 1:
        raise QlearnError(f"--discretize {text!r} needs bin counts of at least 1.")
    return bins[0] if len(bins) == 1 else bins


def wrappers_from_flags(discretize: Optional[str], discrete_actions: Optional[int]) -> list[dict[str, Any]]:
    """TrainConfig.wrappers from --discretize and --discrete-actions, in that order."""
    wrappers = []
    if discretize is not None:
        wrappers.append({"kind": "discretize", "bins": parse_bins(discretize)})
    if discrete_actions is not None:
        wrappers.append({"kind": "discrete_actions", "n": discrete_actions})
    return wrappers


def deep_config(config, algo: str, options: dict[str, Any], train_options: dict[str, Any], preset: Optional[str]):
    """`config` with the deep agent's settings: preset (named, or the env's default when no DQN
    option is given), then the user's options on top.

    Args:
        config: the TrainConfig built from the flags the user gave.
        options: DQNConfig fields the user gave.
        train_options: TrainConfig fields the user gave.
        preset: the --preset name, or None.
    """
    presets = _api.presets()
    continuous_fields = {f.name for f in dataclasses.fields(_api.continuous_config_class())}
    continuous = {k: v for k, v in train_options.items() if k in continuous_fields}
    train_options = {k: v for k, v in train_options.items() if k not in continuous_fields}
    if continuous and algo not in _api.CONTINUOUS_ALGOS:
        named = ", ".join("--" + name.replace("_", "-") for name in continuous)
        raise QlearnError(f"{named} apply to --algo td3 and --algo sac, not {algo}; drop them or change --algo.")
    _api.check_deep_options(algo, options)
    config = dataclasses.replace(config, dqn=dataclasses.replace(_api.default_deep_config(algo), **options))
    if continuous:
        config = dataclasses.replace(config, continuous=_api.continuous_config_class()(**continuous))
    if preset is None and not options:
        preset = presets.default_preset(algo, _api.ENV_ALIASES.get(config.env, config.env))
    if preset is not None:
        config = presets.apply_preset(config, preset, explicit=set(options) | set(train_options) | set(continuous))
        defaults = {}
    else:
        defaults = Q_NETWORK_DEFAULTS if algo == "q-network" else CONTINUOUS_DEFAULTS if algo in \
            _api.CONTINUOUS_ALGOS else DEEP_DEFAULTS
    fill = {k: v for k, v in defaults.items() if k not in train_options}
    return dataclasses.replace(config, **fill, **train_options)
