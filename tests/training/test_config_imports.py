"""The configs and the run records read without JAX, and each config field is documented (the
CLI's help text comes from the `Attributes:` lines)."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"
HEAVY = ("jax", "flax", "optax", "pandas", "matplotlib")

# `qlearn/__init__.py` may load the public API eagerly; these modules must not need it, so the
# package is stood in by a bare module with the right path (what a lazy __init__ amounts to).
PROBE = """
import json, sys, types
package = types.ModuleType("qlearn")
package.__path__ = [{path!r}]
sys.modules["qlearn"] = package
import qlearn.training.config, qlearn.agents.dqn_config, qlearn.agents.algos, qlearn.runs
from qlearn.training.config import TrainConfig, validate
config = TrainConfig.from_dict(TrainConfig(algo="dqn", alpha=[0.1, 0.5]).to_dict())
validate(config)
qlearn.runs.list_runs({root!r})
print(json.dumps([m for m in {heavy!r} if m in sys.modules]))
"""


def test_configs_and_run_listing_import_no_heavy_library(tmp_path):
    code = PROBE.format(path=str(SRC / "qlearn"), root=str(tmp_path), heavy=HEAVY)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == []


def _documented(cls) -> set[str]:
    attributes = cls.__doc__.split("Attributes:")[1]
    return {name for line in attributes.splitlines()
            for name in re.findall(r"^\s{8}([a-z_]+(?:, [a-z_]+)*):", line) for name in name.split(", ")}


@pytest.mark.parametrize("path", ["qlearn.training.config.TrainConfig", "qlearn.agents.dqn_config.DQNConfig"])
def test_every_config_field_has_an_attributes_line(path):
    import importlib

    module, name = path.rsplit(".", 1)
    cls = getattr(importlib.import_module(module), name)
    fields = {field.name for field in dataclasses.fields(cls)}
    assert fields <= _documented(cls), sorted(fields - _documented(cls))


def test_dqn_config_keeps_its_old_home():
    from qlearn.agents import dqn, dqn_config

    assert dqn.DQNConfig is dqn_config.DQNConfig and dqn.q_network_config is dqn_config.q_network_config


def test_dqn_given_as_a_dict_updates_the_algos_defaults():
    from qlearn.agents.dqn_config import DQNConfig, q_network_config
    from qlearn.errors import QlearnError
    from qlearn.training.config import TrainConfig

    assert TrainConfig(algo="dqn", dqn={"buffer_size": 2000}).dqn == DQNConfig(buffer_size=2000)
    assert TrainConfig(algo="q-network", dqn={"learning_rate": 0.5}).dqn == q_network_config(learning_rate=0.5)
    with pytest.raises(QlearnError, match=r"dqn got unknown field\(s\) buffer, lr; the DQNConfig fields are hidden, "
                                          r"dueling, .*buffer_size"):
        TrainConfig(algo="dqn", dqn={"buffer": 2000, "lr": 1e-3})
