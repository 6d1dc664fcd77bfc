"""One training job as `qlearn train` and `qlearn quickstart` run it: the run folder, checkpoints,
resume, Ctrl-C, trackers, the evaluation and the summary `--json` prints.

MERGE: `qlearn.run` (the training package) does all of this from Python; `run_training` then
becomes a call of it that turns its interrupt error into today's sentence and exit status 130.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any, Optional

import typer

import qlearn.cli._api as _api
from qlearn.cli.common import errors
from qlearn.errors import QlearnError


def progress_printer(config, enabled: bool):
    """A rich progress bar fed by the training loop's on_chunk callback: episodes, or env steps
    under a step budget (with the latest greedy evaluation of deep agents)."""
    if not enabled:
        return None, None
    import numpy as np
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    by_steps = config.steps is not None
    unit = "steps" if by_steps else "episodes"
    progress = Progress(TextColumn("[bold]training"), BarColumn(), TextColumn("{task.completed:,}/{task.total:,} " + unit),
                        TextColumn("{task.fields[note]}"), TimeElapsedColumn(), console=errors, transient=True)
    task = progress.add_task("train", total=config.steps if by_steps else config.episodes, note="")

    def update(result):
        last = result.chunk_log[-1]
        note = f"eps {last['epsilon']:.3f}" if "epsilon" in last else ""
        if "max_abs_dq" in last:
            note += f" |dQ| {last['max_abs_dq']:.3g}"
        if result.eval_log:
            returns = result.eval_log[-1]["mean_return"]
            note += f" greedy return {min(returns):.1f}..{max(returns):.1f}"
        done = int(np.min(np.asarray(result.lanes.agent.step))) if by_steps else int(last["episodes_done_min"])
        progress.update(task, completed=done, note=note)
    return progress, update


def run_training(config, out: Optional[Path], overwrite: bool, eval_episodes: int, as_json: bool,
                 resume: Optional[Path] = None, prefix: Optional[str] = None,
                 track: Optional[str] = None) -> dict[str, Any]:
    """Train (or resume), checkpointing into the run folder, evaluate, save; the summary dict."""
    runs, trackers = _api.runs(), _api.trackers()
    started = time.perf_counter()
    trackers.check(track)
    env, points, agents = _api.training().prepare(config)
    lanes, chunk_log = None, None
    if resume is not None:
        record = runs.read_record(resume)
        if record.get("status") == "finished":
            raise QlearnError(f"{resume} has already finished; train a new run instead of --resume.")
        if getattr(env, "is_host", False):
            raise QlearnError(f"{resume} trained on {config.env} through Gymnasium, whose env state qlearn cannot "
                              "checkpoint; only runs on native envs resume. Train it again.")
        if not (Path(resume) / "checkpoint.npz").is_file():
            raise QlearnError(f"{resume} has no checkpoint.npz to resume from; start the run again.")
        lanes = runs.load_checkpoint(resume, config, env, agents)
        chunk_log = record.get("chunks", [])
        run_dir = Path(resume)
    else:
        run_dir = runs.prepare_run_dir(out or runs.default_run_dir(config, prefix=prefix), overwrite)
    progress, update = progress_printer(config, not as_json)
    checkpointer = runs.Checkpointer(run_dir, progress=update)
    holder = {}
    tracker = trackers.make_tracker(track, run_dir, config.to_dict())

    def on_chunk(result):
        holder["result"] = result
        if holder.get("interrupted"):
            raise KeyboardInterrupt
        stop = checkpointer(result)
        return bool(tracker(result)) or stop if tracker is not None else stop

    def on_ctrl_c(signum, frame):
        # A KeyboardInterrupt raised at a random point can be swallowed (JAX's GC callbacks ignore
        # it), so the first Ctrl-C only asks to stop after the running chunk; a second one stops now.
        if holder.get("interrupted"):
            raise KeyboardInterrupt
        holder["interrupted"] = True

    try:  # Ctrl-C at any point, evaluation included, keeps every finished chunk
        previous = signal.signal(signal.SIGINT, on_ctrl_c)
        try:
            if progress:
                progress.start()
            result = _api.training().train(config, env=env, resume=lanes, chunk_log=chunk_log, on_chunk=on_chunk)
        finally:
            signal.signal(signal.SIGINT, previous)
            if progress:
                progress.stop()
        if holder.get("interrupted"):
            raise KeyboardInterrupt
        summary = job_summary(config, points, result, run_dir, eval_episodes, started)
        runs.save_result(result, run_dir, summary)
    except KeyboardInterrupt:
        if "result" in holder:
            runs.save_checkpoint(holder["result"], run_dir)
        errors.print(f"Interrupted; every finished chunk is saved. Carry on with: qlearn train {config.env} "
                     f"--resume {run_dir}")
        raise typer.Exit(130) from None
    if tracker is not None:
        tracker.log_summary(summary, step=int(result.episodes_done.min()))
        tracker.close()
    return summary


def job_summary(config, points, result, run_dir: Path, eval_episodes: int, started: float) -> dict[str, Any]:
    """Evaluate a finished training and gather the summary `--json` prints and summary.json holds."""
    evaluation = _api.runs().evaluate_run(result, episodes=eval_episodes, seed=config.seed + 1)
    optimum = evaluation["optimal"]
    return {
        "env": config.env, "algo": config.algo, "seeds": config.seeds, "episodes": config.episodes,
        "grid_points": len(points), "env_steps": result.env_steps,
        "compile_seconds": result.compile_seconds, "train_seconds": result.train_seconds,
        "steps_per_second": result.env_steps / max(result.train_seconds, 1e-9),
        "wall_seconds": time.perf_counter() - started, "stopped_early": result.stopped_early,
        "run_dir": str(run_dir), "eval": evaluation, **deep_summary(config, result),
        "optimal": None if optimum is None else {name: optimum[name] for name in
                                                 ("mean_return", "mean_length", "horizon_optimum")},
        "random": evaluation["random"],
    }


def deep_summary(config, result) -> dict[str, Any]:
    """A deep run's extras: its budget and preset, and what the evaluations during training found."""
    if not config.is_deep:
        return {}
    import numpy as np

    best = result.best_return
    return {
        "steps": config.steps, "preset": config.preset,
        "best_eval_return": None if best is None else best.astype(float).tolist(),
        "solved_step": None if result.solved_step is None else result.solved_step.astype(int).tolist(),
        "solved_seconds": None if result.solved_seconds is None else
        [None if np.isnan(x) else float(x) for x in result.solved_seconds],
    }
