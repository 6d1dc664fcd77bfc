"""Named starting points: the book's settings per chapter (read from `qlearn.book`), and tuned DQNs.

A preset says which algos it is for and holds `TrainConfig` fields (`train`) and, for a deep agent,
`DQNConfig` fields (`dqn`); `apply_preset` lays it under whatever the user set explicitly and
refuses an algo it is not for. A book preset takes every value the book prints from the table in
`qlearn.book`; where the book prints none, the preset's `ours` names the field and why qlearn's
choice fills it. `qlearn train CartPole-v1 --algo dqn` with no other option uses the env's tuned
preset (`DEFAULT_PRESETS`). Presets never set env options: the book's loops have no time limit,
which on Taxi is `--env-arg max_episode_steps=none`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import qlearn.book as book  # the module, not the package (`from qlearn import book`), whose public names lead back here
from qlearn.agents.algos import TABULAR_RULES
from qlearn.continuous_presets import CONTINUOUS_PRESETS, DEFAULT_CONTINUOUS_PRESETS
from qlearn.errors import QlearnError


def _from_book(chapter: int, *names: str, **renamed: str) -> dict[str, Any]:
    """{field: the book's value} for `names` of `chapter` (fields named as the table names them),
    and for `renamed` field=table-name pairs."""
    pairs = {**{name: name for name in names}, **renamed}
    return {field: book.value(chapter, name) for field, name in pairs.items()}


# Chapter 3: the random agent, 10,000 episodes.
_BOOK_CH3 = {"algos": ("random",), "train": _from_book(3, "episodes"), "ours": {}}

# Chapter 4: Q-learning (here any tabular rule) as printed for its 10,000-episode run, on a
# float64 table: the book's `np.zeros` Q-table is NumPy's float64. At its gamma 0.1 every Q-value
# sits near -1.11 and a state n steps from the drop-off differs from its neighbours by ~20 * 0.1^n,
# below float32's spacing at 1.1 (1.2e-7) from n = 8 on: in float32 far states tie and the taxi wanders.
_BOOK_CH4 = {
    "algos": TABULAR_RULES,
    "train": {**_from_book(4, "gamma", "alpha", "epsilon", "episodes", "initial_q", "q_dtype"), "epsilon_decay": None},
    "ours": {},
}

# Chapter 5: the Q-network on one-hot states: one linear layer, SGD on a sum of squares.
_BOOK_CH5 = {
    "algos": ("q-network",),
    "train": {**_from_book(5, "gamma", "epsilon", "epsilon_decay", "episodes"), "epsilon_min": 0.0, "steps": None},
    "dqn": {**_from_book(5, "linear", "loss", "optimizer", "learning_rate"), "max_grad_norm": None, "replay": False,
            "learning_starts": 0, "train_frequency": 1, "gradient_steps": 1, "target_update": 0},
    "ours": {"epsilon_min": "the book prints no floor for its 0.99 decay: none (0)"},
}

# Chapter 6: the Keras DQN, fitted on each transition as it comes, with the printed update
# alpha * (r + gamma * max Q(s')) (`target_scale`) and -1 on the failing step (`terminal_reward`).
# The quirk's effective discount, 0.1, looks about two steps ahead. Measured on CartPole-v1 (this
# 2-core CPU): 150 episodes x 3 seeds and 200 x 2, without and with replay, scored 18-29 online on
# the last episodes (random: ~22), in the tens like the book's printed runs.
_BOOK_CH6 = {
    "algos": ("dqn",),
    "train": {**_from_book(6, "gamma", "epsilon", "epsilon_decay"), "epsilon_min": 0.0, "episodes": 1000,
              "steps": None},
    "dqn": {**_from_book(6, "hidden", "loss", "optimizer", "target_update", "terminal_reward",
                         target_scale="alpha"),
            "learning_rate": 1e-3, "max_grad_norm": None, "replay": False, "learning_starts": 0,
            "train_frequency": 1, "gradient_steps": 1},
    "ours": {"learning_rate": "Adam's rate is a variable whose value the book does not print: Keras's default, 1e-3",
             "episodes": "the book prints no budget: 1,000 episodes, by when epsilon x0.99 per episode is 4e-5",
             "epsilon_min": "the book prints no floor for its 0.99 decay: none (0)",
             "max_grad_norm": "Keras clips no gradient unless told: none"},
}

PRESETS: dict[str, dict[str, Any]] = {
    "book-ch3": _BOOK_CH3,
    "book-ch4": _BOOK_CH4,
    # ... and the chapter's decay: epsilon x0.99 once per episode, no floor.
    "book-ch4-decay": {**_BOOK_CH4, "train": {**_BOOK_CH4["train"],
                                              **_from_book(4, "epsilon_decay", "epsilon_min")}},
    "book-ch5": _BOOK_CH5,
    "book-ch6": _BOOK_CH6,
    # ... and with the experience replay the chapter adds next, whose sizes the book does not print.
    "book-ch6-replay": {
        **_BOOK_CH6,
        "dqn": {**_BOOK_CH6["dqn"], "replay": True, "buffer_size": 2000, "batch_size": 32, "learning_starts": 32},
        "ours": {**_BOOK_CH6["ours"],
                 "buffer_size": "the book's deque has no printed length: 2,000 transitions",
                 "batch_size": "the book's batch_size is not printed: 32, Keras's default batch",
                 "learning_starts": "learning waits until one batch is in the memory: 32"},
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
        "algos": ("dqn",),
        "train": {"gamma": 0.99, "epsilon": 1.0, "epsilon_min": 0.04, "steps": 100_000, "episodes": 100_000,
                  "eval_every": 2500},
        "dqn": {"hidden": (64, 64), "learning_rate": 2e-3, "batch_size": 64, "buffer_size": 50_000,
                "learning_starts": 1000, "train_frequency": 4, "gradient_steps": 1, "target_update": 500,
                "exploration_fraction": 0.16, "double": True, "n_step": 3},
    },
    "mountaincar": {
        "algos": ("dqn",),
        "train": {"gamma": 0.98, "epsilon": 1.0, "epsilon_min": 0.07, "steps": 120_000, "episodes": 120_000,
                  "eval_every": 10_000},
        "dqn": {"hidden": (256, 256), "learning_rate": 4e-3, "batch_size": 128, "buffer_size": 10_000,
                "learning_starts": 1000, "train_frequency": 16, "gradient_steps": 8, "target_update": 600,
                "exploration_fraction": 0.2},
    },
    "acrobot": {
        "algos": ("dqn",),
        "train": {"gamma": 0.99, "epsilon": 1.0, "epsilon_min": 0.1, "steps": 100_000, "episodes": 100_000,
                  "eval_every": 10_000},
        "dqn": {"hidden": (256, 256), "learning_rate": 6.3e-4, "batch_size": 128, "buffer_size": 50_000,
                "learning_starts": 0, "train_frequency": 4, "gradient_steps": 4, "target_update": 250,
                "exploration_fraction": 0.12},
    },
    # rl-baselines3-zoo's hyperparams/dqn.yml for LunarLander-v2 (lr 6.3e-4, batch 128, buffer 50k,
    # learning_starts 0, gamma 0.99, target every 250, train_freq 4 with gradient_steps -1 (= 4),
    # exploration 1 -> 0.1 over 12%, 256-256, 1e5 steps), with double targets and 3-step returns,
    # which the CartPole preset found decisive; greedy evaluations every 10,000 steps keep each
    # seed's best parameters. Measured on this 2-core CPU (5 seeds in one run, loaded by other
    # jobs, 31 min): all 5 solved, fresh 100-episode greedy means 236, 210, 239, 234, 240, first
    # solved at 70k-100k steps (docs/_support/saved/lunarlander-dqn-*; not tuned further).
    "lunarlander": {
        "algos": ("dqn",),
        "train": {"gamma": 0.99, "epsilon": 1.0, "epsilon_min": 0.1, "steps": 100_000, "episodes": 100_000,
                  "eval_every": 10_000},
        "dqn": {"hidden": (256, 256), "learning_rate": 6.3e-4, "batch_size": 128, "buffer_size": 50_000,
                "learning_starts": 0, "train_frequency": 4, "gradient_steps": 4, "target_update": 250,
                "exploration_fraction": 0.12, "double": True, "n_step": 3},
    },
}

# -- MinAtar (issue 20) ----------------------------------------------------------------------------
# The games of qlearn.envs.minatar.registration (named here, since that module imports JAX).
MINATAR_GAMES = ("Asterix", "Breakout", "Freeway", "Seaquest", "SpaceInvaders")
# The MinAtar paper's DQN (Young & Tian 2019: its CNN, batch 32, replay 100k, target every 1,000
# steps, gamma 0.99, epsilon 1 -> 0.1 over 100k frames, one RMSprop 2.5e-4 step per frame, 5M
# frames) scaled to a CPU: one Adam 1e-3 step every 4 frames, double targets, epsilon 1 -> 0.05
# over the first 15k of 150k frames. Measured on Breakout only (the 2-core CPU, one seed: greedy
# 6.8 after 100k frames, random play 0.41, in 162 s of `train`; benchmarks/minatar_breakout.py);
# the other games get the same settings, a start rather than a tuned result: on Asterix they gave a
# greedy 0.60 against random play's 0.49 (one seed, 150k frames, 298 s), barely better than random.
_MINATAR = {
    "algos": ("dqn",),
    "train": {"gamma": 0.99, "epsilon": 1.0, "epsilon_min": 0.05, "steps": 150_000, "episodes": 1_000_000,
              "eval_every": 15_000, "solve_episodes": 50},
    "dqn": {"hidden": (128,), "learning_rate": 1e-3, "batch_size": 32, "buffer_size": 100_000,
            "learning_starts": 5000, "train_frequency": 4, "gradient_steps": 1, "target_update": 1000,
            "exploration_fraction": 0.1, "double": True},
}
MINATAR_PRESETS = {f"minatar-{game.lower()}": _MINATAR for game in MINATAR_GAMES}
PRESETS.update(MINATAR_PRESETS)

# -- PQN and distributional DQNs (issue 21) --------------------------------------------------------
# PQN starts from purejaxql's CartPole settings (config/alg/pqn_cartpole.yaml: 32 envs x 64 steps,
# 4 epochs of 16 minibatches, LayerNorm MLP, reward x0.1, gamma 0.99, lambda 0.95, RAdam 1e-4
# decayed to 0 over 500k steps, epsilon 1 -> 0.2 over 20%) and differs where a 2-core CPU and an
# early stop at "solved" favour a smaller, faster learner: Adam without decay (qlearn's
# optimisers), epsilon 1 -> 0.05 over 10% of 200k steps, lambda 0.9, and for CartPole a 64-64
# network (a quarter of the compute of 128-128 per gradient step) on 8 envs x 64 steps in 4
# minibatches of 128 (the same gradient steps per env step as purejaxql's 32 x 64 in 16, on
# fresher data). Searched on this 2-core CPU, 5 seeds per root seed, greedy evaluations every
# 8,192 steps (the step at which the last of the 5 seeds was solved): 128-128 on 32 x 64 with
# 1e-3, the previous preset: 98k (root seed 0); 64-64 on 32 x 64 with 2e-3: 57k; on 16 x 32 in 4:
# 25k-57k (root seeds 0-3); on 8 x 64 in 4 with 2e-3: 16k, 49k, 25k, 41k (root seeds 0-3), with
# 1e-3: 82k on root seed 1; lambda 0.65 left seeds unsolved at 200k.
_PQN_TRAIN = {"gamma": 0.99, "epsilon": 1.0, "epsilon_min": 0.05, "steps": 200_000, "episodes": 200_000,
              "eval_every": 16_384}
_PQN = {"hidden": (128, 128), "learning_rate": 1e-3, "num_envs": 32, "train_frequency": 64, "epochs": 4,
        "minibatches": 16, "td_lambda": 0.9, "reward_scale": 0.1, "exploration_fraction": 0.1}
_PQN_CARTPOLE = {**_PQN, "hidden": (64, 64), "learning_rate": 2e-3, "num_envs": 8, "minibatches": 4}
PQN_PRESETS: dict[str, dict[str, Any]] = {
    "pqn-cartpole": {"algos": ("pqn",), "train": {**_PQN_TRAIN, "eval_every": 8192}, "dqn": _PQN_CARTPOLE},
    "pqn-acrobot": {"algos": ("pqn",), "train": {**_PQN_TRAIN, "steps": 300_000, "episodes": 300_000},
                    "dqn": _PQN},
    "pqn-mountaincar": {"algos": ("pqn",), "train": {**_PQN_TRAIN, "gamma": 0.99, "steps": 500_000,
                                                      "episodes": 500_000, "eval_every": 32_768},
                        "dqn": {**_PQN, "td_lambda": 0.95, "exploration_fraction": 0.3}},
    # The DQN preset's budget, network, double targets and 3-step returns, with C51's head: 51
    # atoms on [0, 100] (CartPole's discounted returns at gamma 0.99 stay below 1 / (1 - gamma)).
    "c51-cartpole": {"algos": ("dqn",), "train": PRESETS["cartpole"]["train"],
                     "dqn": {**PRESETS["cartpole"]["dqn"], "distributional": "c51", "atoms": 51, "v_min": 0.0,
                             "v_max": 100.0}},
    # ... and QR-DQN's 50 quantiles, without double targets (QR-DQN defines none).
    "qr-cartpole": {"algos": ("dqn",), "train": PRESETS["cartpole"]["train"],
                    "dqn": {**PRESETS["cartpole"]["dqn"], "double": False, "distributional": "qr", "atoms": 50}},
}
PRESETS.update(PQN_PRESETS)
# TD3's and SAC's presets (a module of their own: qlearn.continuous_presets).
PRESETS.update(CONTINUOUS_PRESETS)

# -- Atari (issue 20) ------------------------------------------------------------------------------
# The Nature DQN's recipe as rl-baselines3-zoo's hyperparams/dqn.yml gives it for atari (Mnih et al.
# 2015: the same buffer scale, rate, batch, target period and exploration): buffer 100k, Adam 1e-4,
# batch 32, learning from 100k steps, target copied every 1,000, a gradient step every 4 env steps,
# epsilon 1 -> 0.01 over 10% of the budget, on 10M frames (2.5M agent steps of 4 frames each;
# the zoo's 1e7 counts agent steps). The network is the Nature CNN (picked for the stacked
# frames); the preprocessing is `qlearn.envs.atari`'s. Evaluations are few and short: each greedy
# Atari episode is thousands of steps. A GPU job (see the chapter-8 tutorial).
PRESETS["atari"] = {
    "algos": ("dqn",),
    "train": {"gamma": 0.99, "epsilon": 1.0, "epsilon_min": 0.01, "steps": 2_500_000, "episodes": 100_000,
              "eval_every": 250_000, "solve_episodes": 10, "eval_episodes": 30},
    "dqn": {"buffer_size": 100_000, "learning_rate": 1e-4, "batch_size": 32, "learning_starts": 100_000,
            "target_update": 1000, "train_frequency": 4, "gradient_steps": 1, "exploration_fraction": 0.1,
            "max_grad_norm": 10.0, "loss": "huber", "double": False, "n_step": 1},
}

# The preset `--algo dqn` uses on an env when no DQN option is given.
DEFAULT_PRESETS = {"CartPole-v1": "cartpole", "MountainCar-v0": "mountaincar", "Acrobot-v1": "acrobot",
                   "LunarLander-v3": "lunarlander",
                   **{f"MinAtar/{game}-v1": f"minatar-{game.lower()}" for game in MINATAR_GAMES}}
# ... and `--algo pqn`.
DEFAULT_PQN_PRESETS = {"CartPole-v1": "pqn-cartpole", "MountainCar-v0": "pqn-mountaincar",
                       "Acrobot-v1": "pqn-acrobot"}


def preset_names() -> tuple[str, ...]:
    return tuple(PRESETS)


def preset_algos(name: str) -> tuple[str, ...]:
    """The algos preset `name` is for."""
    return _preset(name)["algos"]


def _preset(name: str) -> dict[str, Any]:
    if name not in PRESETS:
        raise QlearnError(f"Unknown preset {name!r}; choose one of {', '.join(PRESETS)}.")
    return PRESETS[name]


def apply_preset(config, name: str, explicit: set[str] = frozenset()):
    """`config` with preset `name`'s fields, except the fields named in `explicit` (the user's).

    Args:
        config: a `TrainConfig` whose algo is one the preset is for (else a QlearnError).
        name: a key of PRESETS.
        explicit: TrainConfig or DQNConfig field names the user set, which the preset leaves alone.
    """
    preset = _preset(name)
    if config.algo not in preset["algos"]:
        raise QlearnError(f"Preset {name!r} is for {' / '.join(preset['algos'])}, not {config.algo}; "
                          f"use --algo {preset['algos'][0]} with it, or another preset.")
    train_fields = {k: v for k, v in preset["train"].items() if k not in explicit}
    if "dqn" not in preset:
        return dataclasses.replace(config, **train_fields, preset=name)
    dqn_fields = {k: v for k, v in preset["dqn"].items() if k not in explicit}
    dqn = dataclasses.replace(config.dqn_config(), **dqn_fields)
    config = dataclasses.replace(config, **train_fields, dqn=dqn, preset=name)
    continuous = {k: v for k, v in preset.get("continuous", {}).items() if k not in explicit}
    if continuous:  # TD3's and SAC's own settings
        config = dataclasses.replace(config, continuous=dataclasses.replace(config.continuous_config(), **continuous))
    return config


def default_preset(algo: str, env: str) -> str | None:
    """The preset `qlearn train ENV --algo ALGO` uses when no replay or network option is given
    (None: the algo's defaults)."""
    if algo == "dqn":
        from qlearn.extras import is_ale_id  # no JAX; gymnasium only when an id is asked about

        return DEFAULT_PRESETS.get(env) or ("atari" if is_ale_id(env) else None)
    if algo == "pqn":
        return DEFAULT_PQN_PRESETS.get(env)
    return DEFAULT_CONTINUOUS_PRESETS.get((algo, env))
