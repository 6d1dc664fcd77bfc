"""Chapter 5's NumPy network, backpropagation by hand, and qlearn's MLP trained the same way agree.

`examples/ch05_numpy_network.py` holds both: the book's loop in NumPy and qlearn's
`qlearn.agents.networks.MLP` (biases held at zero) under optax SGD on the same sum-of-squares loss,
from the same data and starting weights.

The tolerance: both runs are float32, and two float32 programs that sum in different orders (NumPy's
BLAS, XLA) round differently. The float64 NumPy run is the reference that measures how large
float32 rounding is on this problem after these steps; the two float32 networks must be no further
apart than twice that error, and qlearn's no further from float64 than twice NumPy's own float32
error. A slightly wrong step (the learning rate 1% off) must land far outside it.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "ch05_numpy_network.py"
STEPS = 100


def load_example():
    spec = importlib.util.spec_from_file_location("ch05_numpy_network", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def runs():
    example = load_example()
    problem = example.make_problem(seed=0)
    as_float64 = example.Problem(*(a.astype(np.float64) for a in (problem.x, problem.y, problem.w1, problem.w2)))
    return {"example": example, "problem": problem,
            "numpy32": example.numpy_network(problem, STEPS),
            "numpy64": example.numpy_network(as_float64, STEPS),
            "qlearn": example.qlearn_network(problem, STEPS)}


def largest_weight_difference(a, b) -> float:
    return max(float(np.abs(a[1] - b[1]).max()), float(np.abs(a[2] - b[2]).max()))


def test_the_numpy_network_learns(runs):
    losses = runs["numpy32"][0]
    assert losses[0] > 1e6 and losses[-1] < 1e-3 * losses[0]  # the hand gradients point downhill


def test_qlearns_network_gives_the_numpy_networks_weights(runs):
    float32_error = largest_weight_difference(runs["numpy32"], runs["numpy64"])
    assert 0 < float32_error < 1e-4  # float32 rounding, not a different computation
    assert largest_weight_difference(runs["qlearn"], runs["numpy32"]) <= 2 * float32_error
    assert largest_weight_difference(runs["qlearn"], runs["numpy64"]) <= 2 * float32_error
    # The losses before each step agree to float32's relative rounding of a sum of 640 squares.
    np.testing.assert_allclose(runs["qlearn"][0], runs["numpy64"][0], rtol=1e-4)


def test_a_slightly_different_step_is_caught(runs):
    float32_error = largest_weight_difference(runs["numpy32"], runs["numpy64"])
    off = runs["example"].qlearn_network(runs["problem"], STEPS, learning_rate=1.01e-6)
    assert largest_weight_difference(off, runs["numpy32"]) > 20 * float32_error


def test_the_script_prints_both_losses_and_the_weight_difference(runs, monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["ch05_numpy_network.py", "--quick"])
    runs["example"].main()
    out = capsys.readouterr().out
    rows = [line.split() for line in out.splitlines() if line.strip()[:1].isdigit()]
    assert [int(row[0]) for row in rows] == [0, 1, 2, 5, 10, 20, 49]
    for _, numpy_loss, qlearn_loss, _ in rows:
        assert float(qlearn_loss) == pytest.approx(float(numpy_loss), rel=1e-4)
    assert "max |w1 difference|" in out
