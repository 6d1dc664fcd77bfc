"""Atari smoke: qlearn's DQN with the Nature CNN beside SB3's DQN CnnPolicy, Breakout, one budget.

Both sides play `ALE/Breakout-v5` made with frameskip=1 inside the DQN papers' preprocessing
(qlearn's: Gymnasium's AtariPreprocessing, a lost life terminal for learning, rewards clipped to
their sign, 4 frames stacked; SB3's: its AtariWrapper and VecFrameStack(4)), for `--steps` agent
steps (20,000; each is 4 frames), learning from step 1,000 with a 10,000-transition buffer, one
gradient step every 4 env steps on batches of 32, Adam 1e-4, the target network copied every
1,000 steps, epsilon 1 -> 0.01 over the first 10%. Each side runs in its own process (imports
included in its process time); torch runs on one thread. The target is qlearn >= 1.5x faster.

Needs qlearn[atari] and, for the peer, `pip install torch==2.13.0 stable-baselines3`.

    python benchmarks/atari_smoke.py [--steps 20000] [--quick] [--skip-sb3] [--json]
    python benchmarks/atari_smoke.py --side qlearn|sb3 [--steps N]     (one side, one JSON line)
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import time

ENV_ID = "ALE/Breakout-v5"
SETTINGS = {"buffer_size": 10_000, "learning_starts": 1000, "batch_size": 32, "train_frequency": 4,
            "target_update": 1000, "learning_rate": 1e-4, "gamma": 0.99, "exploration_fraction": 0.1,
            "final_epsilon": 0.01}


def qlearn_side(steps: int) -> dict:
    began = time.perf_counter()
    import qlearn

    s = SETTINGS
    imported = time.perf_counter()
    # One greedy episode at the end (the evaluation a chunk ends with); SB3's learn() plays none.
    result = qlearn.train(env=ENV_ID, algo="dqn", seeds=1, steps=steps, episodes=10**7, buffer_size=s["buffer_size"],
                          learning_starts=s["learning_starts"], batch_size=s["batch_size"],
                          train_frequency=s["train_frequency"], gradient_steps=1, target_update=s["target_update"],
                          learning_rate=s["learning_rate"], gamma=s["gamma"],
                          exploration_fraction=s["exploration_fraction"], epsilon=1.0, epsilon_min=s["final_epsilon"],
                          eval_every=steps, solve_episodes=1)
    learned = time.perf_counter()
    return {"side": "qlearn", "learn_seconds": learned - imported, "train_seconds": result.train_seconds,
            "process_seconds": learned - began, "network": type(result.agent.network).__name__,
            "updates": int(result.lanes.agent.updates[0]), "episodes": int(result.lanes.agent.episode[0])}


def sb3_side(steps: int) -> dict:
    began = time.perf_counter()
    import ale_py
    import gymnasium
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.atari_wrappers import AtariWrapper
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

    torch.set_num_threads(1)
    gymnasium.register_envs(ale_py)
    s = SETTINGS
    env = VecFrameStack(DummyVecEnv([lambda: AtariWrapper(gymnasium.make(ENV_ID, frameskip=1))]), 4)
    imported = time.perf_counter()
    model = DQN("CnnPolicy", env, seed=0, device="cpu", verbose=0, buffer_size=s["buffer_size"],
                learning_starts=s["learning_starts"], batch_size=s["batch_size"], train_freq=s["train_frequency"],
                gradient_steps=1, target_update_interval=s["target_update"], learning_rate=s["learning_rate"],
                gamma=s["gamma"], exploration_fraction=s["exploration_fraction"],
                exploration_final_eps=s["final_epsilon"], optimize_memory_usage=False)
    model.learn(total_timesteps=steps)
    learned = time.perf_counter()
    return {"side": "sb3", "learn_seconds": learned - imported, "process_seconds": learned - began,
            "updates": int(model._n_updates), "env_steps": int(model.num_timesteps)}


def one_side(side: str, steps: int) -> dict:
    """Run one side in a fresh process: its JSON line."""
    done = subprocess.run([sys.executable, __file__, "--side", side, "--steps", str(steps)], capture_output=True,
                          text=True)
    if done.returncode != 0:
        raise SystemExit(f"the {side} side failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--quick", action="store_true", help="1,200 steps: a smoke test of the benchmark itself")
    parser.add_argument("--side", choices=("qlearn", "sb3"))
    parser.add_argument("--skip-sb3", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.quick:
        args.steps = 1200
    if args.side:
        print(json.dumps((qlearn_side if args.side == "qlearn" else sb3_side)(args.steps)))
        return
    out = {"env": ENV_ID, "steps": args.steps, **SETTINGS, "qlearn": one_side("qlearn", args.steps)}
    peers = all(importlib.util.find_spec(name) for name in ("torch", "stable_baselines3"))
    if not args.skip_sb3 and peers:
        out["sb3"] = one_side("sb3", args.steps)
        out["speedup"] = out["sb3"]["learn_seconds"] / out["qlearn"]["learn_seconds"]
        out["speedup_process"] = out["sb3"]["process_seconds"] / out["qlearn"]["process_seconds"]
    if args.json:
        print(json.dumps(out))
        return
    q = out["qlearn"]
    print(f"Atari smoke, {ENV_ID}, {args.steps:,} steps, learning from {SETTINGS['learning_starts']:,}, "
          f"buffer {SETTINGS['buffer_size']:,}")
    print(f"  qlearn ({q['network']}): {q['learn_seconds']:.1f} s training ({q['process_seconds']:.1f} s process)")
    if "sb3" in out:
        print(f"  SB3 DQN CnnPolicy:   {out['sb3']['learn_seconds']:.1f} s training "
              f"({out['sb3']['process_seconds']:.1f} s process)")
        print(f"  speedup: {out['speedup']:.2f}x training, {out['speedup_process']:.2f}x process (target >= 1.5x)")
    else:
        print("  SB3 skipped (pip install torch==2.13.0 stable-baselines3)")


if __name__ == "__main__":
    main()
