"""Tabular Q-learning on gym's algorithmic tasks, natively: the issue's Copy-v0 target."""

from __future__ import annotations

import numpy as np
import pytest

import qlearn

# alpha small (a Q-value averages over the tape positions it aliases), gamma 0.5, optimistic 1.0,
# epsilon 0.1 decaying 0.995 a episode: benchmarks/algorithmic_tabular.py's best for Copy-v0.
COPY = dict(alpha=0.05, gamma=0.5, initial_q=1.0, epsilon=0.1, epsilon_decay=0.995, epsilon_min=0.0)


@pytest.mark.slow
def test_q_learning_solves_copy_on_every_seed_within_2000_episodes():
    result = qlearn.train(env="Copy-v0", episodes=2000, seeds=4, **COPY)
    frame = result.metrics_frame()
    for seed, rows in frame.groupby("seed"):
        returns = rows.sort_values("episode")["return"].to_numpy()
        means = np.convolve(returns, np.ones(100) / 100, "valid")
        assert means.max() >= 25.0, f"seed {seed}: best 100-episode mean {means.max():.2f}"
    lengths = np.asarray(result.lanes.env_state.min_length)
    assert (lengths >= 25).all(), "the curriculum lengthened every seed's tape"
