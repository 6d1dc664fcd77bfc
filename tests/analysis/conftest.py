"""Run folders shared by the analysis tests: trained once per session, in this process.

They are written by `qlearn.run`, the code path of `qlearn train`, so they are real run folders;
training in-process saves a JAX start-up per run.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # for the chromium helper

RUNS = {
    "taxi_200": dict(env="Taxi-v4", episodes=200),
    "taxi_10k": dict(env="Taxi-v4", episodes=10_000),
    "taxi_10k_seed100": dict(env="Taxi-v4", episodes=10_000, seed=100),
    "cliff_q": dict(env="CliffWalking-v1", episodes=500),
    "cliff_sarsa": dict(env="CliffWalking-v1", episodes=500, algo="sarsa"),
}


@pytest.fixture(scope="session")
def run_root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("analysis-runs")


@pytest.fixture(scope="session")
def trained(run_root):
    """name -> run folder of each of RUNS (4 seeds each), trained on first use."""
    from qlearn.training import TrainConfig, run

    cache: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in cache:
            config = TrainConfig(seeds=4, eval_episodes=100, **RUNS[name])
            run(config, out=run_root / name, progress=False)
            cache[name] = run_root / name
        return cache[name]

    return get
