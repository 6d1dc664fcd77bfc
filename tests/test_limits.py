"""Memory limits: sizes that cannot fit are refused up front, within a second, in one sentence
saying how much they would take and which limit applies; counts and numbers that are NaN,
infinite or overflowing are refused where the library receives them."""

from __future__ import annotations

import math
import time

import numpy as np
import pandas as pd
import pytest

from qlearn import limits
from qlearn.errors import QlearnError


@pytest.fixture(autouse=True)
def four_gib(monkeypatch):
    monkeypatch.setenv(limits.ENV_VAR, "4G")


def refused_quickly(function, *args, **kwargs) -> str:
    """The QlearnError sentence of function(*args), which must come within a second."""
    started = time.perf_counter()
    with pytest.raises(QlearnError) as caught:
        function(*args, **kwargs)
    assert time.perf_counter() - started < 1.0, f"took {time.perf_counter() - started:.2f} s"
    message = str(caught.value)
    assert "\n" not in message and message.endswith("."), message
    return message


# -- the limit ------------------------------------------------------------------------------------
@pytest.mark.parametrize("text, expected", [("1000", 1000), ("512M", 512 * 1024**2), ("1.5G", int(1.5 * 1024**3)),
                                            ("2 GiB", 2 * 1024**3), ("3k", 3072), ("1T", 1024**4)])
def test_parse_bytes(text, expected):
    assert limits.parse_bytes(text) == expected


@pytest.mark.parametrize("text", ["lots", "-5G", "0", "nan", "1X", ""])
def test_a_bad_limit_is_a_sentence(monkeypatch, text):
    monkeypatch.setenv(limits.ENV_VAR, text or " x")
    with pytest.raises(QlearnError, match="QLEARN_MAX_MEMORY"):
        limits.max_memory_bytes()


def test_the_default_is_a_fraction_of_the_machine(monkeypatch):
    monkeypatch.delenv(limits.ENV_VAR)
    machine = limits.machine_memory_bytes()
    assert machine is not None and machine > 2**26
    assert limits.max_memory_bytes() == int(limits.DEFAULT_FRACTION * machine)
    with open("/proc/meminfo") as meminfo:  # the physical memory bounds it (a cgroup may lower it)
        total = int(next(line for line in meminfo if line.startswith("MemTotal:")).split()[1]) * 1024
    assert machine <= total * 1.01


def test_check_fits_says_size_limit_and_remedy():
    limits.check_fits(4 * 1024**3, "exactly the limit", "n/a")
    message = refused_quickly(limits.check_fits, 5 * 1024**3, "a table of 5 GiB", "make it smaller")
    assert message.startswith("A table of 5 GiB would take 5 GiB of memory, more than the limit of 4 GiB")
    assert "set by QLEARN_MAX_MEMORY" in message and "make it smaller" in message and "QLEARN_MAX_MEMORY=" in message
    refused_quickly(limits.check_fits, float("nan"), "an unknown size", "n/a")


def test_estimators_by_hand():
    # CartPole: 4 float32 observations twice, action, reward and priority (4 bytes), two flags.
    assert limits.transition_bytes(4) == 2 * 16 + 12 + 2
    assert limits.replay_buffer_bytes(1000, 4, lanes=3) == 1000 * 46 * 3
    assert limits.dense_parameters([4, 64, 64, 2]) == 4 * 64 + 64 + 64 * 64 + 64 + 64 * 2 + 2
    assert limits.network_bytes(100, lanes=2, copies=5) == 100 * 4 * 5 * 2
    assert limits.metrics_bytes(seeds=10, grid_points=4, episodes=1000, columns=6) == 10 * 4 * 1000 * 6 * 4
    assert limits.dense_table_bytes(1000, 10, copies=2) == 1000 * 10 * 8 * 2


def test_pytree_bytes_of_an_abstract_state_allocates_nothing():
    import jax
    import jax.numpy as jnp

    shapes = jax.eval_shape(lambda: {"a": jnp.zeros((10**6, 10**6)), "b": jnp.zeros(3, jnp.int8)})
    assert limits.pytree_bytes(shapes) == 4e12 + 3


# -- counts and numbers ---------------------------------------------------------------------------
@pytest.mark.parametrize("value", [10**30, float("nan"), float("inf"), 2.5, 0, -3, True, "10"])
def test_bad_counts(value):
    with pytest.raises(QlearnError, match="must be a whole number from 1 to 2,147,483,647"):
        limits.check_count(value, "horizon")


def test_good_counts():
    assert limits.check_count(np.int64(7), "runs") == 7 and limits.check_count(5.0, "runs") == 5


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_numbers(value):
    with pytest.raises(QlearnError, match="must be a finite number"):
        limits.check_finite(value, "alpha")


# -- the refusals the issue lists -----------------------------------------------------------------
def test_a_billion_transition_replay_buffer_is_refused_in_the_agent():
    import qlearn
    from qlearn.agents.dqn import DQNAgent, DQNConfig

    spec = qlearn.make("CartPole-v1").spec
    message = refused_quickly(DQNAgent, DQNConfig(buffer_size=1_000_000_000), spec)
    assert "replay buffer of 1,000,000,000 transitions (42.8 GiB)" in message and "--buffer-size" in message
    DQNAgent(DQNConfig(), spec)  # the default fits


def test_enormous_layers_are_refused_before_building():
    import qlearn
    from qlearn.agents.dqn import DQNAgent, DQNConfig
    from qlearn.agents.memory import check_dqn_memory, network_parameters
    from qlearn.agents.networks import MLP

    spec = qlearn.make("CartPole-v1").spec
    assert network_parameters(MLP(n_actions=2, hidden=(64, 64), dueling=True), 4) == \
        4 * 64 + 64 + 64 * 64 + 64 + (64 + 1) + (64 * 2 + 2)
    message = refused_quickly(DQNAgent, DQNConfig(hidden=(100_000, 100_000)), spec)
    assert "network of 10,000,800,002 parameters" in message
    # What the loader of a network.json builds: a network given to the agent is checked too.
    refused_quickly(DQNAgent, DQNConfig(), spec, network=MLP(n_actions=2, hidden=(10**6, 10**6)))
    message = refused_quickly(check_dqn_memory, DQNConfig(buffer_size=2_000_000), spec, MLP(n_actions=2), lanes=100)
    assert "100 lanes" in message and "fewer seeds" in message


def test_an_action_id_near_a_billion_is_refused():
    from qlearn.bandits import offline

    frame = pd.DataFrame({"action": [0, 1, 999_999_999], "propensity": 0.5, "reward": [0, 1, 0]})
    message = refused_quickly(offline.validate_log, frame)
    assert "1,000,000,000 ads" in message and "renumber the ads densely" in message
    frame["action"] = [0, 1, 3e9]
    assert "beyond the largest ad index" in refused_quickly(offline.validate_log, frame)


def test_a_text_column_of_a_million_distinct_values_is_refused():
    from qlearn.bandits import offline

    rows = 1_000_000
    frame = pd.DataFrame({"user": [f"u{i}" for i in range(rows)], "action": np.arange(rows) % 3,
                          "propensity": 1 / 3, "reward": np.arange(rows) % 2})
    message = refused_quickly(offline.validate_log, frame)
    assert "'user' alone has 1,000,000 distinct values" in message and "--features" in message


def test_a_policy_state_that_cannot_fit_is_refused():
    import jax

    from qlearn.bandits import contextual, offline

    frame = pd.DataFrame({"x": np.arange(5.0), "action": [0, 1, 2, 3, 3000], "propensity": 0.5, "reward": 1})
    log = offline.validate_log(frame)
    log = offline.Log(np.ones((5, 2000)), log.actions, log.rewards, log.propensities, log.n_actions)
    # LinUCB keeps a [A, d, d] matrix: 3001 x 2000 x 2000 float32 = 48 GB
    message = refused_quickly(offline.run_policy, log, offline.from_contextual(contextual.linucb()), jax.random.key(0),
                              name="linucb")
    assert "the state of policy 'linucb'" in message.lower()


def test_arms_times_horizon_that_cannot_fit_is_refused():
    import jax

    from qlearn.bandits import simulate, strategies

    message = refused_quickly(simulate.bernoulli, [0.1, 0.2], strategies.thompson(), 2_000_000_000, 10,
                              jax.random.key(0))
    assert "10 runs x 2,000,000,000 steps x 2 arms" in message and "--horizon" in message
    message = refused_quickly(simulate.bernoulli, [0.1] * 1000, strategies.ucb1(), 10, 10_000_000, jax.random.key(0))
    assert "would take" in message
    # a sliding window's buffer is part of the strategy's state, found abstractly
    refused_quickly(simulate.bernoulli, [0.1, 0.2], strategies.sliding_window_ucb(10**8), 10, 1000, jax.random.key(0))


@pytest.mark.parametrize("horizon", [10**30, float("nan"), float("inf"), 2**31])
def test_an_overflowing_horizon_is_one_sentence(horizon):
    import jax

    from qlearn.bandits import abtest, simulate, strategies

    message = refused_quickly(simulate.bernoulli, [0.1, 0.2], strategies.ucb1(), horizon, 10, jax.random.key(0))
    assert "horizon" in message
    refused_quickly(abtest.simulate_ab_test, [0.1, 0.2], horizon, 10, jax.random.key(0))
    refused_quickly(abtest.versus, [0.1, 0.2], horizon, 10)


def test_an_ab_test_horizon_too_long_for_memory():
    import jax

    from qlearn.bandits import abtest

    message = refused_quickly(abtest.simulate_ab_test, [0.1, 0.2], 2_000_000_000, 10, jax.random.key(0))
    assert message.startswith("Simulating the A/B test (10 runs x 2,000,000,000 impressions)")


def test_limits_is_at_the_bottom_of_the_imports():
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(limits))
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    imported |= {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert {name for name in imported if name and name.startswith("qlearn")} == {"qlearn.errors"}
    assert math.isfinite(limits.max_memory_bytes())
