"""TD3's and SAC's presets: Pendulum natively, MuJoCo's HalfCheetah-v5 and Hopper-v5 through Gymnasium.

Each holds TrainConfig fields (`train`), the replay and network fields (`dqn`) and TD3's and SAC's
own (`continuous`), as `qlearn.presets` lays them under the user's flags. The numbers are
rl-baselines3-zoo's (hyperparams/td3.yml and sac.yml) with Stable-Baselines3's defaults where the
zoo sets none; where ours differ, `ours` says why.
"""

from __future__ import annotations

# The zoo's Pendulum-v1: 20,000 steps. TD3: gamma 0.98, buffer 200,000, 10,000 random steps, then
# one round of 200 gradient steps per 200-step episode, Gaussian noise 0.1, Adam 1e-3. SAC: Adam
# 1e-3, SB3's defaults (100 random steps, one gradient step per env step, batch 256, tau 0.005).
_PENDULUM_TRAIN = {"gamma": 0.98, "steps": 20_000, "episodes": 100, "eval_every": 2000, "target_return": -200.0}
_SMALL = "64-64 instead of the zoo's 400-300 (TD3) and 256-256 (SAC): Pendulum needs no more, at a tenth of the compute"
# MuJoCo: the zoo's mujoco defaults (1M steps, 10,000 random steps first), SB3's defaults else.
# 10 greedy episodes after training, not TrainConfig's 1,000: each is 1,000 steps of Python env.
_MUJOCO_TRAIN = {"gamma": 0.99, "steps": 1_000_000, "episodes": 1_000_000, "eval_every": 10_000,
                 "solve_episodes": 10, "eval_episodes": 10}

CONTINUOUS_PRESETS = {
    "td3-pendulum": {
        "algos": ("td3",), "train": _PENDULUM_TRAIN,
        "dqn": {"hidden": (64, 64), "learning_rate": 1e-3, "buffer_size": 200_000, "learning_starts": 10_000,
                "batch_size": 256, "train_frequency": 200, "gradient_steps": 200, "tau": 0.005},
        "continuous": {"action_noise": 0.1},
        "ours": {"hidden": _SMALL},
    },
    "sac-pendulum": {
        "algos": ("sac",), "train": {**_PENDULUM_TRAIN, "gamma": 0.99},
        "dqn": {"hidden": (64, 64), "learning_rate": 1e-3, "buffer_size": 20_000, "learning_starts": 100,
                "batch_size": 256, "train_frequency": 1, "gradient_steps": 1, "tau": 0.005},
        "ours": {"hidden": _SMALL, "buffer_size": "20,000: the budget, so the zoo's 1M rows would never fill"},
    },
    "td3-halfcheetah": {
        "algos": ("td3",), "train": _MUJOCO_TRAIN,
        "dqn": {"hidden": (400, 300), "learning_rate": 1e-3, "buffer_size": 1_000_000, "learning_starts": 10_000,
                "batch_size": 256, "train_frequency": 1, "gradient_steps": 1, "tau": 0.005},
        "continuous": {"action_noise": 0.1}, "ours": {},
    },
    "sac-halfcheetah": {
        "algos": ("sac",), "train": _MUJOCO_TRAIN,
        "dqn": {"hidden": (256, 256), "learning_rate": 3e-4, "buffer_size": 1_000_000, "learning_starts": 10_000,
                "batch_size": 256, "train_frequency": 1, "gradient_steps": 1, "tau": 0.005},
        "ours": {},
    },
}
CONTINUOUS_PRESETS["td3-hopper"] = CONTINUOUS_PRESETS["td3-halfcheetah"]
CONTINUOUS_PRESETS["sac-hopper"] = CONTINUOUS_PRESETS["sac-halfcheetah"]

# The preset `--algo td3` / `--algo sac` uses on an env when no replay or network option is given.
DEFAULT_CONTINUOUS_PRESETS = {(algo, env): f"{algo}-{name}" for algo in ("td3", "sac")
                              for env, name in (("Pendulum-v1", "pendulum"), ("HalfCheetah-v5", "halfcheetah"),
                                                ("Hopper-v5", "hopper"))}
