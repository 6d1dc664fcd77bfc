"""`qlearn.run`: train a config into a run folder, as `qlearn train` does.

    run = qlearn.run(env="Taxi-v4", episodes=2000, seeds=4, out="runs/taxi")
    run.path, run.summary.to_dict(), run.result, run.evaluate(episodes=100)

It checkpoints after the first chunk and then at most every 5 s, resumes from a checkpoint, logs to
a tracker, evaluates the greedy policy beside the random baseline and the optimum, and saves the
run (`qlearn.runs`). The folder has one writer (`qlearn.runs.folder`); Ctrl-C stops after the
running chunk (a second Ctrl-C at once), saves every finished chunk and raises
`qlearn.errors.RunInterrupted`, whose sentence says what is on disk (`qlearn.interrupts`); a lane
whose numbers stop being finite stops the run (`qlearn.divergence`); a full disk keeps the last
complete checkpoint (`qlearn.runs.storage`).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from qlearn.errors import QlearnError, RunInterrupted
from qlearn.training.config import TrainConfig

CHECKPOINT_SECONDS = 5.0


@dataclasses.dataclass(frozen=True)
class RunSummary:
    """What a finished run reports (summary.json, and `qlearn train --json`).

    Attributes:
        env, algo, seeds, episodes: the config's.
        grid_points: hyperparameter combinations trained.
        env_steps: env steps of all lanes together (idle steps not counted).
        compile_seconds: compiling the chunk program; train_seconds: running it.
        steps_per_second: env_steps / train_seconds.
        wall_seconds: the whole call, evaluation included.
        stopped_early: the target return (or solved) was reached before the budget.
        run_dir: the run folder.
        eval: the evaluation report (`qlearn.evaluation.EvaluationReport`).
        optimal: the optimum's mean return, mean length and horizon optimum (exact tabular envs).
        random: the random policy's numbers (as in `eval`).
        extras: the agent kind's own keys (a deep run's budget, preset, best evaluation return,
            solved step and seconds) and a tuning trial's "tune", placed as summary.json has them.
        timings: where the call's wall clock went (`qlearn.timings.Stopwatch.timings`: import,
            compile, trace, train, evaluate, save, other, total seconds and cache_warm); in
            summary.json, written while saving, `save` and `total` are None.
    """

    env: str
    algo: str
    seeds: int
    episodes: int
    grid_points: int
    env_steps: int
    compile_seconds: float
    train_seconds: float
    steps_per_second: float
    wall_seconds: float
    stopped_early: bool
    run_dir: str
    eval: Any
    optimal: dict[str, Any] | None
    random: dict[str, Any] | None
    extras: dict[str, Any] = dataclasses.field(default_factory=dict)
    timings: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON form, in summary.json's key order (the evaluation as a plain dict)."""
        evaluation = self.eval.to_dict() if hasattr(self.eval, "to_dict") else self.eval
        names = ("env", "algo", "seeds", "episodes", "grid_points", "env_steps", "compile_seconds", "train_seconds",
                 "steps_per_second", "wall_seconds", "stopped_early", "run_dir")
        out = {**{name: getattr(self, name) for name in names}, "eval": evaluation, **self.extras,
               "optimal": self.optimal, "random": self.random}
        if self.timings is not None:
            out["timings"] = self.timings
        return out


def run_summary(result, run_dir: Path, evaluation, wall_seconds: float,
                extras: dict[str, Any] | None = None) -> RunSummary:
    """The summary of a finished training `result` evaluated as `evaluation`; `wall_seconds` the
    whole job took; `extras` go beside the kind's own."""
    from qlearn.training.kinds import kind_of

    config = result.config
    optimum = evaluation["optimal"]
    return RunSummary(
        env=config.env, algo=config.algo, seeds=config.seeds, episodes=config.episodes,
        grid_points=len(result.points), env_steps=result.env_steps, compile_seconds=result.compile_seconds,
        train_seconds=result.train_seconds, steps_per_second=result.env_steps / max(result.train_seconds, 1e-9),
        wall_seconds=wall_seconds, stopped_early=result.stopped_early, run_dir=str(run_dir),
        eval=evaluation, random=evaluation["random"],
        optimal=None if optimum is None else {name: optimum[name] for name in
                                              ("mean_return", "mean_length", "horizon_optimum")},
        extras={**kind_of(config).summary_extras(config, result), **(extras or {})})


@dataclasses.dataclass
class Run:
    """A finished run: its folder, summary and training result.

    Attributes:
        path: the run folder (run.json, metrics.csv, summary.json, the agent's files).
        summary: the `RunSummary` (`summary.to_dict()` is summary.json).
        result: the `TrainResult` (lanes, chunk log, timings).
    """

    path: Path
    summary: RunSummary
    result: Any

    def evaluate(self, episodes: int | None = None, seed: int = 0):
        """A fresh greedy evaluation of the trained lanes (`qlearn.evaluation.evaluate`; None: the
        env's default size, 1,000 episodes per seed native and 100 on a host env)."""
        from qlearn.evaluation import evaluate

        return evaluate(self.result, episodes=episodes, seed=seed)


def progress_bar(config: TrainConfig, enabled: bool):
    """(a rich progress bar on stderr, its on_chunk update), or (None, None): episodes, or env steps
    under a step budget, with the latest greedy evaluation of deep agents.

    Off a terminal (a log file, a pipe, a batch job) a live bar shows nothing until the run ends,
    so there the update writes one plain line per chunk instead (`progress_line`), flushed.
    """
    if not enabled:
        return None, None
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    by_steps = config.steps is not None
    total = config.steps if by_steps else config.episodes
    if not console.is_terminal:
        import sys

        began = time.perf_counter()

        def write_line(result):
            sys.stderr.write(progress_line(result, total, by_steps, time.perf_counter() - began) + "\n")
            sys.stderr.flush()
        return None, write_line
    unit = "steps" if by_steps else "episodes"
    progress = Progress(TextColumn("[bold]training"), BarColumn(), TextColumn("{task.completed:,}/{task.total:,} " + unit),
                        TextColumn("{task.fields[note]}"), TimeElapsedColumn(), console=console,
                        transient=True)
    task = progress.add_task("train", total=total, note="")

    def update(result):
        last = result.chunk_log[-1]
        note = f"eps {last['epsilon']:.3f}" if "epsilon" in last else ""
        if "max_abs_dq" in last:
            note += f" |dQ| {last['max_abs_dq']:.3g}"
        if result.eval_log:
            returns = result.eval_log[-1]["mean_return"]
            note += f" greedy return {min(returns):.1f}..{max(returns):.1f}"
        progress.update(task, completed=done_so_far(result, by_steps), note=note)
    return progress, update


def done_so_far(result, by_steps: bool) -> int:
    """Env steps (under a step budget) or episodes every lane has finished."""
    if by_steps:
        return int(np.min(np.asarray(result.lanes.agent.step)))
    return int(result.chunk_log[-1]["episodes_done_min"])


def progress_line(result, total: int, by_steps: bool, seconds: float) -> str:
    """One chunk's progress as plain text: "training: 1,200/10,000 episodes, mean return -150.3
    (last 100 episodes, all lanes), 12.3 s" (the return left out before an episode ends)."""
    unit = "steps" if by_steps else "episodes"
    parts = [f"training: {done_so_far(result, by_steps):,}/{total:,} {unit}"]
    recent = recent_return(result)
    if recent is not None:
        parts.append(f"mean return {recent:,.1f} (last 100 episodes, all lanes)")
    return ", ".join([*parts, f"{seconds:.1f} s"])


def recent_return(result, window: int = 100) -> float | None:
    """The mean return of every lane's last `window` finished episodes, or None before any ended
    (or where the lanes keep no per-episode metrics)."""
    lanes = result.lanes
    metrics, done = getattr(lanes, "metrics", None), getattr(lanes, "episodes_done", None)
    if metrics is None or done is None:
        return None
    returns = np.asarray(metrics)[..., 0]  # [L, E]
    done = np.asarray(done).reshape(-1, 1)  # [L, 1]
    index = np.arange(returns.shape[-1])
    recent = (index < done) & (index >= done - window)
    return float(returns[recent].mean()) if recent.any() else None


def _resume_config(resume: Path, config: TrainConfig | None, overrides: dict[str, Any]) -> TrainConfig:
    """The config a resumed run carries on with: the one saved in its run.json."""
    import qlearn.runs.contents as runs

    if overrides:
        raise QlearnError(f"resume carries on the config saved in {resume}; drop {', '.join(sorted(overrides))}.")
    return config if config is not None else TrainConfig.from_dict(runs.read_record(resume)["config"])


def _resume_progress(folder: Path, config: TrainConfig, env, agents):
    """The checkpoint of the run folder `folder` to carry on from (called holding its lock)."""
    import qlearn.runs.contents as runs

    record = runs.read_record(folder)
    if record.get("status") == "finished":
        raise QlearnError(f"{folder} has already finished; train a new run instead of --resume.")
    if getattr(env, "is_host", False):
        raise QlearnError(f"{folder} trained on {config.env} through Gymnasium, whose env state qlearn cannot "
                          "checkpoint; only runs on native envs resume. Train it again.")
    if not (folder / "checkpoint.npz").is_file():
        raise QlearnError(f"{folder} has no checkpoint.npz to resume from; start the run again.")
    return runs.load_checkpoint(folder, config, env, agents, record)


def _diverged_check(config: TrainConfig, n_points: int, write) -> Callable:
    """`check(result)`: raise `TrainingDiverged` when a lane's numbers (its kind's `checked_parts`)
    stopped being finite; called after each chunk, before it is checkpointed."""
    from qlearn.divergence import raise_if_diverged
    from qlearn.training.kinds import kind_of

    kind = kind_of(config)

    def check(result) -> None:
        states = result.agent_states
        raise_if_diverged(kind.checked_parts(states), states.step, config.seeds, n_points,
                          kind.divergence_hint(config), write.checkpoint_kept())

    return check


def snapshot(result):
    """A copy of `result` as it is now, which the training loop's next steps leave alone (it
    reassigns the lanes and records and appends to the logs), so that a Ctrl-C landing anywhere
    saves one consistent chunk's state."""
    return dataclasses.replace(result, chunk_log=list(result.chunk_log), eval_log=list(result.eval_log))


def run(config: TrainConfig | None = None, *, out=None, resume=None, track: str | None = None,
        progress: bool = True, overwrite: bool = False, on_chunk: Callable | None = None,
        ctrl_c_exits: bool = False, **overrides) -> Run:
    """Train `config` (with `overrides`, as for `qlearn.train`) into a run folder and evaluate it.

    Args:
        config: a `TrainConfig`; keyword `overrides` replace its fields (DQNConfig fields too).
        out: the run folder (default: a new `runs/<env>-<algo>-<time>`); an existing non-empty one
            is refused unless `overwrite`, which trains beside it and replaces it only once the new
            run has finished (`qlearn.runs.folder`). A folder another process writes is refused.
        resume: a run folder to carry on from its last checkpoint (with the config it saved), to
            the numbers an uninterrupted run reaches.
        track: "tensorboard" or "mlflow": log every chunk and the summary (`qlearn.trackers`).
        progress: show a progress bar on stderr.
        on_chunk: also called after each chunk as `on_chunk(result)`; True stops training (the
            run is then evaluated and saved as it stands).
        ctrl_c_exits: the process ends right after (the `qlearn` command): once Ctrl-C has
            stopped the run, further presses stay ignored (`qlearn.interrupts.CtrlC`).

    Returns:
        a `Run` (its folder, summary and result).

    Raises:
        RunInterrupted: on Ctrl-C, once every finished chunk is saved; its sentence says what is
            on disk (`run_dir` resumes).
        TrainingDiverged: a lane's loss, parameters or Q-values stopped being finite (the last
            finite checkpoint is kept).
        StorageError: the disk is full or the folder unwritable (the last complete checkpoint is kept).

    `q_dtype="float64"` turns JAX's x64 mode on around this run's own programs only
    (`qlearn.precision`): the caller's other computations keep JAX's float32 defaults.
    """
    import qlearn.timings as timings

    stopwatch = timings.Stopwatch()
    with timings.phase("import"):  # the library, the first time a process trains
        import qlearn.runs.contents as runs
        import qlearn.trackers as trackers
        from qlearn.divergence import check_finite_options
        from qlearn.evaluation import default_eval_episodes, evaluate
        from qlearn.interrupts import CtrlC, settle_interrupted
        from qlearn.precision import q_precision
        from qlearn.runs.folder import open_for_writing
        from qlearn.training.build import prepare, resolve_config
        from qlearn.training.driver import train
        from qlearn.training.kinds import kind_of

    started = time.perf_counter()
    trackers.check(track)
    if resume is not None:
        resume = Path(resume)
        config = _resume_config(resume, config, overrides)
    else:
        config = resolve_config(config, None, overrides)
    check_finite_options(config)
    if kind_of(config).structures(config) is not None:
        raise QlearnError("A list in a structural dqn field (hidden, dueling, ...) makes one program per value, and a "
                          "run folder holds one; tune over it with qlearn.tune.tune, or run each value on its own.")
    env, points, agents = prepare(config)
    if config.eval_episodes is None:  # the env's own size, kept in the run's config for the record
        config = dataclasses.replace(config, eval_episodes=default_eval_episodes(env))
    target = resume if resume is not None else Path(out) if out is not None else runs.default_run_dir(config)
    latest, interrupted = {}, None
    # Ctrl-C is taken over before the folder is locked, so no press can cut its clean-up short.
    # A float64 Q-table's training, saving and evaluation run in JAX's x64 mode, scoped to them.
    with q_precision(config), CtrlC(exiting=ctrl_c_exits) as ctrl_c, \
            open_for_writing(target, config.env, overwrite=overwrite, resume=resume is not None) as write:
        carried = None if resume is None else _resume_progress(write.path, config, env, agents)
        bar, update = progress_bar(config, progress)
        checkpointer = runs.Checkpointer(write.path, every_seconds=CHECKPOINT_SECONDS, progress=update)
        tracker = trackers.make_tracker(track, write.path, config.to_dict())
        chunk_callback = trackers.compose(checkpointer, tracker, on_chunk)
        check_diverged = _diverged_check(config, len(points), write)

        def after_chunk(result) -> bool:
            check_diverged(result)  # before the chunk is checkpointed: the checkpoint stays finite
            latest["result"] = snapshot(result)
            ctrl_c.stop_if_requested()
            with ctrl_c.saving():
                return chunk_callback(result)

        try:  # Ctrl-C at any point, evaluation included, keeps every finished chunk
            if bar:
                bar.start()
            try:
                result = train(config, env=env, resume=carried, on_chunk=after_chunk,
                               evaluate_episodes=config.eval_episodes)
            finally:
                if bar:
                    bar.stop()
            ctrl_c.stop_if_requested()
            with ctrl_c.saving():  # the finished training first: evaluation may fail or be interrupted
                runs.save_checkpoint(result, write.path)
            latest.pop("result", None)
            with timings.phase("evaluate"):
                evaluation = evaluate(result, episodes=config.eval_episodes, seed=config.seed + 1)
            # A press during the evaluation asked to stop: the run is not finished (an overwrite
            # must keep the old run); its checkpoint above holds the whole training, to resume.
            ctrl_c.stop_if_requested()
            summary = run_summary(result, write.target, evaluation, time.perf_counter() - started)
            with ctrl_c.saving(), timings.phase("save"):
                saving = {**stopwatch.timings(), "save": None, "total": None}  # the file cannot time its own writing
                runs.save_result(result, write.path, dataclasses.replace(summary, timings=saving).to_dict(),
                                 checkpoint=False)
            summary = dataclasses.replace(summary, timings=stopwatch.timings())
        except KeyboardInterrupt:
            with ctrl_c.saving():
                if "result" in latest:
                    runs.save_checkpoint(latest["result"], write.path)
                interrupted = RunInterrupted(write.resumable, config.env, settle_interrupted(write))
    if interrupted is not None:
        raise interrupted
    if tracker is not None:
        tracker.log_summary(summary.to_dict(), step=int(result.episodes_done.min()))
        tracker.close()
    return Run(path=write.target, summary=summary, result=result)
