"""Argument checks shared by the native envs; each failure is one `QlearnError` sentence."""

from __future__ import annotations

import math
import numbers

from qlearn.errors import QlearnError


def check_flag(name: str, value) -> bool:
    """`value` as a bool, or a QlearnError when it is not True/False."""
    if not isinstance(value, (bool,)) and not (hasattr(value, "dtype") and value.dtype == bool):
        raise QlearnError(f"{name}={value!r} is not allowed; use True or False.")
    return bool(value)


def check_probability(name: str, value, *, open_low: bool = False) -> float:
    """`value` as a float in [0, 1] ((0, 1] with `open_low`), else a QlearnError."""
    low = "(0" if open_low else "[0"
    if not isinstance(value, numbers.Real) or isinstance(value, bool):
        raise QlearnError(f"{name}={value!r} is not a number; give a probability in {low}, 1].")
    value = float(value)
    if not (0.0 <= value <= 1.0) or (open_low and value == 0.0):
        raise QlearnError(f"{name}={value!r} is outside {low}, 1]; give a probability such as 0.8.")
    return value


def check_max_steps(value) -> int | None:
    """A positive int time limit or None (no limit), else a QlearnError."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise QlearnError(
            f"max_episode_steps={value!r} is not allowed; give a positive int, or None for no time limit."
        )
    return int(value)


def check_real(name: str, value, example: str) -> float:
    """`value` as a finite float, else a QlearnError (`example` shows a good value)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise QlearnError(f"{name}={value!r} is not allowed; give a finite number such as {name}={example}.")
    return float(value)
