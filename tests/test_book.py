"""The book's presets are the table's values (`qlearn.book`), work with every algo they name and
refuse the others; the random agent's exact Taxi length without a time limit is its simulated one."""

from __future__ import annotations

import dataclasses

import gymnasium
import numpy as np
import pytest

import qlearn
from qlearn import book, mdp
from qlearn.agents.algos import TABULAR_RULES
from qlearn.errors import QlearnError
from qlearn.presets import PRESETS, apply_preset
from qlearn.training import TrainConfig


def preset_config(name: str, algo: str) -> TrainConfig:
    return apply_preset(TrainConfig(algo=algo), name)


@pytest.mark.parametrize("algo", TABULAR_RULES)
def test_book_ch4_is_chapter_4_as_printed_for_every_tabular_rule(algo):
    config = preset_config("book-ch4", algo)
    assert (config.gamma, config.alpha, config.epsilon) == (0.1, 0.1, 0.1) == (
        book.value(4, "gamma"), book.value(4, "alpha"), book.value(4, "epsilon"))
    assert config.episodes == book.value(4, "episodes") == 10_000 and config.epsilon_decay is None
    assert config.initial_q == 0.0 and config.dqn is None and config.preset == "book-ch4"
    decaying = preset_config("book-ch4-decay", algo)
    assert (decaying.epsilon_decay, decaying.epsilon_min) == (book.value(4, "epsilon_decay"), 0.0) == (0.99, 0.0)
    # the book's table is np.zeros: NumPy's float64
    assert config.q_dtype == decaying.q_dtype == book.value(4, "q_dtype") == np.zeros(1).dtype.name == "float64"


def test_book_ch5_is_the_printed_q_network():
    config = preset_config("book-ch5", "q-network")
    dqn = config.dqn
    assert (config.gamma, config.epsilon, config.epsilon_decay, config.episodes) == (0.7, 0.2, 0.99, 2000)
    assert (dqn.linear, dqn.loss, dqn.optimizer, dqn.learning_rate) == (True, "sum-squares", "sgd", 0.1)
    assert not dqn.replay and dqn.target_update == 0 and dqn.max_grad_norm is None
    assert {name: value for name, value in book.chapter_settings(5).items() if name in ("gamma", "epsilon")} == {
        "gamma": config.gamma, "epsilon": config.epsilon}


def test_book_ch6_is_the_printed_dqn_and_names_what_qlearn_chose():
    config = preset_config("book-ch6", "dqn")
    dqn = config.dqn
    assert (config.gamma, config.epsilon, config.epsilon_decay) == (1.0, 1.0, 0.99)
    assert (dqn.hidden, dqn.loss, dqn.optimizer) == ((24, 24), "mse", "adam")
    assert (dqn.target_scale, dqn.terminal_reward) == (book.value(6, "alpha"), -1.0) == (0.1, -1.0)
    assert not dqn.replay and dqn.target_update == 0 and dqn.train_frequency == 1
    # Adam's rate is not printed: the preset says the value is qlearn's
    assert "learning_rate" in PRESETS["book-ch6"]["ours"] and dqn.learning_rate == 1e-3
    replay = preset_config("book-ch6-replay", "dqn").dqn
    assert replay.replay and (replay.buffer_size, replay.batch_size) == (2000, 32)
    assert {"buffer_size", "batch_size"} <= set(PRESETS["book-ch6-replay"]["ours"])


def test_every_book_preset_value_is_the_tables_or_named_as_qlearns():
    """A book preset's fields are the table's values, qlearn's named choices, or the loop's shape."""
    shape = {"steps", "epsilon_decay", "replay", "learning_starts", "train_frequency", "gradient_steps",
             "target_update", "max_grad_norm"}
    for name, preset in PRESETS.items():
        if not name.startswith("book-"):
            continue
        chapter = int(name.split("-")[1][2:])
        printed = book.chapter_settings(chapter)
        if chapter == 6:  # the book's alpha scales its target
            printed["target_scale"] = printed["alpha"]
        for field, value in {**preset["train"], **preset.get("dqn", {})}.items():
            # the loop's shape, and a decay left out (book-ch4 runs before the chapter adds its decay)
            if field in preset["ours"] or field in shape and (field not in printed or value is None):
                continue
            assert printed.get(field) == value, f"{name}: {field} {value!r} is not the book's {printed.get(field)!r}"


def test_a_preset_refuses_an_algo_it_is_not_for():
    with pytest.raises(QlearnError, match=r"Preset 'book-ch6' is for dqn, not sarsa; use --algo dqn"):
        preset_config("book-ch6", "sarsa")
    with pytest.raises(QlearnError, match=r"Preset 'book-ch4' is for q-learning / sarsa"):
        preset_config("book-ch4", "dqn")
    with pytest.raises(QlearnError, match="Unknown preset 'ch4'"):
        preset_config("ch4", "q-learning")


def test_user_fields_win_over_a_tabular_preset():
    config = apply_preset(TrainConfig(algo="sarsa", gamma=0.5), "book-ch4", explicit={"gamma"})
    assert (config.gamma, config.alpha) == (0.5, 0.1)


def test_the_table_refuses_a_setting_the_book_does_not_print():
    with pytest.raises(QlearnError, match="chapter 4 prints no 'lambda'; it prints .*gamma"):
        book.value(4, "lambda")
    assert dataclasses.is_dataclass(book.row(4, "gamma")) and "gamma = 0.1" in book.row(4, "gamma").where


def taxi_table_from_gymnasium():
    """(next state [S, A], terminated [S, A], start distribution [S]) of Gymnasium's own Taxi-v4."""
    env = gymnasium.make("Taxi-v4").unwrapped
    next_state = np.array([[env.P[s][a][0][1] for a in range(6)] for s in range(500)])
    terminated = np.array([[env.P[s][a][0][3] for a in range(6)] for s in range(500)])
    return next_state, terminated, env.initial_state_distrib


def test_random_agents_exact_taxi_length_without_a_time_limit_is_its_simulated_one():
    """qlearn.mdp's hitting time of the drop-off under the uniform policy, against a numpy linear
    solve and a Monte-Carlo run on Gymnasium's own table (10,000 walkers, no time limit)."""
    exact = mdp.random_policy_value(qlearn.make("Taxi-v4", max_episode_steps=None)).mean_length
    next_state, terminated, start = taxi_table_from_gymnasium()
    going_on = np.zeros((500, 500))
    np.add.at(going_on, (np.repeat(np.arange(500), 6), next_state.ravel()), (~terminated.ravel()) / 6)
    solved = start @ np.linalg.solve(np.eye(500) - going_on, np.ones(500))
    assert exact == pytest.approx(solved, rel=1e-9)
    rng = np.random.default_rng(0)
    state = rng.choice(500, size=10_000, p=start)
    length, alive = np.zeros(10_000), np.ones(10_000, bool)
    while alive.any():
        action = rng.integers(6, size=state.size)
        length += alive
        alive &= ~terminated[state, action]
        state = next_state[state, action]
    standard_error = length.std() / np.sqrt(length.size)
    assert abs(length.mean() - exact) < 4 * standard_error
    assert 2100 < exact < 2700  # about 2,479


@pytest.mark.slow
def test_book_ch4_without_a_time_limit_against_the_printed_averages():
    """Chapter 4's Q-learning as printed, on the book's float64 table, 4 seeds x 10,000 episodes with
    no time limit: the first 100 episodes are the book's several hundred steps (it printed 663.97),
    all 10,000 its tens (46.0). On a float32 table they were 783 and 191: at gamma 0.1 float32 cannot
    tell apart the values of states more than about eight steps from the drop-off."""
    config = apply_preset(TrainConfig(env="Taxi-v4", env_kwargs={"max_episode_steps": None}, seeds=4), "book-ch4")
    assert config.q_dtype == "float64"
    frame = qlearn.train(config).metrics_frame()
    lengths = frame.pivot(index="seed", columns="episode", values="length").to_numpy()
    assert lengths.shape == (4, 10_000) and frame["terminated"].all()  # every episode ends at a drop-off
    first_100, overall = lengths[:, :100].mean(), lengths.mean()
    assert 350 < first_100 < 1000, first_100
    assert 30 < overall < 65, overall
    assert (lengths[:, -1000:].mean(axis=1) < first_100 / 3).all()
