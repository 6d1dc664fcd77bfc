"""`qlearn bandit abtest plan|analyse|versus` and `qlearn bandit offline`, on a throwaway Typer app."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from qlearn.bandits import datasets
from qlearn.cli.abtest import abtest_app, offline_command

import bandit_standins

bandit_app = typer.Typer()
bandit_app.add_typer(abtest_app, name="abtest")
bandit_app.command("offline")(offline_command)
runner = CliRunner()


def invoke(*args):
    return runner.invoke(bandit_app, [str(a) for a in args])


def invoke_json(*args):
    done = invoke(*args, "--json")
    assert done.exit_code == 0, (done.output, done.exception)
    return json.loads(done.stdout)


def assert_refused(done, *phrases):
    assert done.exit_code == 2, (done.exit_code, done.output)
    assert "Traceback" not in done.output
    text = " ".join(done.stderr.split()).lower()
    for phrase in phrases:
        assert phrase.lower() in text, done.stderr


@pytest.fixture
def contract(monkeypatch):
    return bandit_standins.install_if_missing(monkeypatch)


def test_plan_json_and_table():
    data = invoke_json("abtest", "plan", "--baseline", 0.10, "--mde", 0.01, "--variance", "baseline")
    assert data["per_arm"] == 14_313 and data["total"] == 28_626
    abn = invoke_json("abtest", "plan", "--baseline", 0.10, "--mde", 0.1, "--relative", "--arms", 5)
    assert abn["per_test_alpha"] == pytest.approx(0.0125) and abn["correction"] == "bonferroni"
    table = invoke("abtest", "plan", "--baseline", 0.10, "--mde", 0.01, "--daily", 5000)
    assert table.exit_code == 0 and "14,751" in table.stdout and "days" in table.stdout


def test_analyse_json_and_table():
    data = invoke_json("abtest", "analyse", "--clicks", "100,130", "--impressions", "1000,1000")
    assert data["winner"] == "B" and data["comparisons"][0]["p_value"] < 0.05
    table = invoke("abtest", "analyse", "--clicks", "100,104", "--impressions", "1000,1000", "--names", "old,new")
    assert table.exit_code == 0 and "No significant winner" in table.stdout and "old" in table.stdout


def test_versus_json_table_and_plot(contract, tmp_path):
    args = ["abtest", "versus", "--arms", "0.05,0.3", "--horizon", 400, "--runs", 4, "--mde", 0.25, "--absolute",
            "--strategies", "epsilon-greedy:0.1"]
    data = invoke_json(*args)
    assert data["plan"]["per_arm"] < 200 and data["ab_test"]["finished"]
    assert set(data["strategies"]) == {"epsilon-greedy:0.1"} and data["oracle_clicks"] == pytest.approx(120)
    plot = tmp_path / "versus.png"
    table = invoke(*args, "--plot", plot)
    assert table.exit_code == 0, table.output
    assert "A/B test" in table.stdout and plot.stat().st_size > 5000


@pytest.mark.parametrize("args, phrases", [
    (["abtest", "plan", "--baseline", 0.0, "--mde", 0.01], ["baseline", "between 0 and 1"]),
    (["abtest", "plan", "--baseline", 0.1, "--mde", -0.01], ["positive"]),
    (["abtest", "plan", "--baseline", 0.1, "--mde", 0.01, "--correction", "holm"], ["correction"]),
    (["abtest", "analyse", "--clicks", "10,x", "--impressions", "100,100"], ["--clicks"]),
    (["abtest", "analyse", "--clicks", "10,200", "--impressions", "100,100"], ["between 0"]),
    (["abtest", "versus", "--arms", "0.1,1.3"], ["[0, 1]", "1.3"]),
    (["abtest", "versus", "--arms", "0.1,0.2", "--horizon", 0], ["horizon", "at least 1"]),
    (["abtest", "versus", "--arms", "0.1,0.2", "--runs", 0], ["runs"]),
])
def test_bad_input_is_one_sentence(args, phrases):
    assert_refused(invoke(*args), *phrases)


def write_log(tmp_path, rounds=3000, **changes):
    rng = np.random.default_rng(0)
    segment = rng.integers(0, 2, rounds)
    action = rng.integers(0, 3, rounds)
    rates = np.array([[0.05, 0.4, 0.1], [0.3, 0.05, 0.1]])
    frame = pd.DataFrame({"segment": np.where(segment == 1, "young", "old"), "action": action,
                          "propensity": np.full(rounds, 1 / 3),
                          "reward": (rng.random(rounds) < rates[segment, action]).astype(int)})
    for column, value in changes.items():
        if value is None:
            frame = frame.drop(columns=column)
        else:
            frame[column] = value
    path = tmp_path / "log.csv"
    frame.to_csv(path, index=False)
    return path


def test_offline_on_a_csv_log(contract, tmp_path):
    path = write_log(tmp_path)
    data = invoke_json("offline", path, "--strategies", "uniform,epsilon-greedy:0.1,linucb:0.5")
    assert data["rounds"] == 3000 and data["uniform_log"] and data["n_actions"] == 3
    logged = data["logged"]["value"]
    assert data["strategies"]["uniform"]["ips"]["value"] == pytest.approx(logged)
    for name in ("epsilon-greedy:0.1", "linucb:0.5"):
        per = data["strategies"][name]
        assert set(per) == {"replay", "ips", "snips", "dr"}
        assert per["ips"]["value"] > logged and per["ips"]["ci"][0] < per["ips"]["value"] < per["ips"]["ci"][1]
    table = invoke("offline", path, "--strategies", "uniform", "--estimators", "ips,dr")
    assert table.exit_code == 0 and "logged policy" in table.stdout


@pytest.mark.skipif(datasets.obp_folder() is None, reason="the Open Bandit Dataset sample is not installed")
def test_offline_on_the_open_bandit_sample(contract):
    data = invoke_json("offline", "obd:random/men", "--strategies", "uniform,epsilon-greedy:0.1",
                       "--estimators", "ips,snips,replay")
    assert data["rounds"] == 10_000 and data["n_actions"] == 34 and data["uniform_log"]
    assert 0 < data["logged"]["value"] < 0.02


@pytest.mark.parametrize("changes, phrases", [
    ({"propensity": None}, ["no 'propensity' column"]),
    ({"action": None}, ["no 'action' column"]),
    ({"propensity": 0.0}, ["propensities must lie in (0, 1]", "has 0"]),
])
def test_offline_bad_logs(tmp_path, changes, phrases):
    assert_refused(invoke("offline", write_log(tmp_path, rounds=20, **changes), "--strategies", "uniform"), *phrases)


def test_offline_bad_arguments(tmp_path):
    assert_refused(invoke("offline", tmp_path / "nothing.csv"), "neither a csv file")
    assert_refused(invoke("offline", "obd:random/kids"), "obd:POLICY/CAMPAIGN")
    empty = tmp_path / "empty.csv"
    empty.write_text("action,propensity,reward\n")
    assert_refused(invoke("offline", empty, "--strategies", "uniform"), "empty")
    good = write_log(tmp_path, rounds=20)
    assert_refused(invoke("offline", good, "--estimators", "magic"), "--estimators")
    assert_refused(invoke("offline", good, "--model", "forest"), "--model")
