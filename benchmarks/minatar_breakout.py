"""MinAtar Breakout: the `minatar-breakout` DQN preset against the random policy (issue 20's target:
a greedy mean at least 10x the random policy's, in a run under 10 minutes on this machine).

One `qlearn.run` of the preset (what `qlearn train MinAtar/Breakout-v1 --algo dqn --seeds N`
does), compile included, in a fresh process with the compilation cache off; the greedy policy
(each seed's best parameters) is evaluated on `--episodes` fresh episodes and the random policy on
as many, in the same run. Printed: both means, their ratio and the wall clock of the whole run.

    python benchmarks/minatar_breakout.py [--seeds 1] [--seed 0] [--episodes 1000] [--out DIR] [--json]
                                          [--quick]

`--quick` (the tests' check that it runs) trains 3,000 steps and evaluates 20 episodes.

`--out DIR` keeps the run folder (metrics.csv and summary.json: the tutorial's learning curve).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

ONE_RUN = r"""
import json, sys, time
start = time.perf_counter()
import qlearn
from qlearn.presets import apply_preset
from qlearn.training import TrainConfig

seeds, seed, episodes, out, quick = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
train, dqn = {}, {}
if quick == "1":  # a short run that only checks the benchmark works
    train, dqn = {"steps": 3000, "eval_every": 1500, "solve_episodes": 5}, {"learning_starts": 500, "buffer_size": 3000}
config = apply_preset(TrainConfig(env="MinAtar/Breakout-v1", algo="dqn", seeds=seeds, seed=seed, eval_episodes=episodes,
                                  dqn=dqn, **train), "minatar-breakout", explicit={*train, *dqn})
run = qlearn.run(config, out=out, overwrite=True, progress=False)
wall = time.perf_counter() - start
summary = run.summary.to_dict()
print(json.dumps({"wall": wall, "greedy": summary["eval"]["mean_return"],
                  "per_seed": summary["eval"]["per_seed_mean_return"], "random": summary["random"]["mean_return"],
                  "steps": config.steps}))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--out", default=None)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    if args.quick:
        args.episodes = 20
    env = {**os.environ, "QLEARN_NO_CACHE": "1"}
    with tempfile.TemporaryDirectory() as scratch:
        out = args.out or os.path.join(scratch, "breakout")
        command = [sys.executable, "-c", ONE_RUN, str(args.seeds), str(args.seed), str(args.episodes), out,
                   "1" if args.quick else "0"]
        done = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    result = json.loads(done.stdout.strip().splitlines()[-1])
    result["ratio"] = result["greedy"] / result["random"]
    result["load_average"] = os.getloadavg()
    if args.json:
        print(json.dumps(result))
        return
    print(f"MinAtar/Breakout-v1, preset minatar-breakout, {result['steps']:,} steps x {args.seeds} seed(s)")
    print(f"  greedy mean return  {result['greedy']:.2f}  (per seed {', '.join(f'{v:.2f}' for v in result['per_seed'])};"
          f" {args.episodes} episodes each)")
    print(f"  random policy       {result['random']:.2f}")
    print(f"  ratio               {result['ratio']:.1f}x   (target: at least 10x)")
    print(f"  wall clock          {result['wall']:.0f} s   (whole run, compile included; target: under 600 s)")
    print(f"  load average        {', '.join(f'{v:.2f}' for v in result['load_average'])}")


if __name__ == "__main__":
    main()
