"""Names that say what they are: make_agent and the deep agents, the random agent's module, one
check of click rates, envs that draw their own grid."""

from __future__ import annotations

import pytest

from qlearn import agents
from qlearn.errors import QlearnError


@pytest.mark.parametrize("algo", ["dqn", "q-network"])
def test_make_agent_does_not_call_a_deep_agent_unknown(algo):
    with pytest.raises(QlearnError) as raised:
        agents.make_agent(algo)
    message = str(raised.value)
    assert "Unknown" not in message and f"qlearn.train(algo={algo!r})" in message and "DQNAgent" in message


def test_make_agent_lists_the_algos_for_an_unknown_one():
    with pytest.raises(QlearnError, match="Unknown algo 'sarsa-lambda'; choose one of q-learning, .*dqn"):
        agents.make_agent("sarsa-lambda")


def test_the_random_function_no_longer_shadows_a_module():
    import importlib

    from qlearn.agents.random_agent import RandomAgent

    assert callable(agents.random) and isinstance(agents.random(), RandomAgent)
    assert agents.RandomAgent is RandomAgent
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("qlearn.agents.random")


@pytest.mark.parametrize("rates, phrase", [
    ([0.1], "at least two"), ([0.1, 1.5], "1.5 is outside \\[0, 1\\]"), (["a", 0.1], "are not numbers")])
def test_one_check_of_click_rates_for_bandits_and_ab_tests(rates, phrase):
    from qlearn.bandits import abtest, arms
    from qlearn.bandits.rates import check_rates

    assert arms.check_rates is check_rates and abtest.check_rates is check_rates
    with pytest.raises(QlearnError, match=phrase):
        check_rates(rates)


def test_envs_say_how_their_grid_is_drawn():
    from qlearn.analysis.plots import grid_layout
    from qlearn.envs import make

    lake = grid_layout(make("FrozenLake-v1"))
    assert lake["shape"] == (4, 4) and lake["start"] == 0 and lake["tiles"][3, 3] == "G"
    cliff = grid_layout(make("CliffWalking-v1"))
    assert cliff["shape"] == (4, 12) and cliff["tiles"][3, 5] == "C" and cliff["start"] == 36
    assert grid_layout(make("Taxi-v4"))["taxi"] is True
    assert grid_layout(make("CartPole-v1")) is None
