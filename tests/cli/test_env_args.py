"""`--env-arg KEY=VALUE`: values typed from the env's signature; a malformed map is one sentence."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from qlearn.cli import app
from qlearn.cli.env_args import parse_env_args
from qlearn.errors import QlearnError


def test_values_take_the_type_of_the_env_option():
    parsed = parse_env_args("FrozenLake-v1", ["is_slippery=false", "desc=SF,HG", "max_episode_steps=50"])
    assert parsed == {"is_slippery": False, "desc": ["SF", "HG"], "max_episode_steps": 50}
    assert parse_env_args("FrozenLake-v1", ['desc=["SF", "HG"]'])["desc"] == ["SF", "HG"]
    assert parse_env_args("FrozenLake-v1", ["desc=('SF', 'HG')"])["desc"] == ["SF", "HG"]


@pytest.mark.parametrize("text", ["desc=(", 'desc=["SF"', "desc=[1, 2]", "desc=(lambda: 1)"])
def test_a_malformed_map_is_one_sentence(text):
    with pytest.raises(QlearnError) as error:
        parse_env_args("FrozenLake-v1", [text])
    message = str(error.value)
    assert message.startswith(f"--env-arg {text} is not a list of map rows") and message.endswith(".")
    assert "desc=SFFF,FHFH,FFFH,HFFG" in message


def test_the_command_line_refuses_it_without_a_traceback():
    done = CliRunner().invoke(app, ["train", "FrozenLake-v1", "--env-arg", "desc=(", "--episodes", "10"])
    assert done.exit_code == 2
    assert "is not a list of map rows" in done.output and "Traceback" not in done.output
    assert not isinstance(done.exception, SyntaxError)


def test_one_discretize_count_bins_every_dimension_of_a_host_env():
    from qlearn.cli.deep import wrappers_from_flags
    from qlearn.training.build import make_env
    from qlearn.training.config import TrainConfig

    wrappers = wrappers_from_flags("4", 3)
    assert wrappers == [{"kind": "discretize", "bins": 4}, {"kind": "discrete_actions", "n": 3}]
    env = make_env(TrainConfig(env="MountainCarContinuous-v0", wrappers=wrappers))  # 2-D observations
    assert env.spec.n_states == 16 and env.spec.n_actions == 3 and env.wrapper_configs()[0]["bins"] == [4, 4]
    assert wrappers_from_flags("6,6,12,12", None)[0]["bins"] == [6, 6, 12, 12]
