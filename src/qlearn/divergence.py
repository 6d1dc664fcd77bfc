"""Divergence: non-finite numbers in a training state, found per lane, and non-finite options refused.

A lane that diverged has a NaN or an infinity in its loss, parameters or Q-values; from then on
nothing it does means anything (a NaN Q-value makes every action "greedy" at random, a NaN
parameter spreads to all the others within a few gradient steps). The run code checks the state
after each chunk and stops with one sentence, keeping the last checkpoint whose numbers were all
finite. The check is a pure function over any pytree with a leading lane axis, so it runs on the
host between chunks or inside the compiled program alike.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from qlearn.errors import QlearnError, TrainingDiverged


def non_finite_lanes(tree: Any, xp=jnp) -> jax.Array | np.ndarray | None:
    """[L] bool: True for each lane holding a NaN or an infinity anywhere in `tree`.

    `tree` is any pytree whose array leaves have a leading lane axis [L, ...]; integer and
    boolean leaves are always finite and are skipped. A tree without float leaves gives None.
    `xp` is the array module: `jax.numpy` (traceable, for use inside a compiled program) or
    `numpy` (on the host: no XLA program at all, where `jnp` would compile an `isfinite` and an
    `all` for every leaf shape, about a second of a short run's start-up).
    """
    leaves = [xp.asarray(leaf) for leaf in jax.tree.leaves(tree)]
    flags = [~xp.isfinite(leaf).reshape(leaf.shape[0], -1).all(axis=1)
             for leaf in leaves if jnp.issubdtype(leaf.dtype, jnp.inexact)]  # jnp knows bfloat16
    if not flags:
        return None
    return xp.stack(flags).any(axis=0)


@dataclasses.dataclass(frozen=True)
class DivergedLane:
    """One lane whose numbers stopped being finite.

    Attributes:
        lane: index in the run's lanes; point: its grid point; seed: its seed index within it.
        step: its env step count when the non-finite numbers were found (the end of a chunk).
        parts: what is not finite, among the names given (e.g. "loss", "parameters", "Q-values").
    """

    lane: int
    point: int
    seed: int
    step: int
    parts: tuple[str, ...]


def find_diverged_lanes(parts: Mapping[str, Any], steps: Any, seeds: int) -> list[DivergedLane]:
    """Every lane with a non-finite number in any of `parts`, earliest step first.

    Args:
        parts: name -> pytree with a leading lane axis [L, ...], e.g. {"loss": state.loss,
            "parameters": state.params, "Q-values": state.q}; a None value is skipped.
        steps: [L] int env steps of each lane (the agent's step counter).
        seeds: seeds per grid point (lane = point * seeds + seed, as in TrainResult).
    """
    steps = np.asarray(steps).reshape(-1)
    flagged = {name: lanes for name, tree in parts.items() if tree is not None
               for lanes in [non_finite_lanes(tree, xp=np)] if lanes is not None}
    found = []
    for lane in range(steps.shape[0]):
        names = tuple(name for name, lanes in flagged.items() if lanes[lane])
        if names:
            found.append(DivergedLane(lane, lane // seeds, lane % seeds, int(steps[lane]), names))
    return sorted(found, key=lambda d: (d.step, d.lane))


def divergence_sentence(lanes: Sequence[DivergedLane], n_points: int, hint: str, checkpoint_kept: bool = True) -> str:
    """'Seed 2 diverged by step 12,345: its Q-values are not finite, so ...; <hint>.' (the first
    lane named); `checkpoint_kept`: whether a checkpoint of finite numbers is on disk."""
    first = lanes[0]
    where = f"seed {first.seed}" if n_points == 1 else f"seed {first.seed} of grid point {first.point}"
    others = "" if len(lanes) == 1 else f" (and {len(lanes) - 1} more lane{'s' if len(lanes) > 2 else ''})"
    what = _join(first.parts)
    plural = len(first.parts) > 1 or (first.parts[0].endswith("s") and not first.parts[0].endswith("ss"))
    verb = "are" if plural else "is"
    kept = ("the last checkpoint with finite numbers is kept" if checkpoint_kept
            else "nothing was saved (it diverged within its first chunk)")
    return (f"{where.capitalize()} diverged by step {first.step:,}{others}: its {what} {verb} not finite, "
            f"so training stopped and {kept}; {hint}.")


def learning_rate_hint(name: str, value: Any) -> str:
    """The usual remedy: 'try a smaller learning rate (now 1e+03)'."""
    return f"try a smaller {name} (now {_number(value)})"


def raise_if_diverged(parts: Mapping[str, Any], steps: Any, seeds: int, n_points: int, hint: str,
                      checkpoint_kept: bool = True) -> None:
    """Raise `TrainingDiverged` (carrying every diverged lane) if any lane is not finite.

    Call it before the chunk is checkpointed, so that the checkpoint on disk stays finite;
    `checkpoint_kept` says whether there is one (the sentence says what is kept)."""
    lanes = find_diverged_lanes(parts, steps, seeds)
    if lanes:
        raise TrainingDiverged(divergence_sentence(lanes, n_points, hint, checkpoint_kept), lanes)


# -- options -----------------------------------------------------------------------------------------
def check_finite_options(config: Any) -> None:
    """Refuse a NaN or an infinity anywhere among a config dataclass's numeric fields.

    Walks the fields of `config` (TrainConfig, with its DQNConfig and schedules inside) by
    `dataclasses.fields`, into lists (grids), tuples and dicts (env options); one sentence names
    the first non-finite value by its option and field, e.g. "--learning-rate
    (dqn.learning_rate) is inf; ...". The option is the innermost field of a `...Config` class
    (a schedule's `start` is reported as the option that holds the schedule).
    """
    for found in _numbers(config, "", "", None):
        path, option, value, default = found
        if not math.isfinite(value):
            example = f", such as its default {_number(default)}" if _is_number(default) else ""
            label = option if option == "--" + path.replace("_", "-") else f"{option} ({path})"
            raise QlearnError(f"{label} is {_number(value)}, but numeric options must be finite "
                              f"numbers; give a finite value{example}.")


def _numbers(value: Any, path: str, option: str, default: Any):
    """(field path, option, float value, the option's default) of every number inside `value`."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        is_config = type(value).__name__.endswith("Config")
        for field in dataclasses.fields(value):
            inner_path = field.name if not path else f"{path}.{field.name}"
            if is_config:
                option_ = "--" + field.name.replace("_", "-")
                default_ = None if field.default is dataclasses.MISSING else field.default
            else:
                option_, default_ = option, default
            yield from _numbers(getattr(value, field.name), inner_path, option_, default_)
    elif isinstance(value, Mapping):
        for key, inner in value.items():
            yield from _numbers(inner, f"{path}[{key!r}]", f"--env-arg {key}" if path == "env_kwargs" else option,
                                None)
    elif isinstance(value, (list, tuple)):
        for inner in value:
            yield from _numbers(inner, path, option, default)
    elif _is_number(value):
        yield path, option, float(value), default
    elif isinstance(value, (np.ndarray, jax.Array)) and np.issubdtype(value.dtype, np.inexact):
        for inner in np.asarray(value).reshape(-1):
            yield path, option, float(inner), default


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _number(value: Any) -> str:
    """1e+03 for big and small numbers, 0.001 for ordinary ones, nan and inf as such."""
    value = float(value)
    if not math.isfinite(value) or value == 0:
        return str(value)
    return f"{value:.0e}" if not 1e-3 <= abs(value) < 1e3 else f"{value:g}"


def _join(names: Sequence[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
