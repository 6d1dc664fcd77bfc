"""An agent's learned state in a run folder, per kind (the `save_state` / `load_state` hooks of
`qlearn.training.kinds`):

    tabular   qtable.npy [L, S, A] (Double Q also qtable_a.npy and qtable_b.npy)
    deep      params_best.msgpack, params_final.msgpack (Flax serialization, lanes stacked) and
              network.json (what rebuilds the network)
    random    nothing: it learns nothing

Loading returns `(agent_states, qtable, params_file)`: the states filled into `template` (fresh
states of the run's config), the [L, S, A] table each lane acts on (None for a network on Box
observations) and the parameter file read (None for a Q-table).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from qlearn.errors import QlearnError
from qlearn.runs.files import write_json, write_npy
from qlearn.runs.safe_files import read_json, read_msgpack, read_npy
from qlearn.runs.storage import atomic_write


# -- tabular ---------------------------------------------------------------------------------------
def save_qtables(result, path: Path) -> None:
    """qtable.npy: the values each lane acts on (and Double Q's two tables)."""
    states = result.agent_states
    write_npy(path / "qtable.npy", np.asarray(states.values()))
    if states.q2 is not None:
        write_npy(path / "qtable_a.npy", np.asarray(states.q))
        write_npy(path / "qtable_b.npy", np.asarray(states.q2))


def load_qtables(path: Path, template, agents, env, params: str = "best"):
    """The Q-tables of a finished tabular run, checked against the config's shapes."""
    del agents, env, params
    if not (path / "qtable.npy").is_file():
        raise QlearnError(f"{path} has no qtable.npy; the run did not finish (resume it with --resume).")
    shape = tuple(template.q.shape)
    read = lambda name: read_npy(path / name, dtype_kinds="f", shape=shape, finite=True, what="Q-table")  # noqa: E731
    qtable = read("qtable.npy")
    q = read("qtable_a.npy") if template.q2 is not None else qtable
    q2 = read("qtable_b.npy") if template.q2 is not None else None
    states = template.replace(q=jnp.asarray(q), q2=None if q2 is None else jnp.asarray(q2))
    return states, qtable, None


# -- random ----------------------------------------------------------------------------------------
def save_nothing(result, path: Path) -> None:
    """The random agent learns nothing, so nothing is saved."""
    del result, path


def load_nothing(path: Path, template, agents, env, params: str = "best"):
    """The random agent's fresh states (it has no table)."""
    del path, agents, env, params
    return template, None, None


# -- deep ------------------------------------------------------------------------------------------
def save_network(result, path: Path) -> None:
    """params_final/params_best.msgpack (Flax serialization, lanes stacked) and network.json."""
    from flax import serialization

    from qlearn.agents.networks import network_config

    final = jax.tree.map(np.asarray, result.agent_states.params)
    atomic_write(path / "params_final.msgpack", lambda f: f.write(serialization.to_bytes(final)), mode="wb")
    best = final if result.best_params is None else jax.tree.map(np.asarray, result.best_params)
    atomic_write(path / "params_best.msgpack", lambda f: f.write(serialization.to_bytes(best)), mode="wb")
    agent = result.agent
    write_json(path / "network.json", {
        "network": network_config(agent.network), "n_lanes": result.n_lanes,
        "obs_shape": list(agent.spec.obs_shape),
        "encoding": "one-hot" if agent.spec.n_states is not None else "float32",
        "n_states": agent.spec.n_states, "n_actions": agent.spec.n_actions,
        "params_best_return": None if result.best_return is None else result.best_return.astype(float).tolist(),
        "format": "flax.serialization.to_bytes of the parameter pytree, every leaf with a leading lane axis",
    })


def load_network(path: Path, template, agents, env, params: str = "best"):
    """The `params` ("best" or "final") network parameters of a deep run, and its Q-table on a
    tabular env."""
    params_file = f"params_{params}.msgpack"
    states = template.replace(params=read_params(path / params_file, template.params))
    table = None
    if env.spec.n_states is not None:
        table = np.asarray(jax.vmap(agents[0].q_table)(states))
    return states, table, params_file


def saved_network(path: Path, spec=None):
    """The built-in network network.json describes (for the env `spec` when given: its actions)."""
    from qlearn.agents.conv_networks import MINATAR_CNN_KIND, NATURE_CNN_KIND, build_minatar_cnn, build_nature_cnn
    from qlearn.agents.networks import build_network

    info_path = path / "network.json"
    if not info_path.is_file():
        raise QlearnError(f"{path} has no network.json; the run did not finish (resume it with --resume).")
    info = read_json(info_path, max_bytes=1 << 20, what="network description", expect=dict)
    described = info.get("network")
    if described is None:
        raise QlearnError(f"{info_path} says the run trained a network of the user's own; pass it again: "
                          "qlearn.load(path, network=...).")
    if not _is_network_description(described):
        raise QlearnError(f"The network description {info_path} does not describe a network qlearn builds (it needs "
                          "a kind, n_actions and a list of hidden layer sizes, all positive whole numbers); "
                          "the run folder is damaged.")
    if spec is not None and described["n_actions"] != spec.n_actions:
        raise QlearnError(f"The network description {info_path} has {described['n_actions']:,} actions, but the run's "
                          f"env {spec.id} has {spec.n_actions}; the run folder is damaged.")
    if described["kind"] == MINATAR_CNN_KIND:  # conv branch
        return build_minatar_cnn(described)
    if described["kind"] == NATURE_CNN_KIND:
        return build_nature_cnn(described)
    distributional = None
    if described["kind"] in ("c51", "qr"):
        distributional = {name: described[name] for name in ("kind", "atoms", "v_min", "v_max")}
    return build_network(described["n_actions"], tuple(described.get("hidden", ())), described.get("dueling", False),
                         linear=described["kind"] == "linear", layer_norm=described.get("layer_norm", False),
                         distributional=distributional)


def _is_network_description(described) -> bool:
    """Whether network.json's "network" has the types `network_config` writes (sizes are checked
    against memory when the agent is built)."""
    def count(value) -> bool:
        return isinstance(value, int) and not isinstance(value, bool) and value >= 1

    hidden = described.get("hidden", []) if isinstance(described, dict) else None
    layers = isinstance(hidden, list) and all(count(units) for units in hidden)
    if not isinstance(described, dict):
        return False
    number = lambda value: isinstance(value, (int, float)) and not isinstance(value, bool)  # noqa: E731
    conv = described.get("kind") == "minatar-cnn" and count(described.get("filters"))
    head = conv or described.get("kind") in ("linear", "mlp", "nature-cnn") or (
        described.get("kind") in ("c51", "qr") and count(described.get("atoms")) and described["atoms"] >= 2
        and number(described.get("v_min")) and number(described.get("v_max")))
    return (head and count(described.get("n_actions")) and layers and (described["kind"] in ("linear", "nature-cnn") or len(hidden) >= 1)
            and isinstance(described.get("dueling", False), bool) and isinstance(described.get("layer_norm", False), bool))


def read_params(path: Path, template):
    """Parameters from a Flax-serialized file, in the structure (and shapes) of `template`, checked
    (`qlearn.runs.safe_files.read_msgpack`: size, structure, shapes, finite numbers)."""
    if not path.is_file():
        raise QlearnError(f"{path.parent} has no {path.name}; the run did not finish (resume it with --resume).")
    restored = read_msgpack(path, template=template, what="parameter file")
    return jax.tree.map(jnp.asarray, restored)
