"""What the service learns: the floor's own update, Thompson sampling converging like the simulator,
and a log that offline evaluation reads."""

from __future__ import annotations

import io

import jax
import numpy as np
import pandas as pd
import pytest

from serve_helpers import running_app

RATES = np.array([0.05, 0.15, 0.5])


def play(api, name: str, horizon: int, seed: int, batch: int = 1, hours: bool = False):
    """`horizon` impressions against experiment `name`, clicks drawn from RATES; returns arms."""
    rng = np.random.default_rng(seed)
    arms = []
    for _ in range(horizon // batch):
        requests = [{"context": {"hour": int(rng.integers(24))}} if hours else {} for _ in range(batch)]
        answers = api.post(f"/v1/experiments/{name}/decisions/batch", "writer",
                           json={"decisions": requests}).json()["decisions"]
        for answer in answers:
            arm = answer["arm_index"]
            click = int(rng.random() < RATES[arm])
            assert api.post(f"/v1/decisions/{answer['decision_id']}/reward", "writer", json={"value": click}).json()["learned"]
            arms.append(arm)
    return np.array(arms)


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """One served Thompson run of 600 impressions on SQLite, and its log."""
    with running_app(str(tmp_path_factory.mktemp("learn") / "serve.sqlite")) as api:
        api.experiment("ts", arms=["a", "b", "c"], strategy="thompson", features=["hour"])
        arms = play(api, "ts", 600, seed=1, hours=True)
        shown = api.get("/v1/experiments/ts").json()
        log = pd.read_csv(io.StringIO(api.get("/v1/experiments/ts/log", "reader").text))
    return arms, shown, log


def test_served_thompson_converges_with_the_simulators_regret(served):
    from qlearn.bandits import simulate, strategies

    arms, shown, _ = served
    regret = float((RATES.max() - RATES[arms]).sum())
    simulated = simulate.bernoulli(list(RATES), strategies.thompson(), 600, 200, jax.random.key(3))
    expected, spread = simulated.pseudo_regret.mean(), simulated.pseudo_regret.std()
    assert regret <= 3 * expected + 2 * spread, (regret, expected, spread)
    assert (arms[-200:] == 2).mean() > 0.8  # it found the best arm
    assert shown["best_arm"] == "c" and shown["best_probability"] > 0.95
    assert shown["arms"][2]["ci95"][0] < 0.5 < shown["arms"][2]["ci95"][1]


def test_the_served_state_is_the_floors_update_folded_over_the_log(served):
    from qlearn.bandits import strategies

    _, shown, log = served
    thompson = strategies.thompson()
    state = thompson.init(3)
    for arm, reward in zip(log["arm"], log["reward"]):
        state = thompson.update(state, int(arm), float(reward))
    assert shown["learned_state"]["per_arm"]["counts"] == np.asarray(state.counts).tolist()
    assert shown["learned_state"]["per_arm"]["sums"] == np.asarray(state.sums).tolist()


def test_the_log_evaluated_offline_ips_matches_the_observed_click_rate(served):
    from qlearn.bandits import offline, strategies

    _, _, log = served
    assert list(log.columns) == ["decision_id", "time", "arm", "propensity", "reward", "hour"]
    frame = log.drop(columns=["hour"])
    observed = frame["reward"].mean()
    # The same strategy, learning from every logged round in order, gives each round the same
    # probabilities the server logged: IPS weights near 1, so its value is the observed click rate.
    served_policy = offline.from_strategy(strategies.thompson(), "thompson")
    estimate = offline.estimate(frame, served_policy, jax.random.key(0), estimators=("ips",), learn="all")["ips"]
    assert abs(estimate.value - observed) < 0.05, (estimate.value, observed)
    assert estimate.ci[0] < observed < estimate.ci[1]


def test_an_ab_log_evaluates_a_fixed_policy_at_its_true_rate(tmp_path):
    from qlearn.bandits import offline

    with running_app(str(tmp_path / "ab.sqlite")) as api:
        api.experiment("split", mode="ab")
        play(api, "split", 600, seed=2, batch=100)
        frame = pd.read_csv(io.StringIO(api.get("/v1/experiments/split/log", "reader").text))
    best = offline.estimate(frame, offline.always(2, 3), estimators=("ips",))["ips"]
    assert best.ci[0] < RATES[2] < best.ci[1] and abs(best.value - RATES[2]) < 0.12
