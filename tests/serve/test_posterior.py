"""The posterior decisions are drawn from: Thompson's Monte Carlo propensities are computed off the
answering thread (`Learner.refresh`), every logged propensity is the one of the posterior its draw
came from, and a decision on 1,000 arms costs one draw per arm."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from qlearn.serve.experiments import ExperimentConfig
from qlearn.serve.learner import Learner

PULLS = np.array([40, 40, 40, 40, 40])
CLICKS = np.array([8, 12, 16, 20, 24])  # posterior means about 0.2 to 0.6: arms 3 and 4 compete
PROBS_SAMPLES = 1000  # the floor's Monte Carlo draws behind a logged propensity


def thompson(arms: int, seed: int = 7) -> Learner:
    return Learner(ExperimentConfig(name="p", arms=tuple(f"ad-{i}" for i in range(arms)), strategy="thompson"),
                   seed=seed)


def fresh_estimate(pulls, clicks, draws: int = 200_000) -> np.ndarray:
    """[A] P(arm is the argmax of one draw of every Beta(1 + S, 1 + N - S) posterior), by numpy."""
    samples = np.random.default_rng(0).beta(1 + clicks, 1 + pulls - clicks, (draws, len(pulls)))
    return np.bincount(samples.argmax(1), minlength=len(pulls)) / draws


def within_sampling_error(logged, truth, draws: int, sigmas: float = 5.0) -> bool:
    """Whether Monte Carlo shares over `draws` draws lie within `sigmas` standard errors of `truth`
    (plus the fresh estimate's own error, 200,000 draws)."""
    spread = np.sqrt(truth * (1 - truth) / draws) + np.sqrt(truth * (1 - truth) / 200_000) + 1.0 / draws
    return bool(np.all(np.abs(np.asarray(logged) - truth) <= sigmas * spread))


def learned(learner: Learner):
    """The state after PULLS pulls with CLICKS clicks, in a fixed order."""
    arms = np.repeat(np.arange(len(PULLS)), PULLS).astype(np.int32)
    rewards = np.concatenate([np.r_[np.ones(c), np.zeros(n - c)] for n, c in zip(PULLS, CLICKS)]).astype(np.float32)
    return learner.learned_state(arms, rewards, None)


def test_the_logged_propensities_are_a_fresh_monte_carlo_estimate_of_the_posterior_the_draws_came_from():
    learner = thompson(len(PULLS))
    assert learner.refresh()  # the prior's posterior: every arm alike
    prior = learner.posterior
    learner.keep(learned(learner), int(PULLS.sum()))
    # Not refreshed yet: decisions are still drawn from the prior and log the prior's propensities.
    arms, probs, policy = learner.decide(None, 1024)
    assert policy == "strategy" and learner.posterior is prior
    assert np.array_equal(probs, np.broadcast_to(prior.probs, probs.shape))
    assert within_sampling_error(prior.probs, np.full(5, 0.2), PROBS_SAMPLES)
    assert within_sampling_error(np.bincount(arms, minlength=5) / 1024, np.full(5, 0.2), 1024)
    # Refreshed (the service's propensity thread does this after every kept state): the new posterior.
    assert learner.refresh() and not learner.refresh()  # once per state
    truth = fresh_estimate(PULLS, CLICKS)
    assert truth[4] > 0.5 and truth[:3].sum() < 0.1  # an informative posterior, far from the prior's
    arms, probs, _ = learner.decide(None, 1024)
    assert learner.posterior.learned == PULLS.sum()
    assert np.array_equal(probs, np.broadcast_to(learner.posterior.probs, probs.shape))
    assert within_sampling_error(learner.posterior.probs, truth, PROBS_SAMPLES)
    assert within_sampling_error(np.bincount(arms, minlength=5) / 1024, truth, 1024)


def test_an_exact_strategy_decides_from_its_latest_state_without_a_refresh():
    learner = Learner(ExperimentConfig(name="g", arms=("a", "b", "c"), strategy="greedy"), seed=1)
    learner.decide(None, 1)
    learner.keep(learner.learned_state(np.array([2], np.int32), np.array([1.0], np.float32), None), 1)
    arms, probs, _ = learner.decide(None, 16)
    assert (arms == 2).all() and (probs[:, 2] == 1).all()  # greedy on the one click, at once


@pytest.mark.slow
def test_thompson_on_1000_arms_decides_in_under_20_ms_while_rewards_refresh_its_propensities():
    """Steady state: each round decides once and learns one reward, as the database thread does, while
    another thread refreshes the propensities after each kept state, as the propensity thread does."""
    learner = thompson(1000)
    learner.warm((1,))
    rng = np.random.default_rng(0)
    kept, stop = threading.Event(), threading.Event()

    def refresher():
        while not stop.is_set():
            if kept.wait(0.1):
                kept.clear()
                learner.refresh()

    thread = threading.Thread(target=refresher, daemon=True)
    thread.start()
    seconds = []
    try:
        for _ in range(300):
            started = time.perf_counter()
            arms, _, _ = learner.decide(None, 1)
            seconds.append(time.perf_counter() - started)
            reward = np.array([float(rng.random() < 0.1 + 0.5 * (arms[0] < 10))], np.float32)
            learner.keep(learner.learned_state(arms.astype(np.int32), reward, None), 1)
            kept.set()
        deadline = time.monotonic() + 120
        while learner.posterior.learned < 300 and time.monotonic() < deadline:  # the last refresh
            kept.set()
            time.sleep(0.05)
    finally:
        stop.set()
        thread.join(timeout=60)
    steady = np.array(seconds[50:]) * 1e3
    median, p99 = np.median(steady), np.percentile(steady, 99)
    print(f"1,000-armed Thompson: a decision's median {median:.2f} ms, p99 {p99:.2f} ms")
    # The target is 20 ms a decision; the p99 of 250 answers on a shared machine also holds the
    # scheduler's delays, so it is held to the service's bound for any answer, 100 ms.
    assert median < 20 and p99 < 100, (median, p99)
    assert learner.posterior.learned == 300  # the propensity thread caught up with every reward
