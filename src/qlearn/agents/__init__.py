"""Agents as pure functions: `init`, `act`, `learn` (see `qlearn.agents.base`).

The agent classes load on first use (PEP 562), so `qlearn.agents.algos` and
`qlearn.agents.dqn_config` import without JAX.
"""

from __future__ import annotations

from qlearn._lazy import lazy_names

from qlearn.agents.algos import ALGOS, DEEP_ALGOS, TABULAR_RULES
from qlearn.errors import QlearnError

# name -> the module that defines it, imported when the name is first read.
_LAZY = {"Transition": "qlearn.agents.base", "RandomAgent": "qlearn.agents.random_agent",
         "TabularAgent": "qlearn.agents.tabular", "RULES": "qlearn.agents.tabular"}
__getattr__, __dir__ = lazy_names(__name__, _LAZY)


def _tabular(rule: str, hyper: dict):
    from qlearn.agents.tabular import TabularAgent

    return TabularAgent(rule=rule, **hyper)


def q_learning(**hyper):
    """Q-learning (Watkins): bootstrap from the best next action."""
    return _tabular("q-learning", hyper)


def sarsa(**hyper):
    """SARSA: bootstrap from the next action the agent actually takes (on-policy)."""
    return _tabular("sarsa", hyper)


def expected_sarsa(**hyper):
    """Expected SARSA: bootstrap from the policy's expectation over next actions."""
    return _tabular("expected-sarsa", hyper)


def double_q(**hyper):
    """Double Q-learning (van Hasselt 2010): two tables, one picks, the other values."""
    return _tabular("double-q", hyper)


def random():
    """The uniformly random baseline (`qlearn.agents.random_agent.RandomAgent`)."""
    from qlearn.agents.random_agent import RandomAgent

    return RandomAgent()


def make_agent(algo: str, **hyper):
    """The tabular agent named `algo` ("q-learning", "sarsa", "expected-sarsa", "double-q", "random").

    The deep agents need the env's spec and a `DQNConfig`, so they are built elsewhere: say so
    rather than call them unknown.
    """
    if algo == "random":
        return random()
    if algo in DEEP_ALGOS:
        raise QlearnError(f"{algo} is a deep agent, which make_agent does not build (it needs the env's spec); "
                          f"train it with qlearn.train(algo={algo!r}) or build "
                          "qlearn.agents.dqn.DQNAgent(config=DQNConfig(), spec=env.spec).")
    if algo not in TABULAR_RULES:
        raise QlearnError(f"Unknown algo {algo!r}; choose one of {', '.join(ALGOS)}.")
    return _tabular(algo, hyper)


__all__ = ["ALGOS", "DEEP_ALGOS", "RULES", "RandomAgent", "TABULAR_RULES", "TabularAgent", "Transition",
           "double_q", "expected_sarsa", "make_agent", "q_learning", "random", "sarsa"]
