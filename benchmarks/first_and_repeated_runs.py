"""The first run and the repeated run (issue 18): every target ratio beside its baseline, in one run.

Each job runs as a user runs it, a fresh `qlearn ... --json` process, first with an empty private
cache folder (cold: nothing compiled, nothing exported), then again on the folder it filled (warm:
programs read back from `programs/`, compiled from `xla/`). Measured, on one machine, in one run:

- `python -c "import jax"` and `qlearn train --help` / `qlearn --help` (medians of 3): help at most
  0.2x the import;
- the quickstart, cold and warm: warm under half of cold;
- `qlearn train Taxi-v4 --episodes 10000 --seeds 4`, warm wall at most 2x (import jax + its
  `timings.train`);
- `qlearn train CartPole-v1 --algo dqn --seeds 1 --seed S` for S = 0..4, each seed cold in its own
  empty cache and then warm: the median walls, and the cold run's total compile seconds
  (`qlearn.cache.compile_stats()` of the process: every program's XLA compile, across threads);
  with `--baseline-src DIR` (an older checkout's `src/`, e.g. `git archive e155213 src | tar -x -C
  DIR/..`) the same cold seed 0 run on that code, so the compile halving is measured against a
  baseline from this run;
- Stable-Baselines3's DQN (rl-baselines3-zoo's CartPole settings, `sb3_cartpole.py`) on the same 5
  seeds, each its own process, stopped at the same "solved" qlearn stops at: greedy evaluations of
  qlearn's `solve_episodes` episodes every `eval_every` env steps of qlearn's CartPole preset, mean
  >= 475. SB3's process wall (imports included, as qlearn's) over qlearn's: at least 5x cold, 15x warm.

    python benchmarks/first_and_repeated_runs.py [--seeds 5] [--baseline-src DIR] [--skip-sb3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from overhead import QLEARN, last_json, process_env, reported
from overhead_peers import timed_run
from sb3_cartpole import sb3_available

BENCHMARKS = Path(__file__).resolve().parent
TARGETS = {"help_over_import_jax": 0.2, "quickstart_warm_over_cold": 0.5, "taxi_warm_over_import_and_train": 2.0,
           "dqn_cold_compile_over_baseline": 0.5, "sb3_over_dqn_cold": 5.0, "sb3_over_dqn_warm": 15.0}


def qlearn_process(args: list[str], cache_dir: Path, work: Path, label: str, src: Path | None = None) -> dict:
    """One fresh `qlearn` process: its wall, its JSON and the process's compile statistics."""
    stats_file = work / f"{label}-stats.json"
    env = process_env(cache_dir, stats_file)
    if src is not None:  # the baseline's code instead of this checkout's
        env["PYTHONPATH"] = str(src)
    command = [*QLEARN, *(a.replace("{out}", str(work / f"{label}-run")) for a in args)]
    done, wall = timed_run(command, cwd=work, env=env, capture_output=True, text=True, timeout=3600)
    if done.returncode != 0:
        raise SystemExit(f"{label} failed with status {done.returncode}:\n{done.stderr[-3000:]}")
    stats = json.loads(stats_file.read_text()) if stats_file.exists() else {}
    data = last_json(done.stdout)
    return {"wall": wall, "train": reported(data, "train"), "compile": stats.get("compile_seconds"),
            "trace_and_lower": (stats["trace_seconds"] + stats["lower_seconds"]) if stats else None,
            "programs": (data.get("timings") or {}).get("programs") if isinstance(data, dict) else None}


def cold_then_warm(args: list[str], work: Path, label: str) -> dict:
    cache = Path(tempfile.mkdtemp(prefix=f"{label}-cache-", dir=work))
    return {"cold": qlearn_process(args, cache, work, f"{label}-cold"),
            "warm": qlearn_process(args, cache, work, f"{label}-warm")}


def median_wall(command: list[str], work: Path, env: dict, repeats: int = 3) -> float:
    return statistics.median(timed_run(command, cwd=work, env=env, capture_output=True, timeout=600)[1]
                             for _ in range(repeats))


def qlearn_preset_evaluations() -> tuple[int, int]:
    """(eval_every, solve_episodes) of `qlearn train CartPole-v1 --algo dqn`: the preset's schedule."""
    sys.path.insert(0, str(BENCHMARKS.parent / "src"))
    from qlearn.presets import PRESETS
    from qlearn.training.config import TrainConfig

    return PRESETS["cartpole"]["train"]["eval_every"], TrainConfig.solve_episodes


def sb3_process(seed: int, every: int, episodes: int, work: Path) -> dict:
    env = {name: value for name, value in os.environ.items() if name != "XLA_FLAGS"}
    command = [sys.executable, str(BENCHMARKS / "sb3_cartpole.py"), "--seed", str(seed), "--eval-every", str(every),
               "--eval-episodes", str(episodes)]
    done, wall = timed_run(command, cwd=work, env=env, capture_output=True, text=True, timeout=3600)
    if done.returncode != 0:
        raise SystemExit(f"sb3_cartpole.py failed with status {done.returncode}:\n{done.stderr[-3000:]}")
    run = json.loads(done.stdout.strip().splitlines()[-1])
    return {"seed": seed, "wall": wall, "solved": run["solved"], "time_to_solve": run["time_to_solve"],
            "solve_step": run["solve_step"]}


def ratio(numerator, denominator):
    return None if not numerator or not denominator else numerator / denominator


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--baseline-src", type=Path, default=None, help="an older checkout's src/ folder")
    parser.add_argument("--skip-sb3", action="store_true")
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="first-and-repeated-"))
    env = process_env(work / "help-cache", work / "help-stats.json")
    out: dict = {"load_average": os.getloadavg()[0]}
    out["import_jax"] = median_wall([sys.executable, "-c", "import jax"], work, env)
    out["train_help"] = median_wall([*QLEARN, "train", "--help"], work, env)
    out["root_help"] = median_wall([*QLEARN, "--help"], work, env)
    out["quickstart"] = cold_then_warm(["quickstart", "--json", "--out", "{out}"], work, "quickstart")
    out["taxi"] = cold_then_warm(["train", "Taxi-v4", "--episodes", "10000", "--seeds", "4", "--json", "--out",
                                  "{out}"], work, "taxi")
    dqn = [cold_then_warm(["train", "CartPole-v1", "--algo", "dqn", "--seeds", "1", "--seed", str(seed), "--json",
                           "--out", "{out}"], work, f"dqn{seed}") for seed in range(args.seeds)]
    out["dqn"] = {state: {"wall": statistics.median(r[state]["wall"] for r in dqn),
                          "compile": statistics.median(r[state]["compile"] for r in dqn),
                          "runs": [r[state] for r in dqn]} for state in ("cold", "warm")}
    if args.baseline_src is not None:
        baseline_cache = Path(tempfile.mkdtemp(prefix="baseline-cache-", dir=work))
        out["dqn_baseline_cold"] = qlearn_process(["train", "CartPole-v1", "--algo", "dqn", "--seeds", "1", "--seed",
                                                   "0", "--json", "--out", "{out}"], baseline_cache, work,
                                                  "baseline-cold", src=args.baseline_src.resolve())
    if not args.skip_sb3 and sb3_available():
        every, episodes = qlearn_preset_evaluations()
        runs = [sb3_process(seed, every, episodes, work) for seed in range(args.seeds)]
        out["sb3"] = {"eval_every": every, "eval_episodes": episodes,
                      "wall": statistics.median(r["wall"] for r in runs), "runs": runs}
    taxi_warm = out["taxi"]["warm"]
    out["ratios"] = {
        "help_over_import_jax": ratio(out["train_help"], out["import_jax"]),
        "quickstart_warm_over_cold": ratio(out["quickstart"]["warm"]["wall"], out["quickstart"]["cold"]["wall"]),
        "taxi_warm_over_import_and_train": ratio(taxi_warm["wall"], out["import_jax"] + (taxi_warm["train"] or 0)),
        "dqn_cold_compile_over_baseline": ratio(out["dqn"]["cold"]["runs"][0]["compile"],
                                                (out.get("dqn_baseline_cold") or {}).get("compile")),
        "sb3_over_dqn_cold": ratio((out.get("sb3") or {}).get("wall"), out["dqn"]["cold"]["wall"]),
        "sb3_over_dqn_warm": ratio((out.get("sb3") or {}).get("wall"), out["dqn"]["warm"]["wall"]),
    }
    for name, value in out["ratios"].items():
        target = TARGETS[name]
        at_least = name.startswith("sb3")
        verdict = "-" if value is None else ("pass" if (value >= target if at_least else value <= target) else "MISS")
        print(f"{name:<36}{'-' if value is None else f'{value:.2f}':>8}  target {'>=' if at_least else '<='} "
              f"{target}  {verdict}")
    text = json.dumps(out, indent=2)
    print(text)
    if args.json is not None:
        args.json.write_text(text)


if __name__ == "__main__":
    main()
