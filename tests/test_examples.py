"""The book's examples run with `--quick`, exit 0 and print the numbers their chapter is about."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def run_example(name: str, *args: str, cwd: Path | None = None) -> str:
    """Run `examples/<name> --quick` in a fresh process; its stdout (fails on a non-zero exit)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    env.pop("XLA_FLAGS", None)  # let the example's qlearn import pick the device count itself
    done = subprocess.run([sys.executable, str(EXAMPLES / name), "--quick", *args], cwd=cwd or ROOT,
                          env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"{name} exited {done.returncode}:\n{done.stderr[-3000:]}"
    return done.stdout


def numbers_after(label: str, text: str) -> list[float]:
    """The numbers on the first line that starts (after spaces) with `label`."""
    match = re.search(rf"^\s*{re.escape(label)}(.*)$", text, re.MULTILINE)
    assert match, f"no line starting with {label!r} in:\n{text}"
    return [float(x) for x in re.findall(r"-?\d[\d,]*\.?\d*", match.group(1).replace(",", ""))]


def test_ch03_random_baseline():
    out = run_example("ch03_random_baseline_taxi.py")
    no_limit, limited = out.split("Gymnasium's 200-step limit")
    simulated, exact = numbers_after("mean steps", no_limit)[:2]
    assert exact == pytest.approx(2479.1, abs=0.1)
    assert 1500 < simulated < 3500  # 80 episodes: the standard error is about 250 steps
    simulated_penalties, exact_penalties = numbers_after("mean penalties", no_limit)[:2]
    assert 0 < simulated_penalties and 700 < exact_penalties < 900
    simulated, exact = numbers_after("mean steps", limited)[:2]
    assert exact == pytest.approx(196.6, abs=0.1) and 185 < simulated <= 200


def test_ch04_q_learning_taxi():
    out = run_example("ch04_q_learning_taxi.py")
    assert "optimum 7.93" in out and "random baseline -771.1" in out
    greedy_means = [numbers_after("mean greedy exact return", part)[0]
                    for part in out.split("Q-learning, epsilon")[1:]]
    assert len(greedy_means) == 2
    for mean in greedy_means:
        assert mean == pytest.approx(7.93, abs=0.05)
    assert "delivered in" in out and "+---------+" in out  # the rendered greedy episode


def test_ch04_cliff_sarsa_vs_q(tmp_path):
    plot = tmp_path / "curves.png"
    out = run_example("ch04_cliff_sarsa_vs_q.py", "--plot", str(plot), cwd=tmp_path)
    sarsa = numbers_after("SARSA ", out.split("mean online return")[1])[0]
    q_learning = numbers_after("Q-learning ", out.split("mean online return")[1])[0]
    assert sarsa > q_learning
    assert plot.stat().st_size > 10_000
    paths = out.split("greedy path (seed 0):")
    sarsa_grid, q_grid = paths[1].splitlines()[1:5], paths[2].splitlines()[1:5]
    assert "<" not in sarsa_grid[0] and ">" in sarsa_grid[0]  # SARSA walks along the top row
    assert q_grid[2].count(">") >= 10  # Q-learning walks right along the cliff edge (row 3 of 4)


def test_ch06_dqn_cartpole_keras(tmp_path):
    # The qlearn[keras] extra. Only look for it: importing keras here would pick its TensorFlow
    # backend (the example sets KERAS_BACKEND=jax in its own process).
    if importlib.util.find_spec("keras") is None:
        pytest.skip("keras is not installed (the qlearn[keras] extra)")
    plot = tmp_path / "curves.png"
    out = run_example("ch06_dqn_cartpole_keras.py", "--plot", str(plot), cwd=tmp_path)
    assert "Chapter 6 DQN (Keras" in out and "JAX backend" in out
    rows = [numbers_after(f"{seed} ", out.split("greedy return")[1]) for seed in range(2)]
    for online, greedy in rows:
        assert 8 <= online <= 500 and 8 <= greedy <= 500  # CartPole returns: >= 8 steps, <= 500
    mean, episodes, random, solved = numbers_after("mean greedy return", out)
    assert mean == pytest.approx(np.mean([greedy for _, greedy in rows]), abs=0.06) and solved == 475
    assert 15 < random < 30  # the random policy lasts about 22 steps
    assert plot.stat().st_size > 10_000


def test_ch05_q_network_taxi(tmp_path):
    plot = tmp_path / "q_network.png"
    out = run_example("ch05_q_network_taxi.py", "--plot", str(plot), cwd=tmp_path)
    taxi, frozen = out.split("FrozenLake-v1: Q-network")
    for part, optimum in ((taxi, 7.93), (frozen, 0.744)):
        greedy = numbers_after("greedy exact return", part)[0]
        random_return, best = numbers_after("random baseline", part)[:2]
        assert best == pytest.approx(optimum, abs=0.005)
        assert greedy <= best + 1e-6
        # far above the random policy: Taxi -771 -> within ~10 of the optimum after 3,000 episodes
        assert greedy > random_return + 0.8 * (best - random_return)
    assert plot.stat().st_size > 10_000


def test_ch06_dqn_cartpole(tmp_path):
    plot = tmp_path / "dqn.png"
    out = run_example("ch06_dqn_cartpole.py", "--plot", str(plot), cwd=tmp_path)
    without, with_replay = out.split("without replay (preset")[1].split("with replay (preset")
    greedy, random_return = numbers_after("greedy mean return", with_replay)[:2]
    assert random_return == pytest.approx(22, abs=3)
    # The book's update (its target scaled by alpha 0.1) looks about two steps ahead: 200 episodes
    # of either variant score in the tens (~28 online, as the book's printed 8-41), not hundreds.
    for part in (without, with_replay):
        assert 10 < numbers_after("late online score", part)[-1] < 100
    assert 0 < greedy < 200
    assert plot.stat().st_size > 10_000


def test_dqn_variants_cartpole(tmp_path):
    plot = tmp_path / "variants.png"
    out = run_example("dqn_variants_cartpole.py", "--plot", str(plot), cwd=tmp_path)
    table = out.split("per variant (greedy return")[1]
    for name in ("DQN ", "double DQN", "dueling DQN", "double + dueling"):
        mean, low, high = numbers_after(name, table)[:3]
        assert low <= mean <= high
        assert mean > 40  # 4,000 steps already lift every variant well above random's ~22
    assert "P(a seed of the variant beats a seed of DQN)" in out
    assert plot.stat().st_size > 10_000
