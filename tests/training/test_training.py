"""The compiled training loop: it learns, it counts honestly, and it is reproducible.

Learning is judged against ground truth: the greedy policy of each seed's Q-table is evaluated
exactly on Taxi's transition table (`mdp.evaluate_policy`, time limit 200) and compared with the
optimum, 7.93 (value iteration at gamma 0.9, evaluated the same way); the random agent against
the exact value of the uniform policy.
"""

import jax
import numpy as np
import pytest

from qlearn import mdp
from qlearn.envs import make
from qlearn.training import BLOCK_STEPS, TrainConfig, train

TAXI = make("Taxi-v4")
TAXI_TABLE = TAXI.transition_table()
TAXI_OPTIMUM = 7.93
# A short Taxi run for the bookkeeping tests (2 seeds split across the 2 CPU devices).
SHORT = dict(env="Taxi-v4", episodes=200, seeds=2, alpha=0.1, gamma=0.9, epsilon=0.1, chunk_steps=8 * BLOCK_STEPS)


def lane_state(result, lane):
    return jax.tree.map(lambda x: x[lane], result.agent_states)


def greedy_returns(result):
    """Exact expected return of each lane's greedy policy on Taxi (200-step limit)."""
    return np.array([
        mdp.evaluate_policy(TAXI_TABLE, np.asarray(result.agent.policy_probs(lane_state(result, lane))), 200).mean_return
        for lane in range(result.n_lanes)
    ])


@pytest.fixture(scope="module")
def taxi_q():
    """The book's run: Q-learning, alpha 0.1, gamma 0.9, epsilon 0.1, 4 seeds x 10,000 episodes."""
    return train(TrainConfig(env="Taxi-v4", algo="q-learning", episodes=10_000, seeds=4,
                             alpha=0.1, gamma=0.9, epsilon=0.1))


@pytest.fixture(scope="module")
def short_run():
    return train(**SHORT)


def test_taxi_optimum_is_7_93():
    solution = mdp.solve(TAXI_TABLE, 200, gamma=0.9)
    assert solution.mean_return == pytest.approx(TAXI_OPTIMUM, abs=1e-9)
    assert solution.horizon_optimum == pytest.approx(TAXI_OPTIMUM, abs=1e-9)  # no policy does better


# -- learning ------------------------------------------------------------------------------------
@pytest.mark.slow
def test_q_learning_reaches_the_taxi_optimum_on_every_seed(taxi_q):
    returns = greedy_returns(taxi_q)
    assert np.all(np.abs(returns - TAXI_OPTIMUM) <= 0.05), returns


@pytest.mark.slow
def test_expected_sarsa_learns_taxi():
    # Taxi is deterministic, so Expected SARSA's target has no sampling noise and alpha = 1 is
    # safe (van Seijen et al. 2009); at alpha 0.1 it needs far more than 10,000 episodes (a
    # NumPy re-implementation agrees). The greedy policy of its on-policy values is within 0.25
    # of the optimum: 0.25 is about 1 start state in 300 taking 75 steps more than it must.
    result = train(env="Taxi-v4", algo="expected-sarsa", episodes=10_000, seeds=4, alpha=1.0, gamma=0.9, epsilon=0.1)
    returns = greedy_returns(result)
    assert np.all(returns >= TAXI_OPTIMUM - 0.25), returns


@pytest.mark.slow
def test_double_q_learns_taxi():
    # Each table gets half the updates, so Double Q gets 3x the episode budget. Margin 0.15.
    result = train(env="Taxi-v4", algo="double-q", episodes=30_000, seeds=4, alpha=0.1, gamma=0.9, epsilon=0.1)
    returns = greedy_returns(result)
    assert np.all(returns >= TAXI_OPTIMUM - 0.15), returns


@pytest.mark.slow
def test_sarsa_walks_the_safe_path_on_cliff_walking():
    # Sutton & Barto, Example 6.6: with epsilon 0.1, SARSA learns the safe path and earns more
    # online than Q-learning, whose optimal path along the cliff edge keeps falling in.
    config = dict(env="CliffWalking-v1", episodes=500, seeds=8, alpha=0.5, gamma=1.0, epsilon=0.1)
    late = {}
    for algo in ("sarsa", "q-learning"):
        frame = train(algo=algo, **config).metrics_frame()
        late[algo] = frame[frame["episode"] >= 250].groupby("seed")["return"].mean().to_numpy()
    difference = late["sarsa"].mean() - late["q-learning"].mean()
    standard_error = np.sqrt(late["sarsa"].var(ddof=1) / 8 + late["q-learning"].var(ddof=1) / 8)
    assert difference > 4 * standard_error, late
    # and both are far above a walk that keeps falling off (-100 a fall), below the optimum -13
    assert np.all(late["sarsa"] < -13) and np.all(late["q-learning"] > -100)


def test_random_agent_matches_the_exact_random_policy_value():
    result = train(env="Taxi-v4", algo="random", episodes=250, seeds=4)
    frame = result.metrics_frame()
    uniform = np.full((500, 6), 1 / 6)
    exact = mdp.evaluate_policy(TAXI_TABLE, uniform, 200)
    # episodes of a random agent are independent, so the sample means have standard error s/sqrt(n)
    n = len(frame)
    for column, truth in (("return", exact.mean_return), ("length", exact.mean_length)):
        values = frame[column].to_numpy(float)
        assert abs(values.mean() - truth) < 4 * values.std(ddof=1) / np.sqrt(n), (column, values.mean(), truth)
    assert exact.mean_return == pytest.approx(-771.09, abs=0.01)


# -- bookkeeping ---------------------------------------------------------------------------------
def test_every_seed_trains_exactly_its_episodes(taxi_q):
    frame = taxi_q.metrics_frame()
    assert frame.groupby("seed").size().tolist() == [10_000] * 4
    assert (frame.groupby("seed")["episode"].max() == 9_999).all()
    steps = np.asarray(taxi_q.agent_states.step)
    # the lanes finished at different steps (and idled until the slowest was done) ...
    assert len(set(steps.tolist())) == 4
    # ... and idle steps were neither learned from nor counted: each lane's steps are its
    # episodes' lengths, summed
    np.testing.assert_array_equal(frame.groupby("seed")["length"].sum().to_numpy(), steps)
    assert taxi_q.env_steps == frame["length"].sum()
    np.testing.assert_array_equal(np.asarray(taxi_q.agent_states.episode), 10_000)


def test_taxi_metrics_are_consistent(taxi_q):
    # Taxi pays -1 a step, -10 for an illegal pickup/dropoff (a penalty, in place of the -1) and
    # +20 for the delivery, which ends the episode. With L steps, P penalties and D = terminated:
    #   return = 20 D - 10 P - (L - D - P) = 21 D - L - 9 P.
    frame = taxi_q.metrics_frame()
    d, length, p = frame["terminated"].astype(int), frame["length"], frame["penalties"]
    np.testing.assert_array_equal(frame["return"].to_numpy(), (21 * d - length - 9 * p).to_numpy())
    # delivering is Taxi's only way to end and its success; the 200-step limit truncates
    assert (frame["success"] == frame["terminated"]).all()
    assert (frame["truncated"] == (frame["length"] == 200)).all()
    assert (frame["terminated"] | frame["truncated"]).all()
    assert frame["length"].between(1, 200).all() and (frame["penalties"] <= frame["length"]).all()
    # learning shows: early episodes mostly time out, late ones deliver
    assert frame[frame["episode"] < 20]["truncated"].mean() > 0.5
    assert frame[frame["episode"] >= 9_000]["terminated"].mean() > 0.99


def test_same_seed_same_numbers_different_seed_different(short_run):
    again = train(**SHORT)
    np.testing.assert_array_equal(np.asarray(short_run.lanes.metrics), np.asarray(again.lanes.metrics))
    np.testing.assert_array_equal(np.asarray(short_run.agent_states.q), np.asarray(again.agent_states.q))
    other = train(**{**SHORT, "seed": 1})
    assert not np.array_equal(np.asarray(short_run.lanes.metrics), np.asarray(other.lanes.metrics))
    # the two seeds of one run differ from each other as well
    assert not np.array_equal(np.asarray(short_run.lanes.metrics[0]), np.asarray(short_run.lanes.metrics[1]))


def test_lanes_that_do_not_divide_across_devices_train_as_if_they_did():
    # 3 seeds on 2 CPU devices run padded to 4 lanes (the padding's results are dropped); seeds
    # are common random numbers, so they must equal the first 3 lanes of an evenly split 4-seed run.
    three, four = train(**{**SHORT, "seeds": 3}), train(**{**SHORT, "seeds": 4})
    assert three.n_lanes == 3
    np.testing.assert_array_equal(np.asarray(three.lanes.metrics), np.asarray(four.lanes.metrics[:3]))
    np.testing.assert_array_equal(np.asarray(three.agent_states.q), np.asarray(four.agent_states.q[:3]))
    np.testing.assert_array_equal(three.episodes_done, 200)


@pytest.mark.slow
def test_grid_lanes_carry_their_point_and_match_training_it_alone(short_run):
    grid = train(**{**SHORT, "alpha": [0.1, 0.5], "gamma": [0.9, 0.99]})
    assert grid.n_lanes == 8
    points = [(0.1, 0.9), (0.1, 0.99), (0.5, 0.9), (0.5, 0.99)]
    assert [(p["alpha"], p["gamma"]) for p in grid.points] == points
    alphas, gammas = np.asarray(grid.lanes.agent.alpha.start), np.asarray(grid.lanes.agent.gamma.start)
    for lane in range(8):
        alpha, gamma = points[grid.lane_point(lane)]
        assert alphas[lane] == np.float32(alpha) and gammas[lane] == np.float32(gamma)
    np.testing.assert_array_equal(grid.episodes_done, 200)
    # Seeds are common random numbers: lane (p, i) plays exactly the episodes of point p trained
    # alone with seed i. Its Q-values agree to float32 rounding, not always bit for bit: on two
    # CPU devices the grid's 8 lanes run 4 to a device, vectorised, and a run of 2 seeds one to a
    # device, unbatched, and the two compiled loops may round a multiply-add differently.
    alone = {0: short_run, 3: train(**{**SHORT, "alpha": 0.5, "gamma": 0.99})}
    for point, result in alone.items():
        lanes = slice(2 * point, 2 * point + 2)
        np.testing.assert_array_equal(np.asarray(grid.lanes.metrics[lanes]), np.asarray(result.lanes.metrics))
        np.testing.assert_allclose(np.asarray(grid.agent_states.q[lanes]), np.asarray(result.agent_states.q),
                                   rtol=2e-6, atol=1e-6)
    # and the points really differ
    assert not np.array_equal(np.asarray(grid.agent_states.q[0:2]), np.asarray(grid.agent_states.q[6:8]))


def test_epsilon_decays_per_episode_in_the_chunk_log():
    # Two lanes: epsilon 0.5 * 0.98 ** episodes with floor 0.05, and decay 1.0 ("no decay",
    # epsilon stays 0.5). The log holds the lane mean, so record each lane's episode count
    # after every chunk and rebuild that mean by hand.
    episodes_after_chunk = []
    result = train(env="Taxi-v4", episodes=300, seeds=1, epsilon=0.5, epsilon_decay=[0.98, 1.0], epsilon_min=0.05,
                   chunk_steps=BLOCK_STEPS,
                   on_chunk=lambda r: episodes_after_chunk.append(np.asarray(r.lanes.agent.episode).tolist()))
    log = result.chunk_log
    assert len(log) == len(episodes_after_chunk) >= 10
    for entry, (decaying, constant) in zip(log, episodes_after_chunk):
        assert entry["episodes_done_mean"] == (decaying + constant) / 2
        expected = (max(0.5 * 0.98**decaying, 0.05) + 0.5) / 2
        assert entry["epsilon"] == pytest.approx(expected, rel=1e-5), entry
    epsilons = [entry["epsilon"] for entry in log]
    assert epsilons[0] < 0.5 and all(a >= b for a, b in zip(epsilons, epsilons[1:]))
    final = result.lanes.agent.epsilon(result.lanes.agent.step, result.lanes.agent.episode)
    np.testing.assert_allclose(np.asarray(final), [0.05, 0.5], rtol=1e-6)


@pytest.mark.slow
def test_target_return_stops_early():
    target = 0.0
    result = train(env="Taxi-v4", episodes=10_000, seeds=2, alpha=0.1, gamma=0.9, epsilon=0.1,
                   target_return=target, chunk_steps=4 * BLOCK_STEPS)
    assert result.stopped_early
    assert np.all(result.episodes_done < 10_000)
    frame = result.metrics_frame()
    # it stopped because every lane's last 100 episodes average at least the target ...
    recent = frame.groupby("seed").tail(100).groupby("seed")["return"].mean()
    assert (recent >= target).all(), recent
    # ... and not before: one chunk earlier some lane was still below it
    assert len(result.chunk_log) > 1
