"""`train` and `tune` options come from the config dataclasses: every field has one (or a stated
reason not to), a field added to a config appears with no other change, and the flags keep their
old spellings and the preset rules."""

from __future__ import annotations

import dataclasses
import json

import pytest
import typer
from typer.testing import CliRunner

from qlearn.agents.dqn import DQNConfig
from qlearn.cli import _api, app
from qlearn.cli import train as train_cli
from qlearn.cli import tune as tune_cli
from qlearn.cli.deep import CONTINUOUS_PANEL, PANEL, PQN_PANEL, WRAPPERS_PANEL
from qlearn.cli.options import field_docs
from qlearn.training import TrainConfig

runner = CliRunner()


def option_fields(build) -> set[str]:
    """The keyword names of a generated command's options and arguments."""
    return {param.name for param in typer.main.get_command(_single(build())).params}


def _single(function):
    single = typer.Typer()
    single.command()(function)
    return single


def test_every_config_field_is_a_train_option_or_listed_with_a_reason():
    names = option_fields(train_cli.train_command)
    for cls in (TrainConfig, DQNConfig):
        for field in dataclasses.fields(cls):
            assert field.name in names or field.name in train_cli.NOT_TRAIN_OPTIONS, f"{cls.__name__}.{field.name}"
    assert all(reason for reason in train_cli.NOT_TRAIN_OPTIONS.values())
    assert set(train_cli.NOT_TRAIN_OPTIONS) <= {f.name for f in dataclasses.fields(TrainConfig)}


def test_every_config_field_is_a_tune_option_or_listed_with_a_reason():
    names = option_fields(tune_cli.tune_command)
    for cls in (TrainConfig, DQNConfig):  # the deep agents tune too: their fields are fixed settings
        for field in dataclasses.fields(cls):
            assert field.name in names or field.name in tune_cli.NOT_TUNE_OPTIONS, f"{cls.__name__}.{field.name}"


def test_the_docstring_line_of_every_field_is_read():
    docs = field_docs(TrainConfig)
    assert set(docs) == {f.name for f in dataclasses.fields(TrainConfig)}
    assert docs["wrappers"].endswith("(see `qlearn.envs.wrappers`).")  # continuation lines joined
    assert set(field_docs(DQNConfig)) == {f.name for f in dataclasses.fields(DQNConfig)}


def extended_config():
    """A copy of TrainConfig with one more documented field."""
    doc = TrainConfig.__doc__.replace("    Attributes:\n", "    Attributes:\n        warmup_episodes: episodes "
                                      "of uniformly random actions before learning starts.\n")
    extended = dataclasses.make_dataclass("TrainConfig", [("warmup_episodes", int, 7)], bases=(TrainConfig,),
                                          frozen=True)
    extended.__doc__ = doc
    return extended


@pytest.fixture
def captured(monkeypatch):
    """The config `qlearn train` would run, instead of running it."""
    seen = {}

    def fake_run(config, *args, **kwargs):
        seen["config"] = config
        return {"captured": True}
    monkeypatch.setattr(train_cli, "run_training", fake_run)
    return seen


def test_a_field_added_to_the_config_shows_up_in_help_and_reaches_the_config(monkeypatch, captured):
    monkeypatch.setattr(_api, "train_config_class", extended_config)
    shown = runner.invoke(app, ["train", "--help"], env={"COLUMNS": "200"})
    assert shown.exit_code == 0, shown.output
    assert "--warmup-episodes" in shown.output
    assert "Episodes of uniformly random actions before learning starts. (default 7)" in shown.output
    done = runner.invoke(app, ["train", "Taxi-v4", "--warmup-episodes", "3", "--json"])
    assert done.exit_code == 0, done.output
    assert captured["config"].warmup_episodes == 3 and json.loads(done.output) == {"captured": True}
    tuned = runner.invoke(app, ["tune", "--help"], env={"COLUMNS": "200"})
    assert "--warmup-episodes" in tuned.output


def train_config(captured, *args):
    done = runner.invoke(app, ["train", *args, "--json"])
    assert done.exit_code == 0, done.output
    return captured["config"]


def test_old_spellings_grids_and_wrappers(captured):
    config = train_config(captured, "FrozenLake-v1", "--alpha", "0.1,0.5", "--gamma", "0.99", "--seeds", "2")
    assert config.alpha == [0.1, 0.5] and config.gamma == 0.99 and config.seeds == 2 and config.dqn is None
    config = train_config(captured, "CartPole-v1", "--algo", "dqn", "--per", "--no-double", "--hidden", "32,16",
                          "--discretize", "6,6,12,12")
    assert config.dqn.prioritized and not config.dqn.double and config.dqn.hidden == (32, 16)
    assert config.wrappers == [{"kind": "discretize", "bins": [6, 6, 12, 12]}]


def test_a_preset_fills_only_what_the_flags_leave_out(captured):
    config = train_config(captured, "CartPole-v1", "--algo", "dqn")  # the env's tuned preset
    assert config.preset == "cartpole" and config.dqn.n_step == 3 and config.eval_every == 2500
    config = train_config(captured, "CartPole-v1", "--algo", "dqn", "--preset", "book-ch6", "--epsilon-decay", "0.9",
                          "--episodes", "50", "--hidden", "8")
    assert config.preset == "book-ch6" and config.epsilon_decay == 0.9 and config.episodes == 50
    assert config.dqn.hidden == (8,) and config.dqn.loss == "mse" and config.gamma == 1.0
    config = train_config(captured, "CartPole-v1", "--algo", "dqn", "--learning-rate", "0.01")  # no preset
    assert config.preset is None and config.gamma == 0.99 and config.steps == 100_000


def test_a_book_preset_works_with_every_algo_it_names_and_refuses_others_in_one_sentence(captured):
    config = train_config(captured, "Taxi-v4", "--preset", "book-ch4", "--algo", "sarsa", "--episodes", "300")
    assert (config.algo, config.preset) == ("sarsa", "book-ch4")
    assert (config.gamma, config.alpha, config.epsilon) == (0.1, 0.1, 0.1)
    assert config.episodes == 300 and config.dqn is None
    config = train_config(captured, "Taxi-v4", "--preset", "book-ch5", "--algo", "q-network")
    assert (config.gamma, config.epsilon, config.episodes, config.dqn.loss) == (0.7, 0.2, 2000, "sum-squares")
    refused = runner.invoke(app, ["train", "Taxi-v4", "--preset", "book-ch6", "--algo", "sarsa"])
    assert refused.exit_code == 2 and "Traceback" not in refused.output
    assert "Preset 'book-ch6' is for dqn, not sarsa; use --algo dqn with it, or another preset." in refused.output


def test_help_keeps_the_panels_and_shows_defaults_in_parentheses():
    shown = runner.invoke(app, ["train", "--help"], env={"COLUMNS": "200"})
    for panel in (PANEL, PQN_PANEL, CONTINUOUS_PANEL, WRAPPERS_PANEL):
        assert panel in shown.output, panel
    assert "(default 0.9; dqn 0.99)" in shown.output and "(default 64,64)" in shown.output
    assert "--per" in shown.output and "--no-double" in shown.output and "qlearn[track]" in shown.output


def test_deep_flags_without_a_deep_algo_are_refused(captured):
    done = runner.invoke(app, ["train", "Taxi-v4", "--per", "--steps", "100"])
    assert done.exit_code == 2 and "--steps, --per apply to deep agents" in done.output
    assert "config" not in captured


def test_tune_takes_a_tabular_preset_under_its_flags_and_grid(monkeypatch):
    seen = {}

    class Tuning:  # records the settings tune would search with, then stops the command
        parse_grid = staticmethod(lambda grid: {"alpha": [0.1, 0.5]})

        @staticmethod
        def tune(env, algo, space, **settings):
            seen.update(settings)
            raise typer.Exit(0)

    monkeypatch.setattr(_api, "tune_module", lambda: Tuning)
    runner.invoke(app, ["tune", "Taxi-v4", "--algo", "sarsa", "--preset", "book-ch4", "--grid", "alpha=0.1,0.5",
                        "--seeds", "2"])
    # the preset's gamma and epsilon and its 10,000 episodes; alpha is searched, seeds given
    assert (seen["gamma"], seen["epsilon"], seen["episodes"], seen["seeds"]) == (0.1, 0.1, 10_000, 2)
    assert "alpha" not in seen
