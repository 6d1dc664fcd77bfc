"""Offline estimators on synthetic logs whose true policy values are known exactly."""

from __future__ import annotations

import jax
import numpy as np
import pandas as pd
import pytest

from qlearn.bandits import offline
from qlearn.errors import QlearnError

import bandit_standins

# 4 user segments (uniform) x 3 ads: click probabilities, a skewed logging policy, a target policy.
CLICKS = np.array([[0.10, 0.30, 0.05], [0.20, 0.10, 0.40], [0.05, 0.05, 0.15], [0.50, 0.20, 0.10]])
LOGGING = np.array([[0.6, 0.2, 0.2], [0.2, 0.6, 0.2], [0.2, 0.2, 0.6], [0.6, 0.3, 0.1]])
TARGET = np.array([[0.1, 0.8, 0.1], [0.0, 0.2, 0.8], [0.3, 0.3, 0.4], [1.0, 0.0, 0.0]])
TRUE_VALUE = float((TARGET * CLICKS).sum(1).mean())


def synthetic_log(rng, rounds, logging=LOGGING, clicks=CLICKS) -> offline.Log:
    segments = rng.integers(0, len(clicks), rounds)
    cumulative = logging[segments].cumsum(1)
    actions = (cumulative < rng.random((rounds, 1))).sum(1).clip(0, clicks.shape[1] - 1)
    rewards = (rng.random(rounds) < clicks[segments, actions]).astype(float)
    contexts = np.concatenate([np.eye(len(clicks))[segments], np.ones((rounds, 1))], axis=1)
    return offline.Log(contexts=contexts, actions=actions, rewards=rewards,
                       propensities=logging[segments, actions], n_actions=clicks.shape[1])


def target_policy(contexts):
    return TARGET[np.argmax(contexts[:, :4], 1)]


def test_ips_is_unbiased_over_many_logs():
    rng = np.random.default_rng(0)
    values = {name: [] for name in ("ips", "snips")}
    for i in range(300):
        result = offline.estimate(synthetic_log(rng, 400), target_policy, jax.random.key(i), estimators=("ips", "snips"))
        for name in values:
            values[name].append(result[name].value)
    ips = np.array(values["ips"])
    assert abs(ips.mean() - TRUE_VALUE) < 3 * ips.std(ddof=1) / np.sqrt(ips.size)
    assert abs(np.mean(values["snips"]) - TRUE_VALUE) < 0.01  # SNIPS: biased, by O(1/n)


def test_normal_ci_covers_the_truth_about_95_percent():
    rng = np.random.default_rng(1)
    covered = [offline.estimate(synthetic_log(rng, 400), target_policy, jax.random.key(i), estimators=("ips",))["ips"]
               for i in range(200)]
    rate = np.mean([low <= TRUE_VALUE <= high for low, high in (e.ci for e in covered)])
    assert 0.88 < rate <= 1.0


def test_replay_on_a_uniform_log_recovers_a_fixed_policy():
    uniform = np.full_like(LOGGING, 1 / 3)
    log = synthetic_log(np.random.default_rng(2), 30_000, logging=uniform)
    replay = offline.estimate(log, target_policy, jax.random.key(0), estimators=("replay",))["replay"]
    assert abs(replay.rounds_used - 10_000) < 400
    assert abs(replay.value - TRUE_VALUE) < 3 * replay.std_error
    assert replay.ci[0] < TRUE_VALUE < replay.ci[1]


def test_dr_variance_no_worse_than_ips_when_the_model_is_right():
    rng = np.random.default_rng(3)
    ips, dr = [], []
    for i in range(150):
        result = offline.estimate(synthetic_log(rng, 400), target_policy, jax.random.key(i), estimators=("ips", "dr"),
                                  model="ridge")
        ips.append(result["ips"].value)
        dr.append(result["dr"].value)
    assert np.var(dr) <= np.var(ips)
    assert abs(np.mean(dr) - TRUE_VALUE) < 3 * np.std(dr) / np.sqrt(len(dr))


def test_mean_reward_model_is_right_without_context():
    flat = np.tile([[0.1, 0.4, 0.2]], (4, 1))
    log = synthetic_log(np.random.default_rng(4), 20_000, clicks=flat)
    predictions = offline.reward_model(log, "mean")
    np.testing.assert_allclose(predictions.mean(0), [0.1, 0.4, 0.2], atol=0.02)


def test_a_learning_policy_learns_along_the_replayed_rounds():
    rates = np.tile([[0.05, 0.5, 0.1]], (4, 1))
    log = synthetic_log(np.random.default_rng(5), 6_000, logging=np.full_like(LOGGING, 1 / 3), clicks=rates)
    policies = {"greedy-ish": offline.from_strategy(bandit_standins.epsilon_greedy(0.1)),
                "linucb": offline.from_contextual(bandit_standins.linucb(0.5))}
    result = offline.evaluate(log, policies, jax.random.key(0))
    assert result["uniform_log"] and result["rounds"] == 6_000
    logged = result["logged"].value
    assert logged == pytest.approx(log.rewards.mean())
    for name in policies:
        replay = result["policies"][name]["replay"]
        assert replay.value > logged + 0.1, name  # learned to show the 0.5 ad most of the time
        assert result["policies"][name]["ips"].value > logged + 0.1, name


def test_dataframe_log_with_text_features():
    rng = np.random.default_rng(6)
    log = synthetic_log(rng, 200)
    frame = pd.DataFrame({"segment": np.array(list("abcd"))[np.argmax(log.contexts[:, :4], 1)], "action": log.actions,
                          "propensity": log.propensities, "click": log.rewards})
    validated = offline.validate_log(frame)
    assert validated.contexts.shape[1] == 5 and validated.feature_names[-1] == "bias"
    assert validated.n_actions == 3


def good_frame():
    return pd.DataFrame({"x": [0.1, 0.2], "action": [0, 1], "propensity": [0.5, 0.5], "reward": [1, 0]})


@pytest.mark.parametrize("change, phrase", [
    (lambda f: f.drop(columns="propensity"), "no 'propensity' column"),
    (lambda f: f.drop(columns="reward"), "no 'reward' column"),
    (lambda f: f.drop(columns="action"), "no 'action' column"),
    (lambda f: f.assign(propensity=[0.0, 0.5]), "Propensities must lie in \\(0, 1\\], but row 0 has 0"),
    (lambda f: f.assign(propensity=[0.5, 1.5]), "row 1 has 1.5"),
    (lambda f: f.iloc[:0], "empty"),
    (lambda f: f.assign(action=[0.5, 1]), "whole numbers"),
    (lambda f: f.assign(reward=[np.nan, 1]), "row 0"),
])
def test_bad_logs(change, phrase):
    with pytest.raises(QlearnError, match=phrase):
        offline.validate_log(change(good_frame()))


def test_bad_policy_and_estimator():
    with pytest.raises(QlearnError, match="shape"):
        offline.estimate(good_frame(), lambda contexts: np.ones((2, 5)) / 5)
    with pytest.raises(QlearnError, match="sum to 1"):
        offline.estimate(good_frame(), lambda contexts: np.ones((2, 2)))
    with pytest.raises(QlearnError, match="estimator"):
        offline.estimate(good_frame(), offline.uniform(2), estimators=("magic",))
    with pytest.raises(QlearnError, match="only 2 ads"):
        offline.validate_log(good_frame().assign(action=[0, 2]), n_actions=2)


def test_probabilities_cached_between_updates_equal_fresh_ones():
    """A state-only policy's probabilities are reused until it learns; for an exact policy
    (epsilon-greedy) that must change nothing, and Thompson's must only change after updates."""
    import dataclasses

    from qlearn.bandits import strategies

    log = synthetic_log(np.random.default_rng(2), 800, logging=np.full_like(LOGGING, 1 / 3))
    fresh = offline.from_strategy(strategies.epsilon_greedy(0.1))  # constant epsilon: probs use the state only
    assert fresh.probs_vary_each_round and not offline.from_strategy(strategies.thompson()).probs_vary_each_round
    cached = dataclasses.replace(fresh, probs_vary_each_round=False)
    a, b = offline.run_policy(log, cached, jax.random.key(3)), offline.run_policy(log, fresh, jax.random.key(3))
    np.testing.assert_array_equal(a.probs, b.probs)
    np.testing.assert_array_equal(a.kept, b.kept)
    thompson = offline.run_policy(log, offline.from_strategy(strategies.thompson()), jax.random.key(4))
    changed = np.any(thompson.probs[1:] != thompson.probs[:-1], axis=1)
    kept = thompson.kept[:-1]
    assert not np.any(changed & ~kept)  # probabilities are recomputed only after a kept round
    # ... and then differ: 1,000 fresh posterior draws can repeat the old counts only by chance
    assert changed[kept].mean() > 0.95
