"""What the book *Hands-On Q-Learning with Python* (Packt, 2019) prints, as data (no JAX).

One row per printed setting or result: the chapter, a name, the value and where it is printed (a
short quote of the book's code or text). The book's presets (`qlearn.presets`) read their values
here, and so does every docs page that says "the book uses ...": a value that is not in this table
is not the book's, and `tests/docs/test_book_claims.py` fails on a page that credits the book with
one.

The book runs gym 0.x (Taxi-v2, CartPole-v1 judged by CartPole-v0's 195-step criterion), TensorFlow
1 and Keras; qlearn runs Gymnasium's Taxi-v4 and CartPole-v1, so its numbers are expected to be
close to the printed ones, not equal (`docs/tutorials/reproduce.md` shows both).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from qlearn.errors import QlearnError


@dataclasses.dataclass(frozen=True)
class Printed:
    """One number or choice the book prints.

    Attributes:
        chapter: the chapter that prints it.
        name: what it is, in qlearn's words where qlearn has a field for it (`gamma`, `alpha`,
            `epsilon_decay`, `hidden`, ...), else a plain name (`average_steps_10000`).
        value: the value as printed (None for "no such thing": no time limit, no floor).
        where: the code or text that prints it, quoted short.
    """

    chapter: int
    name: str
    value: Any
    where: str


SETTINGS: tuple[Printed, ...] = (
    # Chapter 3: a random agent on Taxi-v2.
    Printed(3, "max_episode_steps", None, "`while reward != 20:` runs until the first drop-off, no time limit"),
    Printed(3, "episodes_first", 100, "the average over 100 episodes"),
    Printed(3, "episodes", 10_000, "the average over 10,000 episodes"),
    # Chapter 4: Q-learning on Taxi-v2.
    Printed(4, "q_table_shape", (500, 6), "`Q = np.zeros([500, 6])`"),
    Printed(4, "initial_q", 0.0, "`np.zeros([500, 6])`"),
    Printed(4, "q_dtype", "float64", "`np.zeros([500, 6])`: NumPy's default dtype"),
    Printed(4, "gamma", 0.1, "`gamma = 0.1`"),
    Printed(4, "alpha", 0.1, "`alpha = 0.1`"),
    Printed(4, "epsilon", 0.1, "`epsilon = 0.1`"),
    Printed(4, "episodes_first", 100, "the first run: 100 episodes"),
    Printed(4, "episodes", 10_000, "then 10,000 episodes"),
    Printed(4, "epsilon_decay", 0.99, "`epsilon_decay = 0.99`, `epsilon = epsilon * epsilon_decay` once per episode"),
    Printed(4, "epsilon_min", 0.0, "`epsilon = epsilon * epsilon_decay` with no floor"),
    Printed(4, "max_episode_steps", None, "the same `while reward != 20` loop, no time limit"),
    # Chapter 5: a Q-network in TensorFlow 1 on Taxi.
    Printed(5, "input", "one-hot", "`np.identity(n)[s:s+1]`"),
    Printed(5, "linear", True, "one linear layer from the one-hot state to the Q-values"),
    Printed(5, "loss", "sum-squares", "`tf.reduce_sum(tf.square(next_Q - Q_output))` (no 1/2)"),
    Printed(5, "optimizer", "sgd", "`GradientDescentOptimizer(learning_rate=0.1)`"),
    Printed(5, "learning_rate", 0.1, "`GradientDescentOptimizer(learning_rate=0.1)`"),
    Printed(5, "gamma", 0.7, "`gamma = .7`"),
    Printed(5, "epsilon", 0.2, "`epsilon = 0.2`"),
    Printed(5, "epsilon_decay", 0.99, "`epsilon_decay = 0.99` per episode"),
    Printed(5, "episodes", 2000, "`episodes = 2000`"),
    # Chapter 6: DQN on CartPole-v1 with Keras.
    Printed(6, "gamma", 1.0, "`gamma = 1`"),
    Printed(6, "alpha", 0.1, "`alpha = 0.1`, in `q_update = alpha * (reward + gamma * max(...))`"),
    Printed(6, "epsilon", 1.0, "`epsilon = 1` (called exploration_rate)"),
    Printed(6, "epsilon_decay", 0.99, "`epsilon_decay = 0.99`"),
    Printed(6, "hidden", (24, 24), "`Dense(24, relu)` -> `Dense(24, relu)` -> `Dense(n_actions, linear)`"),
    Printed(6, "activation", "relu", "`Dense(24, activation='relu')`"),
    Printed(6, "loss", "mse", "`loss='mse'`"),
    Printed(6, "optimizer", "adam", "`Adam(lr=learning_rate_adam)`, a rate whose value is not printed"),
    Printed(6, "terminal_reward", -1.0, "`reward = reward if not done else -reward`: the failing step gives -1"),
    Printed(6, "target_update", 0, "targets from `model.predict(next_state)`, the network being trained"),
    Printed(6, "solved_return", 195.0, "solved when the pole stays up for more than 195 timesteps 100 times in a row"),
    Printed(6, "max_episode_steps", 200, "each episode ends after 200 steps (CartPole-v0's limit)"),
    # Chapter 7: bandits for ads.
    Printed(7, "views", 10_000, "`size=(10000, 5)`"),
    Printed(7, "ads", 5, "`columns=list('ABCDE')`"),
    Printed(7, "click_probability", 0.1, "`np.random.choice([0, 1], p=[0.9, 0.1], ...)`"),
)

RESULTS: tuple[Printed, ...] = (
    Printed(3, "average_steps_100", 2464.7, "Average timesteps taken: 2464.7 (100 episodes)"),
    Printed(3, "average_steps_10000", 2255.7757, "Average timesteps taken: 2255.7757 (10,000 episodes)"),
    Printed(4, "average_steps_100", 663.97, "Average timesteps taken: 663.97 (after 100 episodes)"),
    Printed(4, "average_steps_10000", 46.0174, "Average timesteps taken: 46.0174 (after 10,000 episodes)"),
    Printed(6, "scores", (8, 41), "Epoch: N Score: S lines, scores mostly 8-41"),
)

TABLE: tuple[Printed, ...] = SETTINGS + RESULTS


def row(chapter: int, name: str) -> Printed:
    """The table's row for `name` in `chapter`; a QlearnError names what the chapter prints."""
    for printed in TABLE:
        if printed.chapter == chapter and printed.name == name:
            return printed
    known = ", ".join(p.name for p in TABLE if p.chapter == chapter) or "nothing qlearn records"
    raise QlearnError(f"The book's chapter {chapter} prints no {name!r}; it prints {known}.")


def value(chapter: int, name: str) -> Any:
    """The value the book prints for `name` in `chapter` (see `row`)."""
    return row(chapter, name).value


def chapter_settings(chapter: int) -> dict[str, Any]:
    """{name: value} of every setting `chapter` prints."""
    return {p.name: p.value for p in SETTINGS if p.chapter == chapter}


def printed_numbers(chapter: int | None = None) -> set[float]:
    """Every number the book prints (in `chapter`, or anywhere), tuples spread out: what a docs
    page may credit the book with."""
    numbers: set[float] = set()
    for printed in TABLE:
        if chapter is not None and printed.chapter != chapter:
            continue
        values = printed.value if isinstance(printed.value, tuple) else (printed.value,)
        numbers.update(float(v) for v in values if isinstance(v, (int, float)) and not isinstance(v, bool))
    return numbers
