"""Experiment trackers: TensorBoard (tensorboardX) and MLflow logging of training chunks.

A tracker is an `on_chunk` callback (`tracker(result)` after every compiled chunk, never asks to
stop) that logs, at step = episodes finished by the slowest lane:

    episodes_done       episodes finished (slowest lane)
    recent_mean_return  mean over lanes of the mean return of each lane's last 100 episodes
    epsilon             mean exploration rate over lanes (tabular agents)
    max_abs_dq          the largest Q-value change of any lane during the chunk
    temperature         SAC's mean entropy temperature alpha over lanes

and, at the end, `log_summary(summary)`: the config as parameters and the evaluation's numbers.

TensorBoard writes event files into `<run>/tensorboard/`; MLflow logs to `MLFLOW_TRACKING_URI`
when set, else to a SQLite store `mlflow.db` beside the run folder (one store for all runs).
Both are optional extras: `pip install 'qlearn[track]'`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from qlearn.errors import QlearnError

TRACKERS = ("tensorboard", "mlflow")


def chunk_metrics(result) -> dict[str, float]:
    """The per-chunk numbers of a TrainResult so far (see the module docstring)."""
    from qlearn.training.lanes import recent_mean_return

    last = result.chunk_log[-1] if result.chunk_log else {}
    recent = np.asarray(recent_mean_return(result.lanes))
    metrics = {"episodes_done": float(np.min(result.episodes_done))}
    if np.isfinite(recent).any():
        metrics["recent_mean_return"] = float(np.nanmean(recent))
    for name in ("epsilon", "max_abs_dq", "temperature"):
        if name in last:
            metrics[name] = float(last[name])
    return metrics


def summary_metrics(summary: dict[str, Any]) -> dict[str, float]:
    """The plain numbers of a run's or a tuning's summary, flattened with '/' (eval/mean_return)."""
    flat = {}

    def walk(prefix: str, value):
        if isinstance(value, dict):
            for key, item in value.items():
                walk(f"{prefix}/{key}" if prefix else str(key), item)
        elif isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
            if math.isfinite(float(value)):
                flat[prefix] = float(value)

    walk("", summary)
    return flat


def _params(config: dict[str, Any]) -> dict[str, str]:
    return {key: str(value) for key, value in config.items() if not isinstance(value, dict)}


class _Tracker:
    """What every tracker does with `log(metrics, step)`: log each chunk (as an on_chunk
    callback) and the final summary."""

    def __call__(self, result) -> bool:
        metrics = chunk_metrics(result)
        self.log(metrics, int(metrics["episodes_done"]))
        return False

    def log_summary(self, summary: dict[str, Any], step: int = 0) -> None:
        # Names stay within what MLflow allows: letters, digits, _ - . / and spaces.
        self.log({f"summary/{k}": v for k, v in summary_metrics(summary).items()}, step)


class TensorBoardTracker(_Tracker):
    """Event files under `<run_dir>/tensorboard/` (tensorboardX)."""

    def __init__(self, run_dir: Path, params: dict[str, Any]):
        try:
            from tensorboardX import SummaryWriter
        except ImportError:
            raise QlearnError("tensorboardX is not installed; pip install 'qlearn[track]'.") from None
        self.logdir = Path(run_dir) / "tensorboard"
        self.writer = SummaryWriter(logdir=str(self.logdir))
        self.writer.add_text("config", "\n".join(f"{k}: {v}" for k, v in _params(params).items()), 0)

    def log(self, metrics: dict[str, float], step: int) -> None:
        for name, value in metrics.items():
            self.writer.add_scalar(name, value, step)

    def close(self) -> None:
        self.writer.close()


class MlflowTracker(_Tracker):
    """One MLflow run per qlearn run, in experiment `experiment` (default: the env id)."""

    def __init__(self, run_dir: Path, params: dict[str, Any], experiment: str = "qlearn",
                 tracking_uri: str | None = None):
        try:
            import mlflow
        except ImportError:
            raise QlearnError("MLflow is not installed; pip install 'qlearn[track]'.") from None
        import os

        self.mlflow = mlflow
        uri = tracking_uri or os.environ.get("MLFLOW_TRACKING_URI") or \
            f"sqlite:///{(Path(run_dir).resolve().parent / 'mlflow.db').as_posix()}"
        mlflow.set_tracking_uri(uri)
        mlflow.set_experiment(experiment)
        self.run = mlflow.start_run(run_name=Path(run_dir).name)
        self.uri, self.run_id = uri, self.run.info.run_id
        mlflow.log_params({k: v[:500] for k, v in _params(params).items()})
        mlflow.set_tag("qlearn.run_dir", str(run_dir))

    def log(self, metrics: dict[str, float], step: int) -> None:
        self.mlflow.log_metrics(metrics, step=step, run_id=self.run_id)

    def close(self) -> None:
        self.mlflow.end_run()


def check(kind: str | None) -> None:
    """Refuse an unknown tracker or a missing extra before anything is trained."""
    if kind is None:
        return
    modules = {"tensorboard": ("tensorboardX", "tensorboardX"), "mlflow": ("mlflow", "MLflow")}
    if kind not in modules:
        raise QlearnError(f"Unknown tracker {kind!r}; choose one of {', '.join(TRACKERS)}.")
    import importlib.util

    module, name = modules[kind]
    if importlib.util.find_spec(module) is None:
        raise QlearnError(f"{name} is not installed; pip install 'qlearn[track]'.")


def make_tracker(kind: str | None, run_dir: Path, params: dict[str, Any], experiment: str | None = None):
    """The tracker named `kind` ("tensorboard" or "mlflow") for the run in `run_dir`, or None."""
    if kind is None:
        return None
    check(kind)
    if kind == "tensorboard":
        return TensorBoardTracker(run_dir, params)
    if kind == "mlflow":
        return MlflowTracker(run_dir, params, experiment=experiment or str(params.get("env", "qlearn")))
    raise QlearnError(f"Unknown tracker {kind!r}; choose one of {', '.join(TRACKERS)}.")


def compose(*callbacks):
    """One on_chunk callback calling each of `callbacks` (None skipped); True if any asks to stop."""
    active = [c for c in callbacks if c is not None]

    def on_chunk(result) -> bool:
        stop = False
        for callback in active:
            stop = bool(callback(result)) or stop
        return stop
    return on_chunk
