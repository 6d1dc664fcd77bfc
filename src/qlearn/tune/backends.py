"""The optional tuning backends: Optuna (TPE with median pruning) and Ray (trials over a cluster).

Both build on the pieces of `qlearn.tune` (`vmap`, `trials`): a trial is one or more configs trained as one vmapped
program over their seeds, scored by the IQM of the per-seed scores with a bootstrap interval, and
saved as a run folder.

- Optuna: one program per trial (its seeds vmapped); after every training chunk the trial reports
  the recent training metric (mean over seeds of the last 100 episodes), and the median pruner may
  stop it there (the `on_chunk` callback returns True, then the objective raises TrialPruned).
- Ray: the configs are cut into batches; each batch is one Ray task that trains its configs x
  seeds as one program, scores them and writes their run folders (on a cluster `out` must be a
  filesystem every node sees, or each trial's folder stays on the node that ran it; `node` in
  tune.json says which).
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import socket
from typing import Any, Callable

import numpy as np

from qlearn.errors import QlearnError
from qlearn.runs.folder import WriteFolder
from qlearn.training.config import BLOCK_STEPS, TrainConfig
from qlearn.tune.space import WHOLE_NUMBERS, Range
from qlearn.tune.trials import METRICS, Trial, score_trial
from qlearn.tune.vmap import evaluate_points, run_points, save_trial, train_points, trial_result


# Optuna prunes between chunks; shorter chunks give the pruner more points to compare.
OPTUNA_CHUNK_STEPS = 8 * BLOCK_STEPS


_COLUMNS = {"return": 0, "length": 1, "success": 5}


def require(module: str, name: str, extra: str):
    """Import an optional dependency, or say in one sentence how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise QlearnError(f"{name} is not installed; pip install 'qlearn[{extra}]'.") from None


def recent_metric(result, metric: str, window: int = 100) -> float:
    """Mean over lanes of each lane's mean `metric` over its last `window` training episodes."""
    metrics = np.asarray(result.lanes.metrics)[:, :, _COLUMNS[metric]]
    done = result.episodes_done
    index = np.arange(metrics.shape[1])[None, :]
    finished = (index < done[:, None]) & (index >= done[:, None] - window)
    counts = finished.sum(axis=1)
    if not counts.all():
        return float("nan")
    return float(np.mean((metrics * finished).sum(axis=1) / counts))


# -- Optuna ----------------------------------------------------------------------------------------
def _suggest(trial, name: str, value):
    """Optuna's choice of `name` from a Range or a list; integers stay integers, and a choice
    Optuna cannot store (a layer-size tuple) is suggested by its text."""
    if isinstance(value, Range) and name in WHOLE_NUMBERS:
        return int(trial.suggest_int(name, int(value.low), int(value.high), log=value.log))
    if isinstance(value, Range):
        return float(trial.suggest_float(name, value.low, value.high, log=value.log))
    labels = {str(v) if isinstance(v, tuple) else v: v for v in value}
    return labels[trial.suggest_categorical(name, list(labels))]


def run_optuna(config: TrainConfig, space: dict, metric: str, n_trials: int, eval_episodes: int,
               root: WriteFolder | None, on_chunk: Callable | None = None) -> tuple[list[Trial], dict[str, Any]]:
    """TPE search with median pruning, `n_trials` trials of `config.seeds` seeds each."""
    optuna = require("optuna", "Optuna", "tune")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if config.chunk_steps > OPTUNA_CHUNK_STEPS:
        config = dataclasses.replace(config, chunk_steps=OPTUNA_CHUNK_STEPS)
    study = optuna.create_study(direction="maximize" if METRICS[metric] == "max" else "minimize",
                                sampler=optuna.samplers.TPESampler(seed=config.seed),
                                pruner=optuna.pruners.MedianPruner(n_startup_trials=3, n_warmup_steps=2))
    trials: list[Trial] = []

    def objective(optuna_trial):
        point = {name: _suggest(optuna_trial, name, value) for name, value in space.items()}
        chunks, pruned = [0], [False]

        def report(result) -> bool:
            value = recent_metric(result, metric)
            if math.isfinite(value):
                optuna_trial.report(value, chunks[0])
            chunks[0] += 1
            if on_chunk is not None:
                on_chunk(result)
            pruned[0] = optuna_trial.should_prune()
            return pruned[0]

        result = train_points(config, [point], on_chunk=report)
        if pruned[0]:
            trials.append(Trial(number=optuna_trial.number, params=point, scores=[], iqm=None, ci=(None, None),
                                mean=None, exact=False, state="pruned"))
            raise optuna.TrialPruned()
        evaluation = evaluate_points(result, eval_episodes, seed=config.seed + 1)[0]
        trial = score_trial(optuna_trial.number, point, evaluation, metric)
        if root is not None:
            save_trial(trial_result(result, 0), evaluation, trial, root, 1, metric)
        trials.append(trial)
        return trial.iqm

    study.optimize(objective, n_trials=n_trials)
    pruned = sum(t.state == "pruned" for t in trials)
    return trials, {"sampler": "TPE", "pruner": "median", "pruned": pruned, "n_trials": n_trials}


# -- Ray -------------------------------------------------------------------------------------------
def _ray_batch(config_dict: dict, points: list[dict], metric: str, eval_episodes: int, root: WriteFolder | None,
               first_number: int) -> tuple[list[Trial], str]:
    """One Ray task: train `points` x seeds as one program, score and save them."""
    # No `import qlearn` needed for XLA_FLAGS: unpickling this function imported its module, so
    # qlearn/__init__.py ran before jax started in this worker.
    config = TrainConfig.from_dict(config_dict)
    if root is not None:
        root.path.mkdir(parents=True, exist_ok=True)
    trials = run_points(config, points, metric, eval_episodes, root, first_number=first_number)
    return trials, socket.gethostname()


def run_ray(config: TrainConfig, points: list[dict], metric: str, eval_episodes: int, root: WriteFolder | None,
            address: str | None = None, trials_per_task: int | None = None,
            cpus_per_task: int = 1, first_number: int = 0) -> tuple[list[Trial], dict[str, Any]]:
    """Spread `points` (of one structure) over Ray tasks, each a vmapped batch of configs; a local
    Ray unless `address`; the trials are numbered from `first_number`."""
    ray = require("ray", "Ray", "ray")
    started_here = not ray.is_initialized()
    if started_here:
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as error:
            raise QlearnError(f"Could not join the Ray cluster at {address or 'a new local instance'} ({error}).") from None
    try:
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)) // cpus_per_task)
        per_task = trials_per_task or max(1, math.ceil(len(points) / cpus))
        # Each worker splits its lanes over as many XLA CPU devices as it has CPUs (qlearn/__init__.py).
        task = ray.remote(num_cpus=cpus_per_task,
                          runtime_env={"env_vars": {"QLEARN_CPU_DEVICES": str(cpus_per_task)}})(_ray_batch)
        # Absolute paths: a worker may start in another folder (or on another node).
        absolute = None if root is None else dataclasses.replace(root, path=root.path.resolve(),
                                                                 target=root.target.resolve())
        refs = [task.remote(config.to_dict(), points[i:i + per_task], metric, eval_episodes, absolute,
                            first_number + i)
                for i in range(0, len(points), per_task)]
        trials, nodes = [], {}
        for batch, node in ray.get(refs):
            for trial in batch:
                nodes[trial.number] = node
            trials += batch
    finally:
        if started_here:
            ray.shutdown()
    return trials, {"tasks": len(refs), "trials_per_task": per_task, "nodes": nodes,
                    "address": address or "local"}
