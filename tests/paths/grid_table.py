"""The axes of the path grid (`test_path_grid.py`) and the outcome every cell must have.

A later algo is one more entry of `qlearn.agents.algos.ALGOS` (read here, not copied) plus, if
it is of a new kind, one line in `kind_of_algo`; a later env family is one more `Family`.
"""

from __future__ import annotations

import dataclasses
import re

from qlearn.agents.algos import ALGOS, CONTINUOUS_ALGOS, DEEP_ALGOS, TABULAR_RULES

import path_envs

OPERATIONS = ("train", "evaluate", "resume", "act", "watch")


@dataclasses.dataclass(frozen=True)
class Family:
    """One kind of env a user may name.

    Attributes:
        env: the id. flags: the CLI wrapper flags; wrappers: the same as TrainConfig.wrappers.
        native: qlearn runs it natively (so a stopped run resumes); else through Gymnasium.
        observations: "discrete" (a Q-table fits) or "box" (it does not).
        actions: "discrete", "box-1d" (binnable by --discrete-actions) or "box-2d" (not binnable).
    """

    env: str
    flags: tuple[str, ...] = ()
    wrappers: tuple[dict, ...] = ()
    native: bool = True
    observations: str = "discrete"
    actions: str = "discrete"


FAMILIES = {
    "toy-text": Family("FrozenLake-v1"),
    "cartpole": Family("CartPole-v1", observations="box"),
    "cartpole-discretized": Family("CartPole-v1", ("--discretize", "3,3,4,4"),
                                   ({"kind": "discretize", "bins": [3, 3, 4, 4]},)),
    "pendulum-discrete-actions": Family("Pendulum-v1", ("--discrete-actions", "3"),
                                        ({"kind": "discrete_actions", "n": 3},), observations="box"),
    "host-discrete": Family(path_envs.CORRIDOR, native=False),
    "host-box": Family(path_envs.LINE, native=False, observations="box"),
    "host-discretized": Family(path_envs.LINE, ("--discretize", "4"), ({"kind": "discretize", "bins": 4},),
                               native=False),
    "blackjack-tuple": Family("Blackjack-v1", native=False),
    "box-actions": Family("MountainCarContinuous-v0", native=False, observations="box", actions="box-1d"),
    "box-actions-binned": Family("MountainCarContinuous-v0", ("--discrete-actions", "3"),
                                 ({"kind": "discrete_actions", "n": 3},), native=False, observations="box"),
    "box-actions-binned-discretized": Family(
        "MountainCarContinuous-v0", ("--discretize", "4", "--discrete-actions", "3"),
        ({"kind": "discretize", "bins": 4}, {"kind": "discrete_actions", "n": 3}), native=False),
    "box-actions-2d": Family(path_envs.REACH, native=False, observations="box", actions="box-2d"),
}

# What a refusal's one sentence must say, by reason.
NEEDS_BINNED_ACTIONS = r"continuous action space .* --discrete-actions N"
CANNOT_BIN_ACTIONS = r"2-dimensional continuous action space .* --algo td3 or --algo sac.*--discrete-actions bins only"
NEEDS_BOX_ACTIONS = r"has discrete actions and (td3|sac) acts in a continuous \(Box\) action space; use --algo dqn"
NEEDS_TABLE = r"continuous observation space .* needs a Q-table .* --discretize"
NO_HOST_RESUME = r"through Gymnasium, whose env state qlearn cannot checkpoint; only runs on native envs resume"


def kind_of_algo(algo: str) -> str:
    """"tabular" (a Q-table), "random", "continuous" (an actor-critic) or "deep" (a Q-network)."""
    if algo in TABULAR_RULES:
        return "tabular"
    if algo in CONTINUOUS_ALGOS:
        return "continuous"
    if algo in DEEP_ALGOS:
        return "deep"
    assert algo == "random", f"a new algo {algo!r}: say which kind it is here"
    return "random"


def training_outcome(algo: str, family: Family) -> str | None:
    """None: `algo` trains on `family`; else the pattern of the sentence it refuses with."""
    if kind_of_algo(algo) == "continuous":
        return None if family.actions.startswith("box") else NEEDS_BOX_ACTIONS
    if family.actions == "box-2d":
        return CANNOT_BIN_ACTIONS
    if family.actions == "box-1d":
        return NEEDS_BINNED_ACTIONS
    if kind_of_algo(algo) == "tabular" and family.observations == "box":
        return NEEDS_TABLE
    return None


def expected(algo: str, family: Family, operation: str) -> str | None:
    """None: the cell runs through; else the pattern of its one-sentence refusal."""
    refusal = training_outcome(algo, family)
    if refusal is None and operation == "resume" and not family.native:
        return NO_HOST_RESUME
    return refusal


def cells(operations=OPERATIONS) -> list[tuple[str, str, str]]:
    """(algo, family, operation) of every cell: training everywhere, the other operations where
    training trains (a refused training leaves no run: they would repeat its refusal)."""
    return [(algo, name, operation) for algo in ALGOS for name, family in FAMILIES.items()
            for operation in operations if operation == "train" or training_outcome(algo, family) is None]


def assert_one_sentence(message: str, pattern: str) -> None:
    """`message` is one sentence (one line, no traceback) that matches `pattern`."""
    text = message.strip()
    assert "Traceback" not in text and "\n" not in text, text
    assert re.search(pattern, text, re.DOTALL), (pattern, text)
