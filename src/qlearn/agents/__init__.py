"""Agents as pure functions: `init`, `act`, `learn` (see `qlearn.agents.base`)."""

from __future__ import annotations

from qlearn.agents.base import Transition
from qlearn.agents.random import RandomAgent
from qlearn.agents.tabular import RULES, TabularAgent
from qlearn.errors import QlearnError

DEEP_ALGOS = ("q-network", "dqn")
ALGOS = ("q-learning", "sarsa", "expected-sarsa", "double-q", "random", *DEEP_ALGOS)


def q_learning(**hyper) -> TabularAgent:
    """Q-learning (Watkins): bootstrap from the best next action."""
    return TabularAgent(rule="q-learning", **hyper)


def sarsa(**hyper) -> TabularAgent:
    """SARSA: bootstrap from the next action the agent actually takes (on-policy)."""
    return TabularAgent(rule="sarsa", **hyper)


def expected_sarsa(**hyper) -> TabularAgent:
    """Expected SARSA: bootstrap from the policy's expectation over next actions."""
    return TabularAgent(rule="expected-sarsa", **hyper)


def double_q(**hyper) -> TabularAgent:
    """Double Q-learning (van Hasselt 2010): two tables, one picks, the other values."""
    return TabularAgent(rule="double-q", **hyper)


def random() -> RandomAgent:
    """The uniformly random baseline."""
    return RandomAgent()


def make_agent(algo: str, **hyper):
    """The agent named `algo` ("q-learning", "sarsa", "expected-sarsa", "double-q", "random")."""
    if algo == "random":
        return RandomAgent()
    if algo not in RULES:
        raise QlearnError(f"Unknown algo {algo!r}; choose one of {', '.join(ALGOS)}.")
    return TabularAgent(rule=algo, **hyper)


__all__ = ["ALGOS", "DEEP_ALGOS", "RandomAgent", "TabularAgent", "Transition", "double_q", "expected_sarsa",
           "make_agent", "q_learning", "random", "sarsa"]
