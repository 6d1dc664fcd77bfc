"""The deep-agent side of `qlearn train`: presets, DQN options and env wrappers from the flags.

`qlearn train CartPole-v1 --algo dqn` with no DQN option trains the env's tuned preset; any flag
the user gives wins over the preset's value.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Optional

from qlearn.errors import QlearnError

PANEL = "Deep Q-learning (--algo q-network / dqn)"
# Defaults when neither the user nor a preset sets them.
TABULAR_DEFAULTS = {"gamma": 0.9, "epsilon": 0.1, "episodes": 10_000}
DEEP_DEFAULTS = {"gamma": 0.99, "epsilon": 1.0, "epsilon_min": 0.05, "steps": 100_000, "episodes": 100_000}
Q_NETWORK_DEFAULTS = {"gamma": 0.9, "epsilon": 0.1, "episodes": 10_000}


def parse_hidden(text: Optional[str]) -> tuple[int, ...] | None:
    """"64,64" -> (64, 64); None stays None."""
    if text is None:
        return None
    try:
        units = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise QlearnError(f"--hidden {text!r} is not a comma-separated list of layer sizes; e.g. --hidden 64,64.") from None
    if not units or min(units) < 1:
        raise QlearnError(f"--hidden {text!r} needs at least one layer of at least 1 unit; e.g. --hidden 64,64.")
    return units


def parse_bins(text: Optional[str]) -> list[int] | None:
    """"6,6,12,12" (bins per observation dimension) or "10" (every dimension)."""
    if text is None:
        return None
    try:
        bins = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise QlearnError(f"--discretize {text!r} is not a bin count or a comma list of them; e.g. --discretize 6,6,12,12.") from None
    if not bins or min(bins) < 1:
        raise QlearnError(f"--discretize {text!r} needs bin counts of at least 1.")
    return bins


def deep_config(config, algo: str, options: dict[str, Any], train_options: dict[str, Any], preset: Optional[str]):
    """`config` with the deep agent's settings: preset (named, or the env's default when no DQN
    option is given), then the user's options on top.

    Args:
        config: the TrainConfig built from the tabular flags (None where the user gave none).
        options: DQNConfig fields from the flags (None where not given).
        train_options: TrainConfig fields from the flags (None where not given).
        preset: the --preset name, or None.
    """
    from qlearn.agents.dqn import DQNConfig, q_network_config
    from qlearn.envs.registry import ALIASES
    from qlearn.presets import DEFAULT_PRESETS, apply_preset

    given = {k: v for k, v in options.items() if v is not None}
    given_train = {k: v for k, v in train_options.items() if v is not None}
    base = q_network_config() if algo == "q-network" else DQNConfig()
    config = dataclasses.replace(config, dqn=dataclasses.replace(base, **given))
    if preset is None and algo == "dqn" and not given:
        preset = DEFAULT_PRESETS.get(ALIASES.get(config.env, config.env))
    if preset is not None:
        config = apply_preset(config, preset, explicit=set(given) | set(given_train))
        defaults = {}
    else:
        defaults = Q_NETWORK_DEFAULTS if algo == "q-network" else DEEP_DEFAULTS
    fill = {k: v for k, v in defaults.items() if k not in given_train}
    return dataclasses.replace(config, **fill, **given_train)
