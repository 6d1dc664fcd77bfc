"""The one check of click rates every bandit and A/B-test entry point shares (no JAX: the A/B test
planner and the CLI use it before anything is compiled)."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from qlearn.errors import QlearnError


def check_rates(rates: Sequence[float], name: str = "click rates") -> np.ndarray:
    """[K] float64 rates, at least two (one per arm), each in [0, 1]; else one sentence saying which."""
    try:
        values = np.asarray([float(r) for r in rates], dtype=np.float64)
    except (TypeError, ValueError):
        raise QlearnError(f"The {name} {rates!r} are not numbers; give them like 0.10,0.11,0.12.") from None
    if values.size < 2:
        raise QlearnError(f"Give at least two {name} (one per arm: a bandit or an A/B test compares arms), "
                          f"got {values.size}.")
    bad = [float(v) for v in values if not 0.0 <= v <= 1.0]
    if bad:
        raise QlearnError(f"The {name} must be probabilities: {bad[0]:g} is outside [0, 1]; give e.g. 0.10,0.12.")
    return values
