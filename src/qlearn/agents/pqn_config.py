"""PQN's static choices and sizes (`PQNConfig`), importable without JAX.

PQN (Gallici et al. 2024, "Simplifying Deep Temporal Difference Learning") is a DQN without a
replay buffer or a target network: many parallel envs roll out `train_frequency` steps each, the
rollout's lambda-returns are its targets, and `epochs` passes of `minibatches` gradient steps each
fit a LayerNorm network to them. `PQNConfig` is a `DQNConfig` whose fields keep their meaning
(`train_frequency` env steps of each env between learning rounds is the rollout's length), with
PQN's defaults and its four numbers of its own; the DQN fields PQN has no use for (the replay
buffer, the target network, double and n-step targets, PER, dueling) are refused when set.
"""

from __future__ import annotations

import dataclasses

from qlearn.agents.dqn_config import DQNConfig, distributional_loss_refusal
from qlearn.errors import QlearnError

# The DQNConfig fields PQN has no use for, each with why (the one sentence a setting of it gets).
NOT_FOR_PQN = {
    "replay": "pqn learns from its latest rollout, without a replay buffer",
    "buffer_size": "pqn keeps no replay buffer",
    "batch_size": "pqn's minibatch is the rollout over --minibatches",
    "learning_starts": "pqn learns after every rollout",
    "gradient_steps": "pqn takes --epochs x --minibatches gradient steps per rollout",
    "target_update": "pqn has no target network",
    "tau": "pqn has no target network",
    "double": "pqn has no target network to decouple",
    "n_step": "pqn's lambda-returns already look many steps ahead (--td-lambda)",
    "prioritized": "pqn keeps no replay buffer to prioritise",
    "per_alpha": "pqn keeps no replay buffer to prioritise",
    "per_beta": "pqn keeps no replay buffer to prioritise",
    "dueling": "pqn's network is a LayerNorm MLP",
    "linear": "pqn's network is a LayerNorm MLP",
    "target_scale": "pqn's targets are lambda-returns",
    "terminal_reward": "pqn learns the env's own rewards (scaled by --reward-scale)",
    "distributional": "pqn learns expected values",
}


@dataclasses.dataclass(frozen=True)
class PQNConfig(DQNConfig):
    """PQN's parts and sizes (saved in run.json under "dqn"; see the module docstring).

    Attributes:
        hidden: units of each hidden layer (Dense, LayerNorm, ReLU).
        learning_rate: Adam's step size (> 0).
        max_grad_norm: clip gradients to this global norm; None: no clipping.
        loss: "mse" (half the mean squared error to the lambda-return, PQN's), "huber" or "sum-squares".
        train_frequency: env steps of each env in one rollout (purejaxql's NUM_STEPS).
        num_envs: parallel envs per lane, stepped together (purejaxql's NUM_ENVS).
        exploration_fraction: share of the step budget over which epsilon falls linearly.
        td_lambda: the lambda of the lambda-returns in [0, 1]: 0 is one-step Q-learning, 1 the
            Monte-Carlo return (bootstrapped where the rollout ends).
        epochs: passes over the rollout per learning round.
        minibatches: minibatches per pass; each is train_frequency * num_envs / minibatches
            transitions (they must divide evenly).
        layer_norm: LayerNorm after each hidden Dense layer (what lets PQN drop the target network).
        reward_scale: rewards are multiplied by this before they enter the targets (the episode
            returns reported stay the env's).
    """

    hidden: tuple[int, ...] = (128, 128)
    learning_rate: float = 3e-4
    loss: str = "mse"
    replay: bool = False
    learning_starts: int = 0
    train_frequency: int = 64
    target_update: int = 0
    num_envs: int = 32
    exploration_fraction: float = 0.2
    # gradient_steps is derived (epochs x minibatches), not an argument: see __post_init__.
    gradient_steps: int = dataclasses.field(default=1, init=False)
    td_lambda: float = 0.65
    epochs: int = 4
    minibatches: int = 16
    layer_norm: bool = True
    reward_scale: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "gradient_steps", self.epochs * self.minibatches
                           if isinstance(self.epochs, int) and isinstance(self.minibatches, int) else 1)

    def kept_transitions(self) -> int:
        """Transitions a lane keeps between learning rounds: its whole rollout."""
        return self.train_frequency * self.num_envs

    def learning_batch(self) -> int:
        """The largest batch through the network when learning: the whole rollout's next states."""
        return self.train_frequency * self.num_envs

    @property
    def minibatch_size(self) -> int:
        """Transitions per gradient step."""
        return self.train_frequency * self.num_envs // self.minibatches


def validate_pqn(config: PQNConfig) -> None:
    """Refuse PQN's impossible sizes, and the DQN fields it has no use for, one sentence each."""
    for name in ("epochs", "minibatches"):
        value = getattr(config, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise QlearnError(f"{name} must be a whole number >= 1, got {value!r}.")
    if not 0.0 <= config.td_lambda <= 1.0:
        raise QlearnError(f"td_lambda must be in [0, 1], got {config.td_lambda!r}; PQN's CartPole uses 0.65-0.95.")
    if not config.reward_scale > 0:
        raise QlearnError(f"reward_scale must be > 0, got {config.reward_scale!r}; 1 learns the env's rewards.")
    rollout = config.train_frequency * config.num_envs
    if rollout % config.minibatches:
        raise QlearnError(f"--minibatches {config.minibatches} does not divide the rollout of {rollout:,} transitions "
                          f"(--train-frequency {config.train_frequency} x --num-envs {config.num_envs}); "
                          "pick a divisor of it.")
    defaults = PQNConfig()
    for name, why in NOT_FOR_PQN.items():
        # gradient_steps is derived from epochs x minibatches (__post_init__), never set by a user.
        if name != "gradient_steps" and getattr(config, name) != getattr(defaults, name):
            raise QlearnError(refusal(name, why))


def refusal(name: str, why: str) -> str:
    """The sentence that refuses a DQN option pqn has no use for."""
    return f"--{name.replace('_', '-')} does not apply to --algo pqn: {why}; drop it, or use --algo dqn."


def check_given(algo: str, given) -> None:
    """Refuse, in one sentence, a deep option the user gave (even at its default) that `algo` has
    no use for: PQN's own options without pqn, the DQN options pqn does not use, and --loss with
    a distributional DQN (which has a loss of its own)."""
    dqn_names = {f.name for f in dataclasses.fields(DQNConfig)}
    for name in given:
        if algo == "pqn" and name in NOT_FOR_PQN:
            raise QlearnError(refusal(name, NOT_FOR_PQN[name]))
    pqn_only = sorted(name for name in given if name not in dqn_names)
    if algo != "pqn" and pqn_only:
        flags = ", ".join("--" + name.replace("_", "-") for name in pqn_only)
        raise QlearnError(f"{flags} apply to --algo pqn only; add --algo pqn, or drop them.")
    kind = given.get("distributional")
    if kind is not None and "loss" in given:
        raise QlearnError(distributional_loss_refusal(kind))
