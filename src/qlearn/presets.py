"""Named starting points for deep agents: the book's chapter 6 DQNs and tuned classic-control DQNs.

A preset is a set of `TrainConfig` fields and `DQNConfig` fields; `apply_preset` lays it under
whatever the user set explicitly. `qlearn train CartPole-v1 --algo dqn` with no other option uses
the env's tuned preset (`DEFAULT_PRESETS`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from qlearn.errors import QlearnError

# The book's chapter 6 agent (Keras): two hidden layers of 24, Adam 1e-3, MSE, gamma 0.95, epsilon
# 1.0 decaying by 0.995 per episode to 0.01, learning from every transition as it comes.
# 1,000 episodes (was 300): 0.995 per episode takes ~920 episodes to reach the 0.01 floor, so 300
# episodes ended every run with epsilon still 0.22, before the climb. Measured on CartPole-v1, 4
# seeds: with replay, 300 episodes gave online returns of ~190 at best and falling (best greedy
# 310, 1 seed of 4 solved); 1,000 solved all 4 (best greedy 500, the slowest after 147k steps).
# Without replay, 300 gave best greedy 68; 1,000 gave 469 (3 of 4 solved).
_BOOK_CH6 = {
    "train": {"gamma": 0.95, "epsilon": 1.0, "epsilon_decay": 0.995, "epsilon_min": 0.01, "episodes": 1000,
              "steps": None},
    "dqn": {"hidden": (24, 24), "learning_rate": 1e-3, "loss": "mse", "max_grad_norm": None, "replay": False,
            "learning_starts": 0, "train_frequency": 1, "gradient_steps": 1, "target_update": 0},
}

PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "book-ch6": _BOOK_CH6,
    # ... and with the experience replay the chapter adds next: a 2,000-transition memory, batches of 32.
    "book-ch6-replay": {
        "train": _BOOK_CH6["train"],
        "dqn": {**_BOOK_CH6["dqn"], "replay": True, "buffer_size": 2000, "batch_size": 32, "learning_starts": 32},
    },
    # Tuned on this 2-core CPU: 5 seeds x 5 root seeds, all 25 solved (fresh greedy mean >= 475 on
    # 100 episodes), first solved between 10k and 56k env steps, 13-16 s of `train` per 5 seeds.
    # Three-step returns made the difference: without them the same network missed 1 seed in 5, and
    # the previous preset (128-128, 4x the compute per gradient step, Adam 1e-3) needed up to 90k
    # steps and missed 1 in 5 on this budget. rl-baselines3-zoo's recipe (256-256, 128 gradient
    # steps every 256 env steps, target every 10) solved 4 of 5 here, as it does in SB3 (4 of 6),
    # and its schedule on 64-64 solved 3 of 5. Greedy evaluations every 2,500 steps keep each
    # seed's best parameters, since DQN on CartPole often falls apart again after solving.
    "cartpole": {
        "train": {"gamma": 0.99, "epsilon": 1.0, "epsilon_min": 0.04, "steps": 100_000, "episodes": 100_000,
                  "eval_every": 2500},
        "dqn": {"hidden": (64, 64), "learning_rate": 2e-3, "batch_size": 64, "buffer_size": 50_000,
                "learning_starts": 1000, "train_frequency": 4, "gradient_steps": 1, "target_update": 500,
                "exploration_fraction": 0.16, "double": True, "n_step": 3},
    },
    "mountaincar": {
        "train": {"gamma": 0.98, "epsilon": 1.0, "epsilon_min": 0.07, "steps": 120_000, "episodes": 120_000,
                  "eval_every": 10_000},
        "dqn": {"hidden": (256, 256), "learning_rate": 4e-3, "batch_size": 128, "buffer_size": 10_000,
                "learning_starts": 1000, "train_frequency": 16, "gradient_steps": 8, "target_update": 600,
                "exploration_fraction": 0.2},
    },
    "acrobot": {
        "train": {"gamma": 0.99, "epsilon": 1.0, "epsilon_min": 0.1, "steps": 100_000, "episodes": 100_000,
                  "eval_every": 10_000},
        "dqn": {"hidden": (256, 256), "learning_rate": 6.3e-4, "batch_size": 128, "buffer_size": 50_000,
                "learning_starts": 0, "train_frequency": 4, "gradient_steps": 4, "target_update": 250,
                "exploration_fraction": 0.12},
    },
}

# The preset `--algo dqn` uses on an env when no DQN option is given.
DEFAULT_PRESETS = {"CartPole-v1": "cartpole", "MountainCar-v0": "mountaincar", "Acrobot-v1": "acrobot"}


def preset_names() -> tuple[str, ...]:
    return tuple(PRESETS)


def apply_preset(config, name: str, explicit: set[str] = frozenset()):
    """`config` with preset `name`'s fields, except the fields named in `explicit` (the user's).

    Args:
        config: a `TrainConfig`.
        name: a key of PRESETS.
        explicit: TrainConfig or DQNConfig field names the user set, which the preset leaves alone.
    """
    if name not in PRESETS:
        raise QlearnError(f"Unknown preset {name!r}; choose one of {', '.join(PRESETS)}.")
    preset = PRESETS[name]
    train_fields = {k: v for k, v in preset["train"].items() if k not in explicit}
    dqn_fields = {k: v for k, v in preset["dqn"].items() if k not in explicit}
    dqn = dataclasses.replace(config.dqn_config(), **dqn_fields)
    return dataclasses.replace(config, **train_fields, dqn=dqn, preset=name)
