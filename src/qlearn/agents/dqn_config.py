"""The DQN's static choices and sizes (`DQNConfig`), importable without JAX.

`qlearn.agents.dqn` builds the agent from it; the CLI builds its options from these fields and
their `Attributes:` lines, so `qlearn --help` needs no JAX.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any

from qlearn.errors import QlearnError

LOSSES = ("huber", "mse", "sum-squares")
# Distributional DQNs: C51's categorical distribution on fixed atoms, QR-DQN's quantiles.
DISTRIBUTIONAL = ("c51", "qr")
# What QR-DQN (Dabney et al. 2018) does not define, each with its one sentence; C51 composes with
# double, dueling, n-step and PER as Rainbow (Hessel et al. 2018) defines them.
NOT_FOR_QR = {
    "double": "QR-DQN defines no double target",
    "dueling": "QR-DQN defines no dueling head",
    "prioritized": "QR-DQN defines no replay priority",
}
OPTIMIZERS = ("adam", "sgd")
# The DQNConfig fields a grid sweeps as array axes: the learning rate, tau, target_update and
# n_step live in each lane's state (`qlearn.agents.dqn.DQNNumbers`), exploration_fraction in its
# epsilon schedule, so lanes that differ only in them share one compiled program. Every other
# field shapes the program (layer sizes, buffer, batch, optimiser, ...): a grid over it is one
# program per value (`structural_grid`).
NUMERIC_FIELDS = ("learning_rate", "target_update", "tau", "exploration_fraction", "n_step")


@dataclasses.dataclass(frozen=True)
class DQNConfig:
    """The static choices and sizes of a DQN (saved in run.json under "dqn").

    Attributes:
        hidden: units of each hidden layer of the built-in MLP.
        dueling: a dueling head (value + advantage streams).
        linear: a single bias-free linear layer instead of the MLP (the book's chapter 5 Q-network).
        learning_rate: the optimiser's step size (> 0).
        optimizer: "adam" or "sgd".
        max_grad_norm: clip gradients to this global norm; None: no clipping.
        loss: "huber" (smooth L1, delta 1), "mse" (half the mean squared TD error) or
            "sum-squares" (the sum of squared TD errors, no 1/2: the book's chapter 5 loss).
        replay: learn from a replay buffer; False learns from the latest transitions only.
        buffer_size: transitions the replay buffer holds (all envs together).
        batch_size: transitions per gradient step (with replay).
        learning_starts: env steps before the first gradient step.
        train_frequency: env steps of each env between rounds of gradient steps.
        gradient_steps: gradient steps per round.
        target_update: env steps between target network updates; 0 means no target network
            (bootstrap from the online network itself).
        tau: target update weight: 1 copies the online network, < 1 is Polyak averaging
            target <- tau * online + (1 - tau) * target.
        double: double DQN targets (the online network picks a', the target network values it).
        n_step: steps summed before bootstrapping (1 is plain one-step Q-learning).
        prioritized: prioritized replay (proportional).
        per_alpha: how strongly priorities shape sampling (0 is uniform).
        per_beta: the importance-weight exponent at the start; it rises linearly to 1 by the end
            of the step budget.
        num_envs: parallel envs per lane, stepped together.
        exploration_fraction: share of the step budget over which epsilon falls linearly from
            `epsilon` to `epsilon_min` (with an episode budget, `epsilon_decay` per episode applies).
        target_scale: multiplies the whole TD target of a step that did not terminate,
            target_scale * (r + gamma * max Q(s')); 1 is DQN's own target. The book's chapter 6
            code scales by its alpha (0.1), a quirk the `book-ch6` presets reproduce (one-step
            targets only).
        terminal_reward: the reward the agent learns from on a step that terminates (the env's
            own reward still counts in the episode's return); None: the env's. The book's chapter
            6 learns -1 where the pole falls (`reward = reward if not done else -reward`).
        distributional: None (expected values), "c51" (a categorical distribution on `atoms`
            fixed atoms in [v_min, v_max], cross-entropy to the projected Bellman target) or "qr"
            (QR-DQN: `atoms` quantiles, the quantile Huber loss with kappa 1).
        atoms: C51's atoms, or QR-DQN's quantiles (>= 2).
        v_min: the lowest of C51's atoms (the smallest return it can represent).
        v_max: the highest of C51's atoms.
    """

    hidden: tuple[int, ...] = (64, 64)
    dueling: bool = False
    linear: bool = False
    learning_rate: float = 1e-3
    optimizer: str = "adam"
    max_grad_norm: float | None = 10.0
    loss: str = "huber"
    replay: bool = True
    buffer_size: int = 50_000
    batch_size: int = 64
    learning_starts: int = 1000
    train_frequency: int = 4
    gradient_steps: int = 1
    target_update: int = 500
    tau: float = 1.0
    double: bool = False
    n_step: int = 1
    prioritized: bool = False
    per_alpha: float = 0.6
    per_beta: float = 0.4
    num_envs: int = 1
    exploration_fraction: float = 0.1
    target_scale: float = 1.0
    terminal_reward: float | None = None
    distributional: str | None = None
    atoms: int = 51
    v_min: float = -10.0
    v_max: float = 10.0

    def kept_transitions(self) -> int:
        """Transitions a lane keeps between learning rounds: the replay buffer's (0 without one)."""
        return self.buffer_size if self.replay else 0

    def learning_batch(self) -> int:
        """Transitions through the network in one gradient step."""
        return self.batch_size if self.replay else self.num_envs

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["hidden"] = list(self.hidden)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "DQNConfig":
        known = {f.name for f in dataclasses.fields(cls) if f.init}
        data = {k: v for k, v in data.items() if k in known}
        if "hidden" in data:
            data["hidden"] = tuple(data["hidden"])
        return cls(**data)


def q_network_config(learning_rate: float = 0.1) -> DQNConfig:
    """The book's chapter 5 Q-network shape: linear on one-hot states, no replay or target, plain
    SGD, on half the squared TD error, so that one step is chapter 4's tabular update with alpha =
    learning rate (the book's own loss, a sum of squares without the 1/2, is `--preset book-ch5`)."""
    return DQNConfig(linear=True, learning_rate=learning_rate, optimizer="sgd", max_grad_norm=None, loss="mse",
                     replay=False, learning_starts=0, train_frequency=1, gradient_steps=1, target_update=0)


def validate_dqn(config: DQNConfig) -> None:
    """Refuse impossible sizes and settings with one sentence each."""
    whole = {"buffer_size": 1, "batch_size": 1, "learning_starts": 0, "train_frequency": 1,
             "gradient_steps": 1, "target_update": 0, "n_step": 1, "num_envs": 1}
    for name, least in whole.items():
        value = getattr(config, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < least:
            raise QlearnError(f"{name} must be a whole number >= {least}, got {value!r}.")
    if not config.learning_rate > 0:
        raise QlearnError(f"learning_rate must be > 0, got {config.learning_rate!r}; e.g. 1e-3.")
    if config.max_grad_norm is not None and not config.max_grad_norm > 0:
        raise QlearnError(f"max_grad_norm must be > 0 (or None for no clipping), got {config.max_grad_norm!r}.")
    if config.loss not in LOSSES:
        raise QlearnError(f"Unknown loss {config.loss!r}; choose huber, mse or sum-squares.")
    if config.optimizer not in OPTIMIZERS:
        raise QlearnError(f"Unknown optimizer {config.optimizer!r}; choose adam or sgd.")
    if not 0.0 < config.target_scale <= 1.0:
        raise QlearnError(f"target_scale must be in (0, 1], got {config.target_scale!r}; 1 is DQN's own target.")
    if config.target_scale != 1.0 and config.n_step > 1:
        raise QlearnError(f"target_scale {config.target_scale!r} scales one-step targets (the book's chapter 6 "
                          f"update); use --n-step 1 with it, or target_scale 1.")
    if not 0.0 < config.tau <= 1.0:
        raise QlearnError(f"tau must be in (0, 1], got {config.tau!r}; 1 copies the online network.")
    if not 0.0 <= config.exploration_fraction <= 1.0:
        raise QlearnError(f"exploration_fraction must be in [0, 1], got {config.exploration_fraction!r}.")
    if not 0.0 <= config.per_alpha <= 1.0 or not 0.0 <= config.per_beta <= 1.0:
        raise QlearnError(f"per_alpha and per_beta must be in [0, 1], got {config.per_alpha!r} and {config.per_beta!r}.")
    validate_distributional(config)
    if config.replay:
        rows = config.buffer_size // config.num_envs
        if config.batch_size > config.buffer_size:
            raise QlearnError(f"batch_size {config.batch_size} is larger than buffer_size {config.buffer_size}; "
                              "a batch is drawn from the buffer, so make the buffer at least as large.")
        if rows <= config.n_step:
            raise QlearnError(f"buffer_size {config.buffer_size} over {config.num_envs} envs leaves {rows} rows, "
                              f"too few for {config.n_step}-step returns; make the buffer larger.")
    else:
        if config.prioritized:
            raise QlearnError("prioritized replay needs a replay buffer; drop --no-replay or --per.")
        if config.n_step > 1:
            raise QlearnError(f"{config.n_step}-step returns need a replay buffer; drop --no-replay or use --n-step 1.")


def validate_distributional(config: DQNConfig) -> None:
    """Refuse distributional settings the papers do not define, one sentence each."""
    kind = config.distributional
    if kind is None:
        return
    if kind not in DISTRIBUTIONAL:
        raise QlearnError(f"Unknown distributional {kind!r}; choose c51 or qr (or leave it out for expected values).")
    if isinstance(config.atoms, bool) or not isinstance(config.atoms, int) or config.atoms < 2:
        raise QlearnError(f"atoms must be a whole number >= 2, got {config.atoms!r}; C51 uses 51, QR-DQN 200.")
    if kind == "c51" and not config.v_min < config.v_max:
        raise QlearnError(f"v_min {config.v_min!r} must be below v_max {config.v_max!r}: C51's atoms span [v_min, v_max].")
    if config.loss != "huber":
        raise QlearnError(distributional_loss_refusal(kind))
    if config.linear:
        raise QlearnError(f"--linear does not apply to --distributional {kind}, which learns by {_learns_by(kind)} "
                          "through an MLP's distributional head; drop one.")
    if config.target_scale != 1.0:
        raise QlearnError(f"--target-scale does not apply to --distributional {kind}; drop it.")
    for name, why in (NOT_FOR_QR.items() if kind == "qr" else ()):
        if getattr(config, name):
            raise QlearnError(f"--{'per' if name == 'prioritized' else name} does not compose with --distributional qr: "
                              f"{why}; drop it, or use --distributional c51 (Rainbow defines it).")


def distributional_loss_refusal(kind: str) -> str:
    """The sentence for a --loss given to a distributional DQN, which has a loss of its own."""
    return f"--loss does not apply to --distributional {kind}, which learns by {_learns_by(kind)}; drop --loss."


def _learns_by(kind: str) -> str:
    return "the cross-entropy to the projected target" if kind == "c51" else "the quantile Huber loss (kappa 1)"


# -- grids over a DQNConfig ----------------------------------------------------------------------
def is_listed(name: str, value) -> bool:
    """Whether a DQNConfig field's value is a grid axis: a list or tuple of values; for `hidden`
    (itself a sequence of layer sizes) a list of such sequences."""
    if name == "hidden":
        return isinstance(value, (list, tuple)) and any(isinstance(v, (list, tuple)) for v in value)
    return isinstance(value, (list, tuple))


def structural_grid(config: DQNConfig) -> list[DQNConfig] | None:
    """One config per combination of the structural fields given as lists (the numeric fields'
    lists are kept: each config is one program's grid), or None when none is a list."""
    listed = [f.name for f in dataclasses.fields(config)
              if f.name not in NUMERIC_FIELDS and is_listed(f.name, getattr(config, f.name))]
    if not listed:
        return None
    for name in listed:
        if not getattr(config, name):
            raise QlearnError(f"{name} is an empty list; give at least one value.")
    combos = itertools.product(*(getattr(config, name) for name in listed))
    # A hidden grid may list a single layer as a bare number: [(32,), 64] is (32,) and (64,).
    as_field = lambda name, v: (tuple(v) if isinstance(v, (list, tuple)) else (v,)) if name == "hidden" else v  # noqa: E731
    return [dataclasses.replace(config, **{n: as_field(n, v) for n, v in zip(listed, combo)}) for combo in combos]


def point_config(config: DQNConfig, point: dict[str, Any]) -> DQNConfig:
    """The config of one grid point: the numeric fields as the point gives them (else as they are)."""
    return dataclasses.replace(config, **{name: point[name] for name in NUMERIC_FIELDS if name in point})
