"""DQN on CartPole-v1: qlearn's tuned preset versus Stable-Baselines3 with rl-baselines3-zoo's tuning.

In one run:

(1) qlearn: the "cartpole" preset (`qlearn.presets`) on the native CartPole-v1, `--seeds` seeds
    trained side by side in one compiled program. A greedy evaluation of 100 episodes per seed runs
    every 5,000 env steps; training stops once every seed has been solved (mean return >= 475).
    A seed's time-to-solve is `TrainResult.solved_seconds`: wall seconds from the start of `train`
    (compile included) to the evaluation where it was first solved; the seeds share one program, so
    they share that clock. "Solved" in the table is the fresh re-evaluation of each seed's best
    parameters on 100 new greedy episodes (`evaluate(result, episodes=100)["per_seed_solved"]`).
(2) Stable-Baselines3's DQN with rl-baselines3-zoo's tuned CartPole-v1 hyperparameters
    (hyperparams/dqn.yml, checked at zoo commit ce95481b: n_timesteps 5e4, learning_rate 2.3e-3,
    batch_size 64, buffer_size 100000, learning_starts 1000, gamma 0.99, target_update_interval 10,
    train_freq 256, gradient_steps 128, exploration_fraction 0.16, exploration_final_eps 0.04,
    net_arch [256, 256]), `--sb3-seeds` seeds one after another on Gymnasium's CartPole-v1. A callback
    like SB3's EvalCallback plays 100 deterministic greedy episodes every 5,000 steps and records the
    first time (wall seconds since that seed's start, env and model construction included) the mean
    reaches >= 475; the seed stops there, as qlearn does (`--no-early-stop` trains full budgets on
    both sides). "Solved" is that best/solved evaluation; the best model is also re-evaluated on 100
    fresh episodes for a like-for-like check with qlearn's column. Torch runs with
    `torch.set_num_threads(1)`: on this 2-core machine two threads made each gradient step 8-20x
    slower (the threads fight over the cores with tiny 64 x 256 matmuls).
(3) Seeds in one program: qlearn's aggregate agent env-steps/s with 8 seeds vmapped versus 1 seed,
    same preset, early stop off (target_return 1e9, a fixed `--speed-steps` budget), timed on
    `train_seconds` (compile excluded). Target: >= 1.5x on a 2-core CPU.

`--others` also trains the "mountaincar" (solved: >= -110) and "acrobot" (>= -100) presets, 2 seeds
each, on their preset budgets. `--repeats N` runs qlearn's CartPole part N times (medians shown).

Needs the bench extra and torch (not listed in the extra, pick your own build):
    pip install torch==2.13.0 stable-baselines3

    python benchmarks/dqn_cartpole.py [--seeds 5] [--sb3-seeds 5] [--no-early-stop] [--others]
                                      [--repeats 1] [--quick] [--skip-sb3] [--json [PATH]]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time

import qlearn  # noqa: F401  (before jax: it sets XLA_FLAGS to split lanes across CPU cores)

import jax
import numpy as np

from qlearn.evaluation import evaluate
from qlearn.presets import apply_preset
from qlearn.training import TrainConfig, train
# SB3's side lives apart, without JAX, so that `benchmarks/overhead.py` can time it in a process of its own.
from sb3_cartpole import SB3_SIZES, THRESHOLD, median_or_none, progress, sb3_available, sb3_run, sb3_summary

TARGET_SPEEDUP_8_VS_1 = 1.5
SIZES = {
    "full": {**SB3_SIZES["full"], "steps": None, "eval_every": None, "speed_steps": 20_000, "others_steps": None},
    # A smoke test: a few seconds of training (compiling dominates), nothing is expected to solve.
    "quick": {**SB3_SIZES["quick"], "steps": 3000, "eval_every": 1000, "speed_steps": 2000, "others_steps": 2000},
}
OTHERS = {"MountainCar-v0": ("mountaincar", -110.0), "Acrobot-v1": ("acrobot", -100.0)}


def _num(x):
    """A JSON-friendly number (nan -> None)."""
    x = float(x)
    return None if math.isnan(x) else x


def qlearn_config(env: str, preset: str, seeds: int, size: dict, *, steps: int | None = None,
                  early_stop: bool = True, seed: int = 0) -> TrainConfig:
    """The preset's config, with the size's step budget and, without early stop, an unreachable target."""
    config = apply_preset(TrainConfig(env=env, algo="dqn", seeds=seeds, seed=seed), preset)
    changes = {"solve_episodes": size["eval_episodes"]}
    steps = steps if steps is not None else size["steps"]
    if steps is not None:
        changes.update(steps=steps, episodes=steps)
    if size["eval_every"] is not None:
        changes["eval_every"] = size["eval_every"]
    if not early_stop:
        changes["target_return"] = 1e9  # nothing solves: the full budget is trained
    return dataclasses.replace(config, **changes)


def qlearn_run(env: str, preset: str, seeds: int, size: dict, threshold: float,
               early_stop: bool = True) -> dict:
    """Train the preset on `seeds` seeds in one program and evaluate each seed's best parameters."""
    config = qlearn_config(env, preset, seeds, size, early_stop=early_stop)
    progress(f"qlearn {preset} preset on {env}, {seeds} seeds")
    began = time.perf_counter()
    result = train(config)
    wall = time.perf_counter() - began
    report = evaluate(result, episodes=size["eval_episodes"])
    fresh = [float(x) for x in report["per_seed_mean_return"]]
    solved = [bool(x >= threshold) for x in fresh]  # = report["per_seed_solved"] at Gymnasium's threshold
    # Without early stop the tracker's threshold is 1e9, so find the first solve in the eval log.
    first_solve_s, first_solve_step = [], []
    for lane in range(result.n_lanes):
        hit = next((e for e in result.eval_log if e["mean_return"][lane] >= threshold), None)
        first_solve_s.append(None if hit is None else hit["seconds"])
        first_solve_step.append(None if hit is None else int(hit["step"][lane]))
    best_step = []
    for lane in range(result.n_lanes):
        log = result.eval_log
        best = max(range(len(log)), key=lambda i: log[i]["mean_return"][lane]) if log else None
        best_step.append(None if best is None else int(log[best]["step"][lane]))
    return {
        "env": env, "preset": preset, "seeds": seeds, "early_stop": early_stop,
        "steps_budget": config.steps, "eval_every": config.eval_every,
        "wall_seconds": wall, "compile_seconds": result.compile_seconds, "train_seconds": result.train_seconds,
        "env_steps": result.env_steps, "per_seed_env_steps": [int(s) for s in np.asarray(result.lanes.agent.step)],
        "stopped_early": bool(result.stopped_early),
        "per_seed_best_return": [_num(x) for x in result.best_return],
        "per_seed_best_step": best_step,
        "per_seed_time_to_solve": first_solve_s, "per_seed_solve_step": first_solve_step,
        "per_seed_fresh_return": fresh, "per_seed_solved": solved,
        "solved_fraction": sum(solved) / len(solved),
        "median_time_to_solve": median_or_none(first_solve_s),
        "eval_log": [{"step": e["step"], "seconds": e["seconds"], "mean_return": e["mean_return"]}
                     for e in result.eval_log],
    }


def speed_run(seeds: int, steps: int, size: dict) -> dict:
    """Aggregate agent env-steps/s of `seeds` seeds, early stop off, compile excluded."""
    config = qlearn_config("CartPole-v1", "cartpole", seeds, size, steps=steps, early_stop=False)
    config = dataclasses.replace(config, eval_every=steps)  # one evaluation, at the end (not timed)
    progress(f"qlearn speed, {seeds} seed(s) x {steps:,} steps")
    result = train(config)
    return {"seeds": seeds, "steps_per_seed": steps, "env_steps": result.env_steps,
            "compile_seconds": result.compile_seconds, "train_seconds": result.train_seconds,
            "steps_per_s": result.env_steps / result.train_seconds}


def _plain(x):
    """numpy scalars as Python numbers, for json."""
    return x.item() if isinstance(x, np.generic) else str(x)


def _checkpoint(args, results: dict) -> None:
    """Write the numbers so far to the --json PATH (a long run that is cut off keeps its parts)."""
    if args.json and args.json != "-":
        with open(args.json, "w") as out:
            json.dump(results, out, indent=2, default=_plain)


def measure(args) -> dict:
    size = dict(SIZES["quick" if args.quick else "full"])
    if args.speed_steps:
        size["speed_steps"] = args.speed_steps
    seeds = args.seeds if args.seeds is not None else (2 if args.quick else 5)
    sb3_seeds = args.sb3_seeds if args.sb3_seeds is not None else seeds
    early_stop = not args.no_early_stop
    results: dict = {"size": "quick" if args.quick else "full", "early_stop": early_stop,
                     "cpu_count": os.cpu_count(), "devices": len(jax.local_devices()),
                     "load_average_start": list(os.getloadavg())}
    runs = [qlearn_run("CartPole-v1", "cartpole", seeds, size, THRESHOLD, early_stop)
            for _ in range(max(1, args.repeats))]
    q = dict(runs[0])
    if len(runs) > 1:
        for key in ("wall_seconds", "compile_seconds", "train_seconds", "env_steps", "solved_fraction",
                    "median_time_to_solve"):
            q[key] = median_or_none([r[key] for r in runs])
        q["repeats"] = [{k: r[k] for k in ("wall_seconds", "env_steps", "solved_fraction", "median_time_to_solve",
                                           "per_seed_time_to_solve", "per_seed_best_return")} for r in runs]
    results["qlearn"] = q
    _checkpoint(args, results)

    if args.skip_sb3:
        results["sb3"] = None
        results["sb3_skipped"] = "--skip-sb3"
    elif not sb3_available():
        results["sb3"] = None
        results["sb3_skipped"] = "stable-baselines3 or torch is not installed"
    else:
        sb3_runs = []
        for seed in range(sb3_seeds):
            sb3_runs.append(sb3_run(seed, size, early_stop))
            results["sb3_partial"] = sb3_runs
            _checkpoint(args, results)
        del results["sb3_partial"]
        results["sb3"] = sb3_summary(sb3_runs)
    sb3 = results["sb3"]
    ratio = None
    if sb3 and sb3["median_time_to_solve"] and q["median_time_to_solve"]:
        ratio = sb3["median_time_to_solve"] / q["median_time_to_solve"]
    results["ratio_time_to_solve_sb3_over_qlearn"] = ratio
    results["ratio_wall_sb3_over_qlearn"] = sb3["wall_seconds"] / q["wall_seconds"] if sb3 else None
    _checkpoint(args, results)

    one = speed_run(1, size["speed_steps"], size)
    eight = speed_run(8, size["speed_steps"], size)
    speedup = eight["steps_per_s"] / one["steps_per_s"]
    results["speed"] = {"1_seed": one, "8_seeds": eight, "ratio_8_vs_1": speedup,
                        "target": TARGET_SPEEDUP_8_VS_1, "pass": speedup >= TARGET_SPEEDUP_8_VS_1}
    _checkpoint(args, results)

    if args.others:
        results["others"] = {}
        for env, (preset, threshold) in OTHERS.items():
            others_size = dict(size, eval_every=None) if size["others_steps"] is None else dict(
                size, eval_every=size["others_steps"] // 2)
            results["others"][env] = qlearn_run(env, preset, 2, dict(others_size, steps=size["others_steps"]),
                                                threshold, early_stop)
            results["others"][env]["threshold"] = threshold
            _checkpoint(args, results)
    results["load_average_end"] = list(os.getloadavg())
    return results


def _s(x, fmt="{:.1f}"):
    return "-" if x is None else fmt.format(x)


def print_table(r: dict) -> None:
    q, sb3 = r["qlearn"], r["sb3"]
    print(f"DQN on CartPole-v1 (solved: mean >= {THRESHOLD:.0f} over {100 if r['size'] == 'full' else 'few'} "
          f"greedy episodes); {r['cpu_count']} CPU cores, {r['devices']} XLA devices; early stop "
          f"{'on' if r['early_stop'] else 'off'}; load average {r['load_average_start'][0]:.2f} at start, "
          f"{r['load_average_end'][0]:.2f} at end\n")
    header = f"{'system':<42}{'wall s':>9}{'env steps':>11}{'solved':>9}{'median t-solve s':>18}"
    print(header)
    print("-" * len(header))
    n = len(q["per_seed_solved"])
    q_solved = f"{sum(q['per_seed_solved'])}/{n}"
    sb3_solved = f"{round(sb3['solved_fraction'] * sb3['seeds'])}/{sb3['seeds']}" if sb3 else ""
    reps = f", median of {len(q['repeats'])} runs" if "repeats" in q else ""
    print(f"{'qlearn cartpole preset, ' + str(n) + ' seeds in 1 program' + reps:<42}{q['wall_seconds']:>9.1f}"
          f"{q['env_steps']:>11,.0f}{q_solved:>9}"
          f"{_s(q['median_time_to_solve']):>18}")
    if sb3:
        print(f"{'SB3 DQN, zoo hyperparams, ' + str(sb3['seeds']) + ' seeds in turn':<42}"
              f"{sb3['wall_seconds']:>9.1f}{sb3['env_steps']:>11,.0f}"
              f"{sb3_solved:>9}"
              f"{_s(sb3['median_time_to_solve']):>18}")
    else:
        print(f"SB3: skipped ({r['sb3_skipped']})")
    print(f"\nqlearn: compile {q['compile_seconds']:.1f} s, train {q['train_seconds']:.1f} s; per seed:")
    for i in range(n):
        print(f"  seed {i}: best eval {_s(q['per_seed_best_return'][i])} at step {q['per_seed_best_step'][i]}, "
              f"first solved at step {q['per_seed_solve_step'][i]} after {_s(q['per_seed_time_to_solve'][i])} s, "
              f"fresh 100-episode return of best params {q['per_seed_fresh_return'][i]:.1f}, "
              f"steps {q['per_seed_env_steps'][i]:,}")
    if sb3:
        print(f"SB3 (torch threads 1; {sb3['eval_seconds']:.1f} s of the wall were evaluations); per seed:")
        for run in sb3["runs"]:
            print(f"  seed {run['seed']}: wall {run['wall_seconds']:.1f} s, steps {run['env_steps']:,}, best eval "
                  f"{run['best_return']:.1f} at step {run['best_step']}, solved at step {run['solve_step']} after "
                  f"{_s(run['time_to_solve'])} s, fresh 100-episode return of best {_s(run['fresh_best_return'])}")
        print(f"SB3 fresh re-evaluation of best models: {sb3['fresh_solved_fraction'] * sb3['seeds']:.0f}/"
              f"{sb3['seeds']} solved")
    print(f"\nratio SB3 / qlearn median time-to-solve: {_s(r['ratio_time_to_solve_sb3_over_qlearn'], '{:.2f}x')}")
    print(f"ratio SB3 / qlearn wall (all seeds): {_s(r['ratio_wall_sb3_over_qlearn'], '{:.2f}x')}")
    s = r["speed"]
    print(f"\nseeds in one program ({s['1_seed']['steps_per_seed']:,} steps per seed, early stop off, "
          "compile excluded):")
    for key in ("1_seed", "8_seeds"):
        run = s[key]
        print(f"  {run['seeds']} seed(s): {run['steps_per_s']:>10,.0f} agent env-steps/s  (train "
              f"{run['train_seconds']:.2f} s, compile {run['compile_seconds']:.1f} s, {run['env_steps']:,} steps)")
    print(f"  8 vs 1 seed: {s['ratio_8_vs_1']:.2f}x  ({'PASS' if s['pass'] else 'FAIL'} target {s['target']}x)")
    for env, o in (r.get("others") or {}).items():
        print(f"\n{env} ({o['preset']} preset, {o['seeds']} seeds, {o['steps_budget']:,} steps budget, solved >= "
              f"{o['threshold']:.0f}): wall {o['wall_seconds']:.1f} s, env steps {o['env_steps']:,}, solved "
              f"{sum(o['per_seed_solved'])}/{o['seeds']}, median time-to-solve {_s(o['median_time_to_solve'])} s")
        for i in range(o["seeds"]):
            print(f"  seed {i}: best eval {_s(o['per_seed_best_return'][i])} at step {o['per_seed_best_step'][i]}, "
                  f"solved at step {o['per_seed_solve_step'][i]} after {_s(o['per_seed_time_to_solve'][i])} s, "
                  f"fresh return of best {o['per_seed_fresh_return'][i]:.1f}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=None, help="qlearn seeds (5; quick: 2)")
    parser.add_argument("--sb3-seeds", type=int, default=None, help="SB3 seeds, run one after another (= --seeds)")
    parser.add_argument("--no-early-stop", action="store_true", help="train full budgets on both sides")
    parser.add_argument("--repeats", type=int, default=1, help="qlearn CartPole runs (medians are shown)")
    parser.add_argument("--speed-steps", type=int, default=None, help="steps per seed of the 8-vs-1 seed timing")
    parser.add_argument("--others", action="store_true", help="also the mountaincar and acrobot presets")
    parser.add_argument("--skip-sb3", action="store_true", help="run qlearn only")
    parser.add_argument("--quick", action="store_true", help="tiny budgets, for a smoke test")
    parser.add_argument("--json", nargs="?", const="-", default=None, metavar="PATH",
                        help="print the numbers as JSON (with PATH: write them there and print the table)")
    args = parser.parse_args(argv)
    if not args.skip_sb3 and not args.quick and not sb3_available():
        print("Stable-Baselines3 (with torch) is not installed: `pip install torch==2.13.0 stable-baselines3`, "
              "or pass --skip-sb3.", file=sys.stderr)
        return 2
    if args.quick and not args.skip_sb3 and not sb3_available():
        print("Stable-Baselines3 (with torch) is not installed: skipping its part.", file=sys.stderr)
    results = measure(args)
    if args.json == "-":
        print(json.dumps(results, indent=2, default=_plain))
        return 0
    _checkpoint(args, results)
    print_table(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
