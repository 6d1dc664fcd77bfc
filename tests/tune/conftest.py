"""Shared pieces of the tuning tests: one 3x3 Taxi grid tuned once for the whole module.

Compiled programs are shared through qlearn's compilation cache, which `tests/conftest.py` points
at one temporary folder for the session.
"""

import pytest

import qlearn  # noqa: F401  (sets XLA_FLAGS before jax)
from qlearn.tune import tune

GRID = {"alpha": [0.1, 0.5, 0.9], "gamma": [0.6, 0.9, 0.99]}


@pytest.fixture(scope="session")
def taxi_grid(tmp_path_factory):
    """A 3x3 alpha x gamma grid on Taxi, 4 seeds x 1,500 episodes, as one vmapped program."""
    out = tmp_path_factory.mktemp("tune") / "taxi-grid"
    return tune("Taxi-v4", "q-learning", GRID, seeds=4, episodes=1500, epsilon=0.1, out=out, eval_episodes=20,
                chunk_steps=16 * 1024)
