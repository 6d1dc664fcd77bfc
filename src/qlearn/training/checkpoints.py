"""checkpoint.npz of a training run: everything its future depends on, so a resume is exact.

A chunk's input is the lanes (agent states with their replay buffers, optimiser states and
schedule counters, env states, metrics, PRNG keys); a deep agent's run also depends on what its
greedy evaluations found (each lane's best parameters and return, the solved records, the
evaluation log) and on the evaluation key, and the length of the next chunk on the last one's
(`chunks.blocks_for_next_chunk`). All of it goes into one atomic `qlearn.runs.checkpoint_file`:

    trees  lanes, best_params, best_return, solved_step, solved_seconds, eval_key (None: absent)
    meta   chunk_log, eval_log, plan {"before": [L] episodes before the last chunk or None,
           "blocks": blocks it ran}, seconds_spent (the run's clock at the checkpoint, so that
           `solved_seconds` goes on counting from there after a resume)

A checkpoint of format 1 (the lanes alone, before this module) still resumes, as it did then.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from qlearn.runs.checkpoint_file import read_checkpoint, write_checkpoint
from qlearn.errors import QlearnError
from qlearn.training.lanes import Lane

CHECKPOINT = "checkpoint.npz"


@dataclasses.dataclass
class Progress:
    """A training run's state after its last finished chunk (what `train(resume=...)` carries on).

    Attributes:
        lanes: batched `Lane` [L]; chunk_log: one dict per chunk run.
        eval_log, best_params, best_return, solved_step, solved_seconds: as in `TrainResult`.
        eval_key: uint32 key data the next greedy evaluation draws from (None: none yet).
        plan_before: [L] episodes done before the last chunk (None at the start); plan_blocks:
            the blocks the last chunk ran.
        seconds_spent: seconds of training at the checkpoint (`TrainResult.clock_seconds`).
    """

    lanes: Lane
    chunk_log: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    eval_log: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    best_params: Any = None
    best_return: np.ndarray | None = None
    solved_step: np.ndarray | None = None
    solved_seconds: np.ndarray | None = None
    eval_key: np.ndarray | None = None
    plan_before: np.ndarray | None = None
    plan_blocks: int = 0
    seconds_spent: float = 0.0


_RECORDS = ("best_params", "best_return", "solved_step", "solved_seconds", "eval_key")
# TrainResult fields a checkpoint carries besides the lanes and the chunk log.
CARRIED = ("eval_log", *_RECORDS, "plan_before", "plan_blocks")


def progress_of(result) -> Progress:
    """The `Progress` of a `TrainResult` (host copies of its arrays)."""
    as_host = lambda tree: None if tree is None else jax.tree.map(np.asarray, tree)  # noqa: E731
    return Progress(lanes=result.lanes, chunk_log=list(result.chunk_log), eval_log=list(result.eval_log),
                    **{name: as_host(getattr(result, name)) for name in _RECORDS},
                    plan_before=result.plan_before, plan_blocks=result.plan_blocks,
                    seconds_spent=result.clock_seconds())


def carry_on(result, progress: Progress) -> None:
    """Put what a checkpoint saved besides the lanes back into the `TrainResult` `result`."""
    result.chunk_log = list(progress.chunk_log)
    result.train_seconds = sum(chunk["seconds"] for chunk in progress.chunk_log)
    for name in CARRIED:
        setattr(result, name, getattr(progress, name))
    result.seconds_before = progress.seconds_spent


def write(result, folder: Path) -> None:
    """checkpoint.npz of `result` in `folder` (atomic: the previous one stays whole on failure)."""
    progress = progress_of(result)
    trees = {"lanes": progress.lanes, **{name: getattr(progress, name) for name in _RECORDS}}
    before = None if progress.plan_before is None else np.asarray(progress.plan_before).astype(int).tolist()
    meta = {"chunk_log": progress.chunk_log, "eval_log": progress.eval_log,
            "plan": {"before": before, "blocks": int(progress.plan_blocks)},
            "seconds_spent": float(progress.seconds_spent)}
    write_checkpoint(Path(folder) / CHECKPOINT, trees, meta)


def read(folder: Path, template: Lane, params_template: Any = None, record_chunks: list | None = None) -> Progress:
    """The `Progress` in `folder`'s checkpoint.npz, checked against `template` (a fresh run's lanes
    of the same config) and `params_template` (its parameters, for the best ones; None: the agent
    has none); `record_chunks`: run.json's chunk log, for a checkpoint of format 1."""
    path = Path(folder) / CHECKPOINT
    _, meta = read_checkpoint(path, {})  # the metadata alone says which format it is
    if "chunk_log" not in meta:  # format 1: the lanes alone
        trees, _ = read_checkpoint(path, {"lanes": template})
        return Progress(lanes=_on_device(trees["lanes"]), chunk_log=list(record_chunks or []))
    n_lanes = int(np.shape(template.episodes_done)[0])
    templates = {"lanes": template, "best_params": params_template, "best_return": np.zeros(n_lanes),
                 "solved_step": np.zeros(n_lanes, np.int64), "solved_seconds": np.zeros(n_lanes),
                 "eval_key": np.asarray(jax.random.key_data(jax.random.key(0)))}
    trees, meta = read_checkpoint(path, {name: tree for name, tree in templates.items() if tree is not None})
    plan = meta.get("plan")
    before = plan.get("before") if isinstance(plan, dict) else None
    spent = meta.get("seconds_spent", 0.0)  # absent from checkpoints written before it was kept
    if not (isinstance(meta["chunk_log"], list) and isinstance(meta.get("eval_log", []), list)
            and isinstance(plan, dict) and isinstance(plan.get("blocks", 0), int)
            and (before is None or (isinstance(before, list) and len(before) == n_lanes))
            and _is_seconds(spent)):
        raise QlearnError(f"{path} has damaged metadata (its chunk log, evaluation log, plan or clock); the run "
                          "cannot be resumed from it.")
    return Progress(lanes=_on_device(trees["lanes"]), chunk_log=list(meta["chunk_log"]),
                    eval_log=list(meta.get("eval_log") or []),
                    best_params=None if trees.get("best_params") is None else _on_device(trees["best_params"]),
                    **{name: trees.get(name) for name in _RECORDS[1:]},
                    plan_before=None if before is None else np.asarray(before),
                    plan_blocks=plan.get("blocks", 0), seconds_spent=float(spent))


def _is_seconds(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and 0 <= value < float("inf")


def _on_device(tree):
    return jax.tree.map(jnp.asarray, tree)
