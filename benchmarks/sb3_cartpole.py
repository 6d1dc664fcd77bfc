"""Stable-Baselines3's DQN on CartPole-v1 with rl-baselines3-zoo's tuning: the peer side of the DQN benchmarks.

It imports neither qlearn nor JAX, so that run as a script it times SB3 alone, as a user's own
process would run it (`benchmarks/overhead.py` times `python benchmarks/sb3_cartpole.py --seed 0`
from outside, start-up and imports included). `benchmarks/dqn_cartpole.py` calls `sb3_run` in its
own process.

The hyperparameters are rl-baselines3-zoo's hyperparams/dqn.yml for CartPole-v1 (checked at zoo
commit ce95481b: n_timesteps 5e4, learning_rate 2.3e-3, batch_size 64, buffer_size 100000,
learning_starts 1000, gamma 0.99, target_update_interval 10, train_freq 256, gradient_steps 128,
exploration_fraction 0.16, exploration_final_eps 0.04, net_arch [256, 256]). A callback like SB3's
EvalCallback plays deterministic greedy episodes every `sb3_eval_every` steps and records the first
time the mean reaches >= 475; the seed stops there unless early stop is off. Torch runs with
`torch.set_num_threads(1)`: on a 2-core machine two threads made each gradient step 8-20x slower
(the threads fight over the cores with tiny 64 x 256 matmuls).

Needs torch and stable-baselines3 (`pip install torch==2.13.0 stable-baselines3`).

    python benchmarks/sb3_cartpole.py [--seed 0] [--quick] [--no-early-stop] [--eval-every N] [--eval-episodes N]
                                                                               (prints one JSON object)
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import json
import math
import statistics
import sys
import time

THRESHOLD = 475.0  # Gymnasium's reward_threshold for CartPole-v1
# rl-baselines3-zoo hyperparams/dqn.yml, CartPole-v1 (zoo commit ce95481b).
ZOO_CARTPOLE = {"learning_rate": 2.3e-3, "batch_size": 64, "buffer_size": 100_000, "learning_starts": 1000,
                "gamma": 0.99, "target_update_interval": 10, "train_freq": 256, "gradient_steps": 128,
                "exploration_fraction": 0.16, "exploration_final_eps": 0.04,
                "policy_kwargs": {"net_arch": [256, 256]}}
ZOO_N_TIMESTEPS = 50_000
# SB3's budget (env steps), evaluation period (env steps) and greedy episodes per evaluation.
SB3_SIZES = {
    "full": {"sb3_steps": ZOO_N_TIMESTEPS, "sb3_eval_every": 5000, "eval_episodes": 100},
    # A smoke test: a few seconds of training, nothing is expected to solve.
    "quick": {"sb3_steps": 3000, "sb3_eval_every": 1000, "eval_episodes": 10},
}


def progress(message: str) -> None:
    print(f"[benchmark {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def median_or_none(values):
    """The median of the values that are numbers (None and nan left out), or None if there are none."""
    values = [v for v in values if v is not None and not math.isnan(v)]
    return statistics.median(values) if values else None


def sb3_available() -> bool:
    return all(importlib.util.find_spec(name) is not None for name in ("torch", "stable_baselines3"))


def sb3_run(seed: int, size: dict, early_stop: bool = True) -> dict:
    """One SB3 DQN seed with the zoo's CartPole-v1 hyperparameters and an EvalCallback-like solve check."""
    import gymnasium
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(1)
    episodes, every = size["eval_episodes"], size["sb3_eval_every"]

    def eval_env(offset: int):
        # 10 envs side by side: the same 100 episodes, with batched predict calls.
        n = min(10, episodes)
        venv = DummyVecEnv([lambda: Monitor(gymnasium.make("CartPole-v1")) for _ in range(n)])
        venv.seed(seed + offset)
        return venv

    class SolveCallback(BaseCallback):
        def __init__(self, began: float):
            super().__init__()
            self.began, self.env = began, eval_env(10_000)
            self.log, self.best, self.best_state = [], -math.inf, None
            self.solved_seconds, self.solved_step, self.eval_seconds = None, None, 0.0

        def _on_step(self) -> bool:
            if self.num_timesteps % every:
                return True
            started = time.perf_counter()
            mean, _ = evaluate_policy(self.model, self.env, n_eval_episodes=episodes, deterministic=True)
            self.eval_seconds += time.perf_counter() - started
            now = time.perf_counter() - self.began
            self.log.append({"step": self.num_timesteps, "seconds": now, "mean_return": float(mean)})
            if mean > self.best:
                self.best, self.best_state = float(mean), copy.deepcopy(self.model.policy.state_dict())
            if mean >= THRESHOLD and self.solved_step is None:
                self.solved_seconds, self.solved_step = now, self.num_timesteps
                return not early_stop
            return True

    progress(f"SB3 DQN seed {seed}")
    began = time.perf_counter()
    env = gymnasium.make("CartPole-v1")
    model = DQN("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **ZOO_CARTPOLE)
    callback = SolveCallback(began)
    model.learn(total_timesteps=size["sb3_steps"], callback=callback)
    wall = time.perf_counter() - began
    fresh = None
    if callback.best_state is not None:  # the best model on fresh episodes (not timed)
        model.policy.load_state_dict(callback.best_state)
        fresh, _ = evaluate_policy(model, eval_env(20_000), n_eval_episodes=episodes, deterministic=True)
    return {"seed": seed, "wall_seconds": wall, "env_steps": int(model.num_timesteps),
            "eval_seconds": callback.eval_seconds, "best_return": callback.best,
            "best_step": max(callback.log, key=lambda e: e["mean_return"])["step"] if callback.log else None,
            "solved": callback.solved_step is not None, "time_to_solve": callback.solved_seconds,
            "solve_step": callback.solved_step, "fresh_best_return": None if fresh is None else float(fresh),
            "fresh_solved": bool(fresh is not None and fresh >= THRESHOLD), "eval_log": callback.log}


def sb3_summary(runs: list[dict]) -> dict:
    return {"seeds": len(runs), "wall_seconds": sum(r["wall_seconds"] for r in runs),
            "env_steps": sum(r["env_steps"] for r in runs),
            "eval_seconds": sum(r["eval_seconds"] for r in runs),
            "solved_fraction": sum(r["solved"] for r in runs) / len(runs),
            "fresh_solved_fraction": sum(r["fresh_solved"] for r in runs) / len(runs),
            "median_time_to_solve": median_or_none([r["time_to_solve"] for r in runs]),
            "median_wall_per_seed": statistics.median(r["wall_seconds"] for r in runs),
            "torch_threads": 1, "hyperparameters": {**ZOO_CARTPOLE, "n_timesteps": ZOO_N_TIMESTEPS},
            "runs": runs}



def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="tiny budget, for a smoke test")
    parser.add_argument("--no-early-stop", action="store_true", help="train the full budget")
    parser.add_argument("--eval-every", type=int, default=None,
                        help="env steps between greedy evaluations (qlearn's preset interval, for a like-for-like stop)")
    parser.add_argument("--eval-episodes", type=int, default=None, help="greedy episodes per evaluation")
    args = parser.parse_args(argv)
    if not sb3_available():
        print("Stable-Baselines3 (with torch) is not installed: `pip install torch==2.13.0 stable-baselines3`.",
              file=sys.stderr)
        return 2
    size = dict(SB3_SIZES["quick" if args.quick else "full"])
    if args.eval_every is not None:
        size["sb3_eval_every"] = args.eval_every
    if args.eval_episodes is not None:
        size["eval_episodes"] = args.eval_episodes
    print(json.dumps(sb3_run(args.seed, size, early_stop=not args.no_early_stop)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
