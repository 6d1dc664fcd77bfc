"""TD3 and SAC on Pendulum-v1 (issue 21's targets), each beside Stable-Baselines3 with rl-baselines3-zoo's settings.

    python benchmarks/continuous_pendulum.py [--algos td3,sac] [--seeds 8] [--no-sb3]

qlearn: the `td3-pendulum` / `sac-pendulum` preset, 8 seeds in one `qlearn.train` call (native
Pendulum, one compiled program), then every seed's best parameters on 100 fresh greedy episodes.
Targets: every seed >= -200 within the zoo's 20,000 steps, and the call (compile included) at
least 10x faster than 8 runs of SB3. SB3: one run with the zoo's Pendulum-v1 settings, torch on
one thread, timed and multiplied by 8, then its policy on 100 deterministic episodes.
Needs `pip install torch==2.13.0 stable-baselines3` for the peer (benchmarks only).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import qlearn
from qlearn.presets import apply_preset
from qlearn.training.config import TrainConfig

ZOO = {  # rl-baselines3-zoo hyperparams/{td3,sac}.yml, Pendulum-v1 (SB3's defaults elsewhere)
    "td3": dict(learning_rate=1e-3, buffer_size=200_000, learning_starts=10_000, gamma=0.98,
                train_freq=(1, "episode"), gradient_steps=-1, policy_kwargs=dict(net_arch=[400, 300])),
    "sac": dict(learning_rate=1e-3),
}
STEPS = 20_000


def qlearn_run(algo: str, seeds: int) -> dict:
    config = apply_preset(TrainConfig(env="Pendulum-v1", algo=algo, seeds=seeds), f"{algo}-pendulum")
    started = time.perf_counter()
    result = qlearn.train(config)
    seconds = time.perf_counter() - started
    report = qlearn.evaluate(result, episodes=100, seed=123)
    return {"seconds": seconds, "per_seed": np.asarray(report["per_seed_mean_return"]),
            "steps": np.asarray(result.lanes.agent.step)}


def sb3_run(algo: str) -> dict:
    import gymnasium
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.noise import NormalActionNoise

    torch.set_num_threads(1)
    env = gymnasium.make("Pendulum-v1")
    kwargs = dict(ZOO[algo])
    if algo == "td3":
        kwargs["action_noise"] = NormalActionNoise(np.zeros(1), 0.1 * np.ones(1))
    model = (TD3 if algo == "td3" else SAC)("MlpPolicy", env, seed=0, device="cpu", **kwargs)
    started = time.perf_counter()
    model.learn(STEPS)
    seconds = time.perf_counter() - started
    mean, _ = evaluate_policy(model, gymnasium.make("Pendulum-v1"), n_eval_episodes=100, deterministic=True)
    return {"seconds": seconds, "mean": float(mean)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", default="td3,sac")
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--no-sb3", action="store_true", help="qlearn only")
    args = parser.parse_args()
    for algo in args.algos.split(","):
        ours = qlearn_run(algo, args.seeds)
        worst = float(ours["per_seed"].min())
        print(f"{algo} qlearn: {args.seeds} seeds in one call {ours['seconds']:.1f} s, steps per seed "
              f"{int(ours['steps'].max()):,} (<= {STEPS:,}), greedy means {np.round(ours['per_seed'], 1).tolist()}, "
              f"worst {worst:.1f} ({'every seed >= -200' if worst >= -200 else 'NOT every seed >= -200'})", flush=True)
        if args.no_sb3:
            continue
        peer = sb3_run(algo)
        eight = peer["seconds"] * args.seeds
        print(f"{algo} SB3 (zoo settings, 1 thread): one run {peer['seconds']:.1f} s x {args.seeds} = {eight:.1f} s, "
              f"greedy mean {peer['mean']:.1f}; qlearn is {eight / ours['seconds']:.1f}x faster (target >= 10x)",
              flush=True)


if __name__ == "__main__":
    main()
