"""TD3 and SAC through the tools around training: `qlearn tune` (a vmapped grid, one program) and
tracking (SAC's temperature logged per chunk), read back from their own files."""

import json

import pytest
from typer.testing import CliRunner

import qlearn
from qlearn.cli import app

runner = CliRunner()
# A short Pendulum run: small networks and buffer, learning from step 200, two chunks.
TINY = ["--steps", "600", "--hidden", "16", "--buffer-size", "600", "--batch-size", "16", "--learning-starts", "200",
        "--eval-every", "300", "--solve-episodes", "2", "--eval-episodes", "3"]


@pytest.mark.slow  # ~30 s of CPU: TD3's chunk and evaluation programs compile once
def test_a_td3_grid_of_learning_rates_on_pendulum_is_one_program(tmp_path):
    out = tmp_path / "tune"
    done = runner.invoke(app, ["tune", "Pendulum-v1", "--algo", "td3", "--grid", "learning_rate=1e-3,3e-3",
                               "--seeds", "2", *TINY, "--out", str(out), "--json"])
    assert done.exit_code == 0, done.output
    data = json.loads((out / "tune.json").read_text())
    assert data["algo"] == "td3" and data["programs"] == 1
    assert sorted(t["params"]["learning_rate"] for t in data["trials"]) == [1e-3, 3e-3]
    for trial in data["trials"]:  # each trial a run folder of its own config, its two seeds scored
        loaded = qlearn.load(trial["run_dir"])
        assert loaded.config.algo == "td3" and loaded.config.dqn.learning_rate == trial["params"]["learning_rate"]
        assert len(trial["scores"]) == 2 and all(-2000 < s < 0 for s in trial["scores"])  # Pendulum's returns


@pytest.mark.slow  # ~25 s of CPU
def test_tensorboard_logs_sacs_temperature_falling_from_its_start(tmp_path):
    pytest.importorskip("tensorboardX", reason="tensorboardX is not installed (pip install 'qlearn[track]')")
    from tests.tune.test_trackers import read_scalars

    out = tmp_path / "run"
    done = runner.invoke(app, ["train", "Pendulum-v1", "--algo", "sac", "--seeds", "1", *TINY, "--out", str(out),
                               "--track", "tensorboard", "--json"])
    assert done.exit_code == 0, done.output
    scalars = read_scalars(out / "tensorboard")
    alphas = [value for _, value in scalars["temperature"]]
    # alpha starts at 1; the new policy's entropy is above the target -dim(A) = -1, so alpha falls.
    assert len(alphas) == 2 and 0 < alphas[-1] < alphas[0] < 1
    assert "summary/eval/mean_return" in scalars
