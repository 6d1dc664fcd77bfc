"""The actor-critics' own choices (`ContinuousConfig`) and their replay defaults, importable without JAX.

TD3 and SAC share the DQN's replay and network settings (`DQNConfig`: hidden, learning_rate,
buffer_size, batch_size, learning_starts, train_frequency, gradient_steps, tau, num_envs, ...),
with defaults of their own (`replay_defaults`: Stable-Baselines3's); what only they have lives
here. The CLI builds its options from these fields and their `Attributes:` lines.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from qlearn.agents.dqn_config import DQNConfig
from qlearn.errors import QlearnError


@dataclasses.dataclass(frozen=True)
class ContinuousConfig:
    """TD3's and SAC's own settings (saved in run.json under "continuous").

    Attributes:
        action_noise: TD3's exploration: the std of the Gaussian noise added to the actor's
            action, in units of half the action range (the actor acts in [-1, 1]).
        policy_noise: TD3's target policy smoothing: the std of the noise on the target actor's
            action, in the same units.
        noise_clip: TD3: the smoothing noise is clipped to [-noise_clip, noise_clip].
        policy_delay: TD3: critic updates per actor update (and per target update).
        init_temperature: SAC's entropy temperature alpha at the start (> 0).
        learn_temperature: SAC: tune alpha towards `target_entropy` (False keeps it fixed).
        target_entropy: SAC's entropy target; None: -dim(A), the number of action dimensions.
    """

    action_noise: float = 0.1
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    policy_delay: int = 2
    init_temperature: float = 1.0
    learn_temperature: bool = True
    target_entropy: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "ContinuousConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in known})


# Stable-Baselines3's TD3 and SAC defaults, in the DQN's fields. The DQN-only parts are off.
_SHARED = dict(learning_rate=1e-3, max_grad_norm=None, loss="mse", buffer_size=1_000_000, batch_size=256,
               learning_starts=100, train_frequency=1, gradient_steps=1, target_update=1, tau=0.005,
               exploration_fraction=0.0)
REPLAY_DEFAULTS = {"td3": DQNConfig(hidden=(400, 300), **_SHARED),
                   "sac": DQNConfig(hidden=(256, 256), **{**_SHARED, "learning_rate": 3e-4})}
# DQNConfig fields the actor-critics do not read, and the value each must keep.
DQN_ONLY = {"dueling": False, "linear": False, "replay": True, "double": False, "n_step": 1, "prioritized": False,
            "target_scale": 1.0, "terminal_reward": None}


def replay_defaults(algo: str) -> DQNConfig:
    """The replay and network settings `algo` ("td3" or "sac") starts from."""
    return REPLAY_DEFAULTS[algo]


def validate_continuous(algo: str, replay: DQNConfig, config: ContinuousConfig) -> None:
    """Refuse, one sentence each, settings TD3 and SAC do not define."""
    for name, allowed in DQN_ONLY.items():
        if getattr(replay, name) != allowed:
            raise QlearnError(f"{name}={getattr(replay, name)!r} is a DQN setting that {algo} does not define; "
                              f"drop it (it must stay {allowed!r} for --algo {algo}).")
    if replay.optimizer != "adam":
        raise QlearnError(f"{algo} trains with Adam; got optimizer {replay.optimizer!r}.")
    for name in ("action_noise", "policy_noise", "noise_clip"):
        value = getattr(config, name)
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not value >= 0:
            raise QlearnError(f"{name} must be a number >= 0, got {value!r}; e.g. 0.1.")
    delay = config.policy_delay
    if not isinstance(delay, int) or isinstance(delay, bool) or delay < 1:
        raise QlearnError(f"policy_delay must be a whole number >= 1, got {delay!r}; TD3 uses 2.")
    if not isinstance(config.init_temperature, (int, float)) or not config.init_temperature > 0:
        raise QlearnError(f"init_temperature must be > 0, got {config.init_temperature!r}; e.g. 1.0.")
    if config.target_entropy is not None and not isinstance(config.target_entropy, (int, float)):
        raise QlearnError(f"target_entropy must be a number (or None for -dim(A)), got {config.target_entropy!r}.")
