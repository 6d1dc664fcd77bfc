"""The vmap backend: every config x seed as one `train` call, each config sliced out as a trial and
saved as an ordinary run folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np

from qlearn.runs.folder import WriteFolder
from qlearn.timings import phase
from qlearn.training.config import TrainConfig
from qlearn.training.driver import train
from qlearn.training.lanes import recent_mean_return
from qlearn.training.result import TrainResult
from qlearn.tune.space import split_point, with_structure
from qlearn.tune.trials import Trial, score_trial


# -- slicing a grid's result into trials -----------------------------------------------------------
def trial_result(result: TrainResult, point: int) -> TrainResult:
    """The lanes of grid point `point` as a TrainResult of its own (a one-point config)."""
    seeds = result.config.seeds
    lanes = slice(point * seeds, (point + 1) * seeds)
    values = result.points[point]
    chunk_log = []
    for entry in result.chunk_log:
        entry = dict(entry)
        if "max_abs_dq_per_lane" in entry:
            entry["max_abs_dq_per_lane"] = entry["max_abs_dq_per_lane"][lanes]
            entry["max_abs_dq"] = float(max(entry["max_abs_dq_per_lane"]))
        chunk_log.append(entry)
    per_lane = lambda tree: None if tree is None else jax.tree.map(lambda x: x[lanes], tree)  # noqa: E731
    # A deep run's evaluations during training: each lane's step and mean return, the lanes' best.
    eval_log = [{**entry, "step": entry["step"][lanes], "mean_return": entry["mean_return"][lanes]}
                for entry in result.eval_log]
    return TrainResult(config=result.config.at_point(values), points=[values], env=result.env,
                       agents=[result.agents[point]], lanes=per_lane(result.lanes), chunk_log=chunk_log,
                       compile_seconds=result.compile_seconds, train_seconds=result.train_seconds,
                       stopped_early=result.stopped_early, eval_log=eval_log,
                       best_params=per_lane(result.best_params), best_return=per_lane(result.best_return),
                       solved_seconds=per_lane(result.solved_seconds), solved_step=per_lane(result.solved_step))


def evaluate_points(result: TrainResult, episodes: int, seed: int) -> list[dict[str, Any]]:
    """One evaluation report per grid point, from one compiled rollout over all lanes."""
    from qlearn.evaluation import evaluate_states, rollouts_per_lane, summarize

    seeds, env = result.config.seeds, result.env
    if getattr(env, "is_host", False):  # Gymnasium envs: the host path, one trial at a time
        from qlearn.evaluation import evaluate

        return [evaluate(trial_result(result, p), episodes, seed) for p in range(len(result.points))]
    last = result.chunk_log[-1] if result.chunk_log else {}
    states = result.evaluation_states  # a deep lane's best parameters, as `qlearn.evaluate` judges them
    base = evaluate_states(env, result.agent, states, episodes=0, seed=seed,
                           max_abs_dq=last.get("max_abs_dq_per_lane"))
    rollouts = None
    if episodes > 0:
        eval_key = jax.random.split(jax.random.key(seed))[0]
        rollouts = rollouts_per_lane(env, result.agent, states, env.default_params, eval_key, episodes)
    reports = []
    for p in range(len(result.points)):
        lanes = slice(p * seeds, (p + 1) * seeds)
        report = {key: (value[lanes] if key.startswith("per_seed_") and value is not None else value)
                  for key, value in base.items()}
        report["episodes"] = episodes
        if rollouts is not None:
            report.update(summarize({name: values[lanes] for name, values in rollouts.items()}))
        exact = report.get("per_seed_exact_mean_return")
        if exact is not None:
            report["exact_mean_return"] = float(np.mean(exact))
            if report.get("optimal"):
                report["gap_to_optimum"] = float(report["optimal"]["horizon_optimum"] - np.mean(exact))
        if report.get("per_seed_max_abs_dq") is not None:
            report["max_abs_dq"] = float(np.max(report["per_seed_max_abs_dq"]))
        measured = report.get("exact_mean_return", None) if exact is not None else report.get("mean_return")
        threshold = report.get("reward_threshold")
        report["threshold_met"] = None if threshold is None or measured is None else bool(measured >= threshold)
        reports.append(report)
    return reports


def trial_summary(result: TrainResult, evaluation, run_dir: Path, trial: Trial, shared_by: int,
                  metric: str) -> dict[str, Any]:
    """summary.json of one trial's run folder: the summary `qlearn train` writes (its timings those
    of the whole program the trial shared), plus `tune`."""
    from qlearn.training.runner import run_summary

    tuned = {"trial": trial.number, "params": trial.params, "metric": metric, "iqm": trial.iqm,
             "ci": list(trial.ci), "exact": trial.exact, "trials_in_program": shared_by}
    return run_summary(result, run_dir, evaluation, result.compile_seconds + result.train_seconds,
                       extras={"tune": tuned}).to_dict()


def save_trial(result: TrainResult, evaluation: dict, trial: Trial, root: WriteFolder, shared_by: int,
               metric: str) -> None:
    """Write the trial's run folder `trial-NNN` in `root.path` and set `trial.run_dir` to where it
    ends up, in `root.target` (they differ while an overwrite tunes beside the old tuning)."""
    import qlearn.runs.contents as runs

    name = f"trial-{trial.number:03d}"
    (root.path / name).mkdir(parents=True, exist_ok=True)  # exist_ok: a Ray task may run twice
    trial.run_dir = str(root.target / name)
    runs.save_result(result, root.path / name, trial_summary(result, evaluation, root.target / name, trial,
                                                             shared_by, metric))


# -- the vmap backend ------------------------------------------------------------------------------
def run_points(config: TrainConfig, points: list[dict[str, float]], metric: str, eval_episodes: int,
               root: WriteFolder | None, first_number: int = 0, on_chunk: Callable | None = None) -> list[Trial]:
    """Train `points` x seeds in one program (points of one structure), score, and save each
    trial (when `root`)."""
    results = train_points(config, points, on_chunk=on_chunk)
    with phase("evaluate"):
        evaluations = evaluate_points(results, eval_episodes, seed=config.seed + 1)
    trials = []
    for p, (point, evaluation) in enumerate(zip(points, evaluations)):
        trial = score_trial(first_number + p, point, evaluation, metric)
        if root is not None:
            with phase("save"):
                save_trial(trial_result(results, p), evaluation, trial, root, len(points), metric)
        trials.append(trial)
    return trials


def train_points(config: TrainConfig, points: list[dict[str, Any]], on_chunk: Callable | None = None) -> TrainResult:
    """One `train` call over exactly these configs (a grid's product, or random samples), which
    share their structural `dqn` values, if any (`space.by_structure`): one program."""
    config = with_structure(config, split_point(points[0])[0])
    base = config.hyperparameters()
    return train(config, points=[{**base, **split_point(point)[1]} for point in points], on_chunk=on_chunk)


def recent_return(result: TrainResult, lanes: slice | None = None) -> float:
    """Mean over lanes of the mean return of their last 100 finished episodes (an intermediate value)."""
    values = np.asarray(recent_mean_return(result.lanes))
    values = values if lanes is None else values[lanes]
    return float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
