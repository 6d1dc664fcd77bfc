"""`tune`: check the search, pick the backend, rank the trials and write tune.json."""

from __future__ import annotations

import contextlib
import dataclasses
import time
from pathlib import Path
from typing import Any, Callable

from qlearn.errors import QlearnError, RunInterrupted
from qlearn.interrupts import files_may_be_written
from qlearn.runs.folder import TUNE_RECORD, WriteFolder, open_for_writing
from qlearn.agents.dqn_config import DQNConfig
from qlearn.training.build import resolve_config
from qlearn.training.config import TrainConfig, validate
from qlearn.tune.space import (Range, by_structure, default_space, grid_points, random_points, split_point,
                               tunable_names, validate_space, with_structure)
from qlearn.tune.trials import METRICS, Trial, TuneResult, rank
from qlearn.tune.vmap import run_points


BACKENDS = ("vmap", "optuna", "ray")


def tune(env: str = "Taxi-v4", algo: str = "q-learning", grid: dict[str, Any] | None = None, *, seeds: int = 8,
         episodes: int = 3000, metric: str = "return", search: str = "grid", n_trials: int | None = None,
         backend: str = "vmap", out: Path | str | None = None, overwrite: bool = False, seed: int = 0,
         eval_episodes: int = 100, address: str | None = None, trials_per_task: int | None = None,
         on_chunk: Callable | None = None, save: bool = True, track: str | None = None, **fixed) -> TuneResult:
    """Search hyperparameters of `algo` on `env`, scoring every config over `seeds` seeds.

    Args:
        env, algo: as for `qlearn.train`.
        grid: the search space {name: list of values | Range | "low:high[:log]"} over the algo's
            tunable names (`qlearn.tune.space.tunable_names`): a tabular rule's GRID_PARAMS; a
            deep agent's gamma, epsilon schedule and numbers (learning_rate, target_update, tau,
            exploration_fraction, n_step), vmapped as one program, and its structural fields
            (hidden=[(32,), (64, 64)], dueling=[False, True], ...), one program per value. None
            or empty with Optuna or random search: the algo's default space (`DEFAULT_SPACES`),
            listed in tune.json with "space_source": "default".
        seeds: seeds per config; episodes: training episodes per seed.
        metric: "return" (exact expected return where the env has one), "success" or "length"
            (lower is better) of the greedy policy, per seed.
        search: "grid" (every combination) or "random" (`n_trials` draws); backend "vmap" trains
            them all as one program, "optuna" runs TPE with median pruning (one program per
            trial over its seeds), "ray" spreads batches of vmapped trials over a Ray cluster.
        out: the tuning folder (tune.json and a run folder per trial); None: a new one under runs/.
        overwrite: replace an existing tuning in `out`: the new one is made beside it and swapped
            in only once tune.json is written, so the old one survives any failure
            (`qlearn.runs.folder.open_for_writing`).
        eval_episodes: greedy evaluation episodes per seed (success and length; the return is
            exact on tabular envs).
        address: the Ray cluster to join ("auto", "ray://host:10001"); None starts a local Ray.
        trials_per_task: configs vmapped together in one Ray task (default: spread evenly over
            the cluster's CPUs).
        on_chunk: extra callback after each training chunk (`on_chunk(result)`).
        save: write run folders (False keeps everything in memory).
        track: "tensorboard" or "mlflow": log the training chunks, every trial's IQM (step = trial
            number) and the winner to a tracker run in `out` (see `qlearn.trackers`).
        fixed: other TrainConfig fields (epsilon=0.1, epsilon_decay=..., env_kwargs=..., steps=...),
            and for a deep agent DQNConfig fields (hidden=(32,), buffer_size=..., or dqn=...).

    Returns:
        a `TuneResult` (trials ranked best first, `best`, `wall_seconds`).
    """
    started = time.perf_counter()
    if metric not in METRICS:
        raise QlearnError(f"Unknown metric {metric!r}; choose one of {', '.join(METRICS)}.")
    if backend not in BACKENDS:
        raise QlearnError(f"Unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}.")
    if search not in ("grid", "random"):
        raise QlearnError(f"Unknown search {search!r}; choose grid or random.")
    space_source = "given" if grid else "default"
    if not grid and (backend == "optuna" or search == "random"):
        grid = default_space(algo)
    space = validate_space(grid or {}, algo)
    tuned_fixed = sorted(set(space) & set(fixed))
    if tuned_fixed:
        raise QlearnError(f"{tuned_fixed[0]} is both searched and fixed; give it in the grid only.")
    config = tune_config(TrainConfig(env=env, algo=algo, seeds=seeds, episodes=episodes, seed=seed,
                                     eval_episodes=eval_episodes), fixed)
    if n_trials is not None and (not isinstance(n_trials, int) or n_trials < 1):
        raise QlearnError(f"n_trials must be a whole number >= 1, got {n_trials!r}.")
    if backend != "vmap":  # a missing extra is reported before anything is written
        from qlearn.tune.backends import require

        require(*{"optuna": ("optuna", "Optuna", "tune"), "ray": ("ray", "Ray", "ray")}[backend])
    if track is not None:
        from qlearn.trackers import check

        check(track)
    points = None
    if backend != "optuna":
        points = grid_points(space) if search == "grid" else random_points(space, n_trials or 20, seed)
        if search == "grid" and n_trials is not None:
            points = points[:n_trials]
        for group in by_structure(points):  # an impossible layout is refused before anything is written
            with_structure(config, split_point(group[0])[0])
    opened: list[WriteFolder] = []  # the tuning folder, once open: what a Ctrl-C sentence reads
    try:
        with contextlib.ExitStack() as holding:  # the tuning folder's lock, held until tune.json is written
            root: WriteFolder | None = None
            if save:
                import qlearn.runs.contents as runs

                target = Path(out) if out is not None else runs.default_run_dir(config, prefix=f"tune-{env}")
                files_may_be_written()  # under `qlearn tune`, a Ctrl-C from here is a KeyboardInterrupt
                # One writer (a second tune here is refused, naming this pid); an overwrite tunes beside the old one.
                root = holding.enter_context(open_for_writing(target, config.env, overwrite=overwrite, record=TUNE_RECORD))
                opened.append(root)
            tracker = None
            if track is not None:
                from qlearn.trackers import compose, make_tracker

                if root is None:
                    raise QlearnError("Tracking needs a tuning folder; leave save=True.")
                tracker = make_tracker(track, root.path, {**config.to_dict(), "backend": backend, "metric": metric,
                                                     "space": str(space)}, experiment=f"tune-{env}")
                on_chunk = compose(on_chunk, tracker) if backend != "ray" else on_chunk

            if backend == "optuna":
                from qlearn.tune.backends import run_optuna

                trials, info = run_optuna(config, space, metric, n_trials or 20, eval_episodes, root, on_chunk)
            else:
                trials, info = run_programs(config, points, metric, eval_episodes, root, backend, on_chunk,
                                            address=address, trials_per_task=trials_per_task)
            ranked = rank(trials, metric)
            if not ranked or ranked[0].state != "complete":
                raise QlearnError("Every trial was pruned; train longer (--episodes) or prune less.")
            result = TuneResult(trials=ranked, best=ranked[0], metric=metric, backend=backend,
                                out=None if root is None else str(root.target), wall_seconds=time.perf_counter() - started,
                                info={"env": config.env, "algo": algo, "seeds": seeds, "episodes": episodes,
                                      "search": "tpe" if backend == "optuna" else search,
                                      "space": {k: (str(v) if isinstance(v, Range) else v) for k, v in space.items()},
                                      "space_source": space_source,
                                      **info})
            if root is not None:
                from qlearn.runs.contents import write_json

                write_json(root.path / TUNE_RECORD, {"kind": "qlearn-tune", **result.to_dict()})  # last: it marks the tuning finished
            if tracker is not None:
                for trial in ranked:
                    if trial.state == "complete":
                        tracker.log({"trial/iqm": trial.iqm, "trial/ci_low": trial.ci[0], "trial/ci_high": trial.ci[1]},
                                    trial.number)
                tracker.log_summary({"best": {"iqm": result.best.iqm, "ci_low": result.best.ci[0],
                                              "ci_high": result.best.ci[1], "number": result.best.number,
                                              **result.best.params}, "wall_seconds": result.wall_seconds})
                tracker.close()
            return result
    except KeyboardInterrupt:  # the folder's lock is let go and an empty new folder removed by now
        raise RunInterrupted(opened[0].target if opened else out, config.env,
                             interrupted_tuning_sentence(opened[0] if opened else None)) from None


def interrupted_tuning_sentence(root: WriteFolder | None) -> str:
    """What an interrupted tuning left, read from its folder (after its lock was let go)."""
    if root is None:
        return "Tuning interrupted before its folder was made; nothing was saved."
    if root.replacing:
        return f"Tuning interrupted; the new tuning was discarded and {root.target} still holds the previous one."
    saved = sorted(p.parent.name for p in root.path.glob("trial-*/summary.json")) if root.path.is_dir() else []
    if not saved:
        gone = "" if root.path.exists() else f", so {root.path} was removed"
        return f"Tuning interrupted before any trial finished; nothing was saved{gone}; start again."
    listed = ", ".join(saved[:3]) + (", ..." if len(saved) > 3 else "")
    return (f"Tuning interrupted; {len(saved)} finished trial{'s' if len(saved) > 1 else ''} ({listed}) "
            f"{'are' if len(saved) > 1 else 'is'} saved in {root.path}, but no {TUNE_RECORD}, so it is not a "
            "finished tuning: `qlearn eval` a trial, or tune again with another --out.")


def tune_config(base: TrainConfig, fixed: dict[str, Any]) -> TrainConfig:
    """`base` with the fixed settings (DQNConfig fields go into `dqn` for a deep algo), validated."""
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    if base.is_deep:
        names |= {f.name for f in dataclasses.fields(DQNConfig)}
    unknown = sorted(set(fixed) - names)
    if unknown:
        raise QlearnError(f"Unknown setting {unknown[0]!r}; tunable hyperparameters are "
                          f"{', '.join(tunable_names(base.algo))}.")
    config = resolve_config(base, None, fixed)
    validate(config)
    return config


def run_programs(config: TrainConfig, points: list[dict[str, Any]], metric: str, eval_episodes: int,
                 root: WriteFolder | None, backend: str, on_chunk: Callable | None = None,
                 **ray_options) -> tuple[list[Trial], dict[str, Any]]:
    """Train the points as one program per structure (`by_structure`), on the vmap or Ray backend;
    trials are numbered program by program."""
    trials: list[Trial] = []
    info: dict[str, Any] = {"programs": 0}
    for group in by_structure(points):
        if backend == "ray":
            from qlearn.tune.backends import run_ray

            batch, ray_info = run_ray(config, group, metric, eval_episodes, root, first_number=len(trials),
                                      **ray_options)
            info = {**ray_info, "nodes": {**info.get("nodes", {}), **ray_info["nodes"]},
                    "tasks": info.get("tasks", 0) + ray_info["tasks"], "programs": info["programs"]}
        else:
            batch = run_points(config, group, metric, eval_episodes, root, first_number=len(trials),
                               on_chunk=on_chunk)
        trials += batch
        info["programs"] += 1
    return trials, info
