"""PQN and distributional DQNs on CartPole-v1 beside qlearn's own DQN preset (issue 21's targets).

Each training runs in a fresh process. Cold (the default): the persistent compilation cache and
the program cache off, so every wall clock includes its compile, as a first run on a new machine
pays it. `--warm`: each side first runs once into a private cache folder of its own, then the
timed runs read their programs from it, as a repeated run does (no tracing, no compiling):

(1) `--algo pqn` with the "pqn-cartpole" preset versus `--algo dqn` with the "cartpole" preset, on
    the same `--seeds` seeds (root `--seed`), `--repeats` times each. Both stop once every seed is
    solved (a greedy mean >= 475 over 100 episodes at an evaluation during training). "Solved" is
    each seed's best parameters re-evaluated on 100 fresh greedy episodes. Printed: each side's
    median wall clock of `train` and of its training alone (compile excluded), and the ratio of
    the wall clocks (target: PQN <= 0.5x the DQN, every seed solved).
(2) `--distributional`: the "c51-cartpole" and "qr-cartpole" presets on the same seeds, with the
    seeds solved of each (target: at least 4 of 5).

    python benchmarks/pqn_cartpole.py [--seeds 5] [--seed 0] [--repeats 1] [--warm] [--distributional] [--json]

A held-out check is the same command with another root seed, e.g. `--seeds 3 --seed 1`.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

ONE_RUN = r"""
import json, sys, time
import qlearn
from qlearn.evaluation import evaluate
from qlearn.presets import apply_preset
from qlearn.training import TrainConfig, train

algo, preset, seeds, seed = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
config = apply_preset(TrainConfig(env="CartPole-v1", algo=algo, seeds=seeds, seed=seed, eval_episodes=0), preset)
start = time.perf_counter()
result = train(config)
wall = time.perf_counter() - start
report = evaluate(result, episodes=100)
print(json.dumps({"wall": wall, "train": result.train_seconds, "solved": list(map(bool, report["per_seed_solved"])),
                  "solved_step": result.solved_step.astype(int).tolist()}))
"""


def one_run(algo: str, preset: str, seeds: int, seed: int, cache: str | None = None) -> dict:
    """Train `preset` in a fresh process; its wall clock and solved seeds. `cache`: the cache folder
    to read and fill (a warm run); None: every cache off (a cold run)."""
    env = {name: value for name, value in os.environ.items() if name != "QLEARN_NO_CACHE"}
    env.update({"QLEARN_NO_CACHE": "1"} if cache is None else {"QLEARN_CACHE_DIR": cache})
    out = subprocess.run([sys.executable, "-c", ONE_RUN, algo, preset, str(seeds), str(seed)], env=env,
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def side(algo: str, preset: str, args) -> dict:
    """`--repeats` timed runs of one preset (after an untimed one that fills the cache, with `--warm`)."""
    with tempfile.TemporaryDirectory(prefix=f"qlearn-bench-{preset}-") as folder:
        cache = folder if args.warm else None
        if args.warm:
            one_run(algo, preset, args.seeds, args.seed, cache)
        runs = [one_run(algo, preset, args.seeds, args.seed, cache) for _ in range(args.repeats)]
    return {"preset": preset, "wall_median": statistics.median(r["wall"] for r in runs),
            "train_median": statistics.median(r["train"] for r in runs),
            "solved": [sum(r["solved"]) for r in runs], "solved_step": [r["solved_step"] for r in runs]}


def show(name: str, row: dict, seeds: int) -> None:
    print(f"{name:<5} {row['preset']:<14} wall {row['wall_median']:7.1f} s   train {row['train_median']:6.1f} s   "
          f"solved {', '.join(f'{s}/{seeds}' for s in row['solved'])}   solved at {row['solved_step']}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0, help="the root seed (0: the tuning seeds)")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--warm", action="store_true", help="time repeated runs (programs read from a cache)")
    parser.add_argument("--distributional", action="store_true", help="also C51 and QR-DQN")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = {"pqn": side("pqn", "pqn-cartpole", args), "dqn": side("dqn", "cartpole", args)}
    if args.distributional:
        rows["c51"] = side("dqn", "c51-cartpole", args)
        rows["qr"] = side("dqn", "qr-cartpole", args)
    for name, row in rows.items():
        show(name, row, args.seeds)
    ratio = rows["pqn"]["wall_median"] / rows["dqn"]["wall_median"]
    which = "warm: programs read from the cache" if args.warm else "cold: compile included"
    print(f"PQN / DQN wall clock (medians, {which}): {ratio:.2f}x (target <= 0.5x)")
    if args.json:
        print(json.dumps({**rows, "ratio": ratio, "seeds": args.seeds, "seed": args.seed, "warm": args.warm}))


if __name__ == "__main__":
    main()
