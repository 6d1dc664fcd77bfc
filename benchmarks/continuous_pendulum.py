"""TD3 and SAC beside Stable-Baselines3 (issue 21's targets): Pendulum-v1 natively, HalfCheetah-v5 through the host loop.

    python benchmarks/continuous_pendulum.py [--algos td3,sac] [--seeds 8] [--repeats 1] [--no-sb3]
    python benchmarks/continuous_pendulum.py --halfcheetah [--steps 20000] [--learning-starts 10000]

Pendulum (the default): the `td3-pendulum` / `sac-pendulum` preset, 8 seeds in one `qlearn.train`
call (native Pendulum, one compiled program, compile included), then every seed's best parameters
on 100 fresh greedy episodes. Targets: every seed >= -200 within the zoo's 20,000 steps, and the
call at least 10x faster than 8 runs of SB3 with rl-baselines3-zoo's Pendulum-v1 settings (torch
on one thread; one run timed, x 8). Our presets use 64-64 networks where the zoo uses 400-300
(TD3) and 256-256 (SAC), so SB3 is also timed with 64-64 networks, the like-for-like ratio.

HalfCheetah-v5 (`--halfcheetah`, needs `qlearn[mujoco]`): SAC's env steps per second, one seed,
the `sac-halfcheetah` preset (the zoo's settings) on `--steps` env steps with no evaluations,
beside SB3's SAC on the same budget; also qlearn's host loop with learning off and the raw env
under random actions, to show where the time goes. Target: 2x SB3's steps/s.

The machine may be shared: qlearn and SB3 run interleaved, `--repeats` times, and each line
gives the medians and the load average (`os.getloadavg`) seen around the runs.
Needs `pip install torch==2.13.0 stable-baselines3` for the peer (benchmarks only).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time
from typing import Callable

import numpy as np

import qlearn
from qlearn.presets import apply_preset
from qlearn.training.config import TrainConfig

ZOO = {  # rl-baselines3-zoo hyperparams/{td3,sac}.yml (SB3's defaults elsewhere)
    ("td3", "Pendulum-v1"): dict(learning_rate=1e-3, buffer_size=200_000, learning_starts=10_000, gamma=0.98,
                                 train_freq=(1, "episode"), gradient_steps=-1,
                                 policy_kwargs=dict(net_arch=[400, 300])),
    ("sac", "Pendulum-v1"): dict(learning_rate=1e-3),
    ("sac", "HalfCheetah-v5"): dict(learning_starts=10_000),
}
STEPS = 20_000
SMALL = [64, 64]  # our Pendulum presets' networks


def load() -> float:
    """The 1-minute load average (how busy the machine was)."""
    return os.getloadavg()[0]


def timed(run: Callable[[], object]) -> tuple[float, object, dict]:
    """(wall seconds, what `run` returned, {"load": the load average at its end, "cpu": CPU seconds
    of this process's threads meanwhile, less sensitive than wall time to a busy machine})."""
    started, cpu = time.perf_counter(), time.process_time()
    out = run()
    return time.perf_counter() - started, out, {"load": load(), "cpu": time.process_time() - cpu}


def qlearn_pendulum(algo: str, seeds: int, seed: int) -> dict:
    config = apply_preset(TrainConfig(env="Pendulum-v1", algo=algo, seeds=seeds, seed=seed), f"{algo}-pendulum")
    seconds, result, seen = timed(lambda: qlearn.train(config))
    report = qlearn.evaluate(result, episodes=100, seed=123)
    return {"seconds": seconds, **seen, "per_seed": np.asarray(report["per_seed_mean_return"]),
            "steps": int(np.max(result.lanes.agent.step))}


def sb3_model(algo: str, env_id: str, net_arch: list[int] | None = None, **overrides):
    import gymnasium
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.noise import NormalActionNoise

    torch.set_num_threads(1)
    env = gymnasium.make(env_id)
    kwargs = {**ZOO.get((algo, env_id), {}), **overrides}
    if net_arch is not None:
        kwargs["policy_kwargs"] = dict(net_arch=net_arch)
    if algo == "td3":
        dim = env.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(dim), 0.1 * np.ones(dim))
    return (TD3 if algo == "td3" else SAC)("MlpPolicy", env, seed=0, device="cpu", **kwargs)


def sb3_pendulum(algo: str, net_arch: list[int] | None = None) -> dict:
    import gymnasium
    from stable_baselines3.common.evaluation import evaluate_policy

    model = sb3_model(algo, "Pendulum-v1", net_arch)
    seconds, _, seen = timed(lambda: model.learn(STEPS))
    mean, _ = evaluate_policy(model, gymnasium.make("Pendulum-v1"), n_eval_episodes=100, deterministic=True)
    return {"seconds": seconds, **seen, "mean": float(mean)}


def median(runs: list[dict], key: str) -> float:
    return float(statistics.median(run[key] for run in runs))


def pendulum(args) -> None:
    for algo in args.algos.split(","):
        ours, zoo, small = [], [], []
        for repeat in range(args.repeats):  # interleaved, so the machine's load falls on all alike
            ours.append(qlearn_pendulum(algo, args.seeds, args.seed))
            per_seed = ours[-1]["per_seed"]
            print(f"{algo} qlearn, seeds {args.seed}..{args.seed + args.seeds - 1} in one call: "
                  f"{ours[-1]['seconds']:.1f} s ({ours[-1]['cpu']:.0f} s CPU, load {ours[-1]['load']:.1f}), steps per seed {ours[-1]['steps']:,} "
                  f"(<= {STEPS:,}), greedy means {np.round(per_seed, 1).tolist()}, worst {per_seed.min():.1f} "
                  f"({'every seed >= -200' if per_seed.min() >= -200 else 'NOT every seed >= -200'})", flush=True)
            if args.no_sb3:
                continue
            zoo.append(sb3_pendulum(algo))
            small.append(sb3_pendulum(algo, SMALL))
            print(f"{algo} SB3 (1 thread), one run: zoo nets {zoo[-1]['seconds']:.1f} s ({zoo[-1]['cpu']:.0f} s CPU, "
                  f"load {zoo[-1]['load']:.1f}, greedy mean {zoo[-1]['mean']:.1f}), 64-64 nets "
                  f"{small[-1]['seconds']:.1f} s ({small[-1]['cpu']:.0f} s CPU, load {small[-1]['load']:.1f}, "
                  f"greedy mean {small[-1]['mean']:.1f})", flush=True)
        if args.no_sb3:
            continue
        for clock in ("seconds", "cpu"):
            mine = median(ours, clock)
            for name, runs in (("zoo nets", zoo), ("64-64 nets", small)):
                eight = median(runs, clock) * args.seeds
                print(f"{algo} medians of {args.repeats}, {'wall' if clock == 'seconds' else 'CPU'} seconds: qlearn "
                      f"{mine:.1f} for {args.seeds} seeds; SB3 {name} {eight / args.seeds:.1f} x {args.seeds} = "
                      f"{eight:.1f}; qlearn {eight / mine:.1f}x faster (target >= 10x)", flush=True)


def qlearn_cheetah(steps: int, learning_starts: int) -> dict:
    config = apply_preset(TrainConfig(env="HalfCheetah-v5", algo="sac", seeds=1), "sac-halfcheetah")
    config = dataclasses.replace(config, steps=steps, eval_every=None,
                                 dqn=dataclasses.replace(config.dqn, learning_starts=learning_starts))
    seconds, _, seen = timed(lambda: qlearn.train(config))
    return {"seconds": seconds, **seen, "rate": steps / seconds}


def sb3_cheetah(steps: int, learning_starts: int) -> dict:
    model = sb3_model("sac", "HalfCheetah-v5", learning_starts=learning_starts)
    seconds, _, seen = timed(lambda: model.learn(steps))
    return {"seconds": seconds, **seen, "rate": steps / seconds}


def raw_cheetah(steps: int) -> dict:
    import gymnasium

    env = gymnasium.make("HalfCheetah-v5")
    env.reset(seed=0)
    env.action_space.seed(0)

    def run():
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()

    seconds, _, seen = timed(run)
    return {"seconds": seconds, **seen, "rate": steps / seconds}


def halfcheetah(args) -> None:
    runs: dict[str, list[dict]] = {"qlearn": [], "sb3": [], "qlearn, learning off": [], "raw env": []}
    for repeat in range(args.repeats):
        runs["qlearn"].append(qlearn_cheetah(args.steps, args.learning_starts))
        if not args.no_sb3:
            runs["sb3"].append(sb3_cheetah(args.steps, args.learning_starts))
        runs["qlearn, learning off"].append(qlearn_cheetah(args.steps, args.steps))
        runs["raw env"].append(raw_cheetah(args.steps))
        print(f"repeat {repeat + 1}: " + ", ".join(f"{name} {r[-1]['rate']:.0f} steps/s ({r[-1]['cpu']:.0f} s CPU, "
                                                f"load {r[-1]['load']:.1f})"
                                                for name, r in runs.items() if r), flush=True)
    rates = {name: median(r, "rate") for name, r in runs.items() if r}
    per_cpu = {name: args.steps / median(r, "cpu") for name, r in runs.items() if r}
    print(f"SAC on HalfCheetah-v5, {args.steps:,} env steps, learning from step {args.learning_starts:,}, one seed, "
          f"medians of {args.repeats}: " + ", ".join(f"{name} {rates[name]:.0f} steps/s ({per_cpu[name]:.0f} per CPU "
                                                    "second)" for name in rates))
    if "sb3" in rates:
        print(f"qlearn is {rates['qlearn'] / rates['sb3']:.2f}x SB3's steps/s, {per_cpu['qlearn'] / per_cpu['sb3']:.2f}x "
              "per CPU second (target >= 2x)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", default="td3,sac")
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0, help="the first seed (8 for held-out seeds 8..15)")
    parser.add_argument("--repeats", type=int, default=1, help="interleaved runs of each; medians are quoted")
    parser.add_argument("--no-sb3", action="store_true", help="qlearn only")
    parser.add_argument("--halfcheetah", action="store_true", help="SAC's steps/s on HalfCheetah-v5 instead")
    parser.add_argument("--steps", type=int, default=STEPS, help="HalfCheetah's env steps")
    parser.add_argument("--learning-starts", type=int, default=10_000, help="HalfCheetah: random steps first")
    args = parser.parse_args()
    print(f"load average at the start {load():.1f} on {os.cpu_count()} cores", flush=True)
    (halfcheetah if args.halfcheetah else pendulum)(args)


if __name__ == "__main__":
    main()
