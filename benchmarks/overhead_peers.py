"""The peers of `benchmarks/overhead.py`: the same work done by Stable-Baselines3 and by MABWiser.

- `qlearn train CartPole-v1 --algo dqn --seeds 1` against SB3's DQN with rl-baselines3-zoo's
  hyperparameters on one seed (`benchmarks/sb3_cartpole.py`, torch on one thread, training until
  solved as qlearn does; with `--sb3-seeds N`, the median of N such processes). Both are whole
  fresh processes timed from outside: Python start-up and imports (torch and SB3 there, JAX and
  qlearn here) count on both sides. Targets: SB3 wall over qlearn wall at least 10x with a cold
  compilation cache, 15x warm.
- `qlearn bandit simulate ... --strategies thompson --json`'s `wall_seconds` (compiling and
  simulating, after the imports) against MABWiser's batched Thompson sampling
  (`bandit_speed.mabwiser_batched_rate`) on the same work: the same arms, `runs` independent runs of
  `horizon` decisions, each run a fresh bandit that predicts batches of 1,000 decisions and learns
  from each batch at once. Timed in this process around each run (the bandit's construction
  included, MABWiser's import not, as `wall_seconds` leaves out qlearn's). The full work is long,
  so a stated fraction of the runs is timed and scaled linearly, with a check of the linearity on
  half that fraction. Targets: at least 5x cold, 8x warm.

Each peer is optional: one missing from this interpreter is skipped with one line on stderr.
"""

from __future__ import annotations

import importlib.util
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from sb3_cartpole import SB3_SIZES, sb3_available  # imports neither torch nor JAX

BENCHMARKS = Path(__file__).resolve().parent
PEER_OF_JOB = {"dqn": "sb3", "bandit": "mabwiser"}
# Peer seconds over qlearn seconds, at least, with a cold and a warm compilation cache (issue 11).
TARGETS = {"sb3": {"cold": 10.0, "warm": 15.0}, "mabwiser": {"cold": 5.0, "warm": 8.0}}


def timed_run(command: list[str], **kwargs) -> tuple[subprocess.CompletedProcess, float]:
    """Run `command` as a fresh process; (its result, its wall seconds measured from outside)."""
    started = time.perf_counter()
    done = subprocess.run(command, **kwargs)
    return done, time.perf_counter() - started


def missing_peer(peer: str) -> str | None:
    """Why `peer` cannot run in this interpreter (one phrase), or None when it can."""
    if peer == "sb3":
        return None if sb3_available() else "stable-baselines3 or torch is not installed"
    return None if importlib.util.find_spec("mabwiser") is not None else "mabwiser is not installed"


def sb3_peer(quick: bool, work: Path, seed: int) -> dict:
    """SB3's DQN on CartPole-v1, one seed, as its own process: wall seconds and its greedy returns."""
    env = {name: value for name, value in os.environ.items() if name != "XLA_FLAGS"}
    command = [sys.executable, str(BENCHMARKS / "sb3_cartpole.py"), "--seed", str(seed),
               *(["--quick"] if quick else [])]
    done, wall = timed_run(command, cwd=work, env=env, capture_output=True, text=True, timeout=3600)
    if done.returncode != 0:
        raise SystemExit(f"sb3_cartpole.py failed with status {done.returncode}:\n{done.stderr[-3000:]}")
    run = json.loads(done.stdout.strip().splitlines()[-1])  # the script prints one JSON line last
    size = SB3_SIZES["quick" if quick else "full"]
    return {"seed": seed, "wall": wall, "env_steps": run["env_steps"], "steps_budget": size["sb3_steps"],
            "solved": run["solved"], "solve_step": run["solve_step"], "best_return": run["best_return"],
            # The best model on fresh greedy episodes: what qlearn's `eval.mean_return` reports.
            "greedy_return": run["fresh_best_return"], "greedy_episodes": size["eval_episodes"],
            "eval_seconds": run["eval_seconds"], "torch_threads": 1}


def sb3_seeds(quick: bool, work: Path, seeds: int) -> dict:
    """`seeds` one-seed SB3 processes (seeds 0, 1, ...): the median wall, and each run.

    SB3's time to solve moves a lot from seed to seed (one solves at its first evaluation, another
    never within the budget), so one seed says little; each process still trains one seed, as
    `qlearn train --seeds 1` does.
    """
    runs = [sb3_peer(quick, work, seed) for seed in range(seeds)]
    return {"wall": statistics.median(run["wall"] for run in runs), "seeds": seeds,
            "solved": sum(run["solved"] for run in runs), "runs": runs}


def linear_estimate(seconds_by_runs: dict[int, float], runs: int) -> dict:
    """The seconds of `runs` runs, scaled linearly from the most runs measured.

    Args:
        seconds_by_runs: measured run count -> seconds those runs took.
        runs: the run count to estimate.
    Returns: seconds (estimated), scaled (whether any scaling was done), and linearity: seconds per
    run at the most runs over seconds per run at the fewest (1.0 = exactly linear; None when one
    count was measured).
    """
    most, fewest = max(seconds_by_runs), min(seconds_by_runs)
    per_run = seconds_by_runs[most] / most
    linearity = None if most == fewest else per_run / (seconds_by_runs[fewest] / fewest)
    return {"seconds": per_run * runs, "scaled": most != runs, "linearity": linearity}


def measured_run_counts(runs: int, fraction: float) -> list[int]:
    """The run counts to time: all `runs`, or round(fraction * runs) and half of that."""
    measured = min(runs, max(1, round(fraction * runs)))
    return [measured] if measured == runs else sorted({max(1, measured // 2), measured})


def mabwiser_peer(rates: list[float], horizon: int, runs: int, fraction: float) -> dict:
    """MABWiser's batched Thompson sampling on `runs` runs x `horizon` steps of Bernoulli arms `rates`."""
    import mabwiser.mab  # noqa: F401  (imported untimed: `wall_seconds` starts after qlearn's imports too)
    from bandit_speed import BATCH, mabwiser_batched_rate  # imports qlearn and JAX: only when measured

    batch = min(BATCH, horizon)
    if horizon % batch:
        raise SystemExit(f"horizon {horizon} is not a multiple of MABWiser's batch of {batch} decisions.")

    def seconds_of(count: int) -> float:
        started = time.perf_counter()
        for run in range(count):
            mabwiser_batched_rate("thompson", horizon // batch, run, rates, batch)
        return time.perf_counter() - started

    seconds_by_runs = {count: seconds_of(count) for count in measured_run_counts(runs, fraction)}
    return {"runs": runs, "horizon": horizon, "arms": len(rates), "batch": batch,
            "measured_seconds": {str(count): s for count, s in seconds_by_runs.items()},
            **linear_estimate(seconds_by_runs, runs)}


def peer_ratios(peer: str, peer_seconds: float, cold_seconds: float | None, warm_seconds: float | None) -> dict:
    """Peer seconds over qlearn's, cold and warm cache, beside the issue's targets."""
    ratios = {}
    for state, qlearn_seconds in (("cold", cold_seconds), ("warm", warm_seconds)):
        value = None if not qlearn_seconds else peer_seconds / qlearn_seconds
        ratios[state] = {"ratio": value, "target": TARGETS[peer][state],
                         "pass": None if value is None else value >= TARGETS[peer][state]}
    return ratios
