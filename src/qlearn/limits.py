"""How much memory qlearn may take, and estimates of what a run would allocate, checked up front.

A size that cannot fit (a replay buffer of 10^9 transitions, layers of 10^8 units, an ad id near
10^9 that makes every table 10^9 wide) would otherwise take minutes of swapping or die with a
MemoryError or a C++ abort deep inside XLA. Every place that allocates by a user-given size
estimates the bytes first, with the arithmetic below, and `check_fits` refuses with one sentence:
how much it would take, the limit that applies and how to raise it.

The limit is `QLEARN_MAX_MEMORY` (bytes, or with a K, M, G or T suffix, powers of 1024), or by
default `DEFAULT_FRACTION` of this machine's memory (the physical memory, or the cgroup limit of a
container when that is lower). The estimators count the arrays a program really materialises;
they are estimates of the big terms (a few arrays of the largest shape), not exact accounting.
"""

from __future__ import annotations

import math
import numbers
import os
import re
from pathlib import Path
from typing import Sequence

from qlearn.errors import QlearnError

ENV_VAR = "QLEARN_MAX_MEMORY"
DEFAULT_FRACTION = 0.75  # of the machine's memory: leaves room for the OS, XLA's own buffers and copies
FALLBACK_MEMORY = 8 * 1024**3  # when the machine's memory cannot be read
FLOAT32 = 4
FLOAT64 = 8
_SUFFIXES = {"": 1, "B": 1, "K": 1024, "M": 1024**2, "G": 1024**3, "T": 1024**4}


# -- the limit ------------------------------------------------------------------------------------
def parse_bytes(text: str) -> int:
    """"1500000", "512M", "1.5G", "2 GiB" -> bytes (K, M, G, T are powers of 1024)."""
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([kKmMgGtT]?)(?:i?[bB])?\s*", str(text))
    value = float(match.group(1)) * _SUFFIXES[match.group(2).upper()] if match else float("nan")
    if not math.isfinite(value) or value < 1:
        raise QlearnError(f"{ENV_VAR}={text!r} is not an amount of memory; give bytes or a number with a K, M, G or "
                          f"T suffix, e.g. {ENV_VAR}=16G.")
    return int(value)


def machine_memory_bytes() -> int | None:
    """This machine's memory in bytes: physical memory, or a container's cgroup limit if lower."""
    sizes = []
    try:
        sizes.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        sizes.append(_meminfo_total())
    sizes.append(_cgroup_limit())
    sizes = [size for size in sizes if size and size > 0]
    return min(sizes) if sizes else None


def _meminfo_total() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _cgroup_limit() -> int | None:
    for name in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(name).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and int(text) < 2**60:  # "max" or a huge number means no limit
            return int(text)
    return None


def max_memory_bytes() -> int:
    """The bytes one qlearn allocation may take: QLEARN_MAX_MEMORY, or a fraction of the machine's."""
    text = os.environ.get(ENV_VAR, "").strip()
    if text:
        return parse_bytes(text)
    return int(DEFAULT_FRACTION * (machine_memory_bytes() or FALLBACK_MEMORY))


def _limit_source() -> str:
    if os.environ.get(ENV_VAR, "").strip():
        return f"set by {ENV_VAR}"
    machine = machine_memory_bytes()
    if machine is None:
        return "qlearn's default, as this machine's memory could not be read"
    return f"{DEFAULT_FRACTION:.0%} of this machine's {format_bytes(machine)}"


def format_bytes(nbytes: float) -> str:
    """1536 -> "1.5 KiB"; very large numbers stay readable ("3.7e+06 TiB")."""
    if not math.isfinite(nbytes):
        return "an unknown amount"
    for unit, size in (("TiB", 1024**4), ("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if nbytes >= size:
            value = nbytes / size
            return f"{value:.3g} {unit}" if value < 1e6 else f"{value:.2g} {unit}"
    return f"{int(nbytes)} bytes"


def check_fits(nbytes: float, what: str, hint: str) -> None:
    """Refuse `what` in one sentence when it would take more than `max_memory_bytes()`.

    Args:
        nbytes: the estimated bytes (a float, so products of huge sizes never overflow).
        what: what would be allocated, e.g. "a replay buffer of 1,000,000,000 transitions".
        hint: how to make it smaller, e.g. "give a smaller --buffer-size".
    """
    limit = max_memory_bytes()
    if not nbytes <= limit:  # also refuses a NaN estimate
        raise QlearnError(f"{what[:1].upper()}{what[1:]} would take {format_bytes(nbytes)} of memory, more than the "
                          f"limit of {format_bytes(limit)} ({_limit_source()}); {hint}, or raise the limit with "
                          f"{ENV_VAR}=64G.")


# -- estimators (bytes, as floats) ----------------------------------------------------------------
def transition_bytes(obs_size: int, obs_itemsize: int = FLOAT32) -> float:
    """One replay-buffer row of one env: obs and next_obs, action, reward, priority, two flags."""
    return 2.0 * obs_size * obs_itemsize + 3 * FLOAT32 + 2


def replay_buffer_bytes(capacity: int, obs_size: int, lanes: int = 1, obs_itemsize: int = FLOAT32) -> float:
    """A replay buffer of `capacity` transitions in each of `lanes` (seeds x grid points)."""
    return float(capacity) * transition_bytes(obs_size, obs_itemsize) * lanes


def frame_replay_bytes(capacity: int, frame_size: int, lanes: int = 1) -> float:
    """A replay of `capacity` single uint8 frames of `frame_size` pixels (stacks rebuilt when
    sampled: `qlearn.agents.frame_replay`), with each row's action, reward and two flags."""
    return float(capacity) * (frame_size + 2 * FLOAT32 + 2) * lanes


def dense_parameters(layer_sizes: Sequence[int]) -> float:
    """Weights and biases of dense layers of these widths, input first: [4, 64, 64, 2] -> 4610."""
    sizes = [float(size) for size in layer_sizes]
    return sum(fan_in * fan_out + fan_out for fan_in, fan_out in zip(sizes[:-1], sizes[1:]))


def network_bytes(n_parameters: float, lanes: int = 1, copies: float = 1.0) -> float:
    """float32 parameters times `copies` (online, target, gradient, optimiser moments) per lane."""
    return float(n_parameters) * FLOAT32 * copies * lanes


def metrics_bytes(seeds: int, grid_points: int, episodes: int, columns: int, itemsize: int = FLOAT32) -> float:
    """Per-episode training metrics: seeds x grid points x episodes x columns numbers."""
    return float(seeds) * grid_points * episodes * columns * itemsize


def dense_table_bytes(rows: int, width: int, itemsize: int = FLOAT64, copies: float = 1.0) -> float:
    """A [rows, width] table (a policy's probabilities per ad, a one-hot encoding) in `copies`."""
    return float(rows) * width * itemsize * copies


def bandit_simulation_bytes(arms: int, horizon: int, runs: int, state_bytes_per_run: float = 0.0,
                            draws_per_arm: int = 6) -> float:
    """What `qlearn.bandits.simulate` materialises for `runs` runs of `horizon` steps.

    Per step of the horizon: the regret curve (float32) and three PRNG keys drawn before the scan
    (8 bytes each, about three times over while they are split). Per run: the strategy's state
    (`state_bytes_per_run`, e.g. `pytree_bytes` of its abstract init; a sliding window's ring
    buffer is in it), the pulls per arm, `draws_per_arm` words per arm of the random bits and
    posterior intermediates of a step, and the per-run totals.
    """
    per_step = FLOAT32 + 3 * 8 * 3
    per_run = state_bytes_per_run + float(arms) * FLOAT32 * (1 + draws_per_arm) + 8 * FLOAT32
    return float(horizon) * per_step + float(runs) * per_run


def pytree_bytes(tree) -> float:
    """Bytes of the arrays of a pytree, abstract (`jax.eval_shape`) or concrete."""
    import jax

    return float(sum(math.prod(leaf.shape) * leaf.dtype.itemsize for leaf in jax.tree.leaves(tree)
                     if hasattr(leaf, "shape")))


# -- counts ---------------------------------------------------------------------------------------
INT32_MAX = 2**31 - 1  # steps and indices are int32 inside the compiled programs


def check_count(value, name: str, least: int = 1, most: int = INT32_MAX, hint: str = "") -> int:
    """`value` as an int, or one sentence if it is not a whole number in [least, most] (NaN,
    infinity, 2.5 and 10**30 included: the compiled loops count in int32)."""
    try:
        whole = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value) \
            and int(value) == value
    except (TypeError, ValueError, OverflowError):
        whole = False
    if not whole or not least <= int(value) <= most:
        raise QlearnError(f"{name} must be a whole number from {least:,} to {most:,}, got {value!r}"
                          f"{'; ' + hint if hint else ''}.")
    return int(value)


def check_finite(value, name: str, least: float | None = None, most: float | None = None,
                 strict: bool = False) -> float:
    """`value` as a float, or one sentence if it is NaN, infinite or outside [least, most]
    (`strict`: outside (least, most))."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise QlearnError(f"{name} must be a number, got {value!r}.") from None
    low_ok = least is None or (number > least if strict else number >= least)
    high_ok = most is None or (number < most if strict else number <= most)
    if not math.isfinite(number) or not (low_ok and high_ok):
        if least is not None and most is not None:
            bounds = f" in {'(' if strict else '['}{least:g}, {most:g}{')' if strict else ']'}"
        elif least == 0 and strict:
            bounds = " above 0 (positive)"
        elif least is not None:
            bounds = f" {'above' if strict else 'at least'} {least:g}"
        else:
            bounds = "" if most is None else f" {'below' if strict else 'at most'} {most:g}"
        raise QlearnError(f"{name} must be a finite number{bounds}, got {value!r}.")
    return number
