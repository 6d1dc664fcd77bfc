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

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from qlearn.errors import QlearnError
from qlearn.files import atomic_write, write_json, write_npy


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
    try:
        qtable = np.load(path / "qtable.npy", allow_pickle=False)
        q = np.load(path / "qtable_a.npy") if template.q2 is not None else qtable
        q2 = np.load(path / "qtable_b.npy") if template.q2 is not None else None
    except (OSError, ValueError) as error:
        raise QlearnError(f"The Q-table in {path} is unreadable ({error}).") from None
    if q.shape != template.q.shape:
        raise QlearnError(f"qtable.npy in {path} has shape {q.shape}, the config needs {template.q.shape}.")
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


def saved_network(path: Path):
    """The built-in network network.json describes."""
    from qlearn.agents.networks import build_network

    info_path = path / "network.json"
    if not info_path.is_file():
        raise QlearnError(f"{path} has no network.json; the run did not finish (resume it with --resume).")
    info = json.loads(info_path.read_text())
    described = info.get("network")
    if described is None:
        raise QlearnError(f"{path} trained a network of the user's own; pass it again: qlearn.load(path, network=...).")
    return build_network(described["n_actions"], described.get("hidden", ()), described.get("dueling", False),
                         linear=described["kind"] == "linear")


def read_params(path: Path, template):
    """Parameters from a Flax-serialized file, in the structure (and shapes) of `template`."""
    from flax import serialization

    if not path.is_file():
        raise QlearnError(f"{path.parent} has no {path.name}; the run did not finish (resume it with --resume).")
    try:
        restored = serialization.from_bytes(jax.tree.map(np.asarray, template), path.read_bytes())
    except (ValueError, KeyError, TypeError) as error:
        raise QlearnError(f"{path} is unreadable or does not match the run's network ({error}).") from None
    mismatched = [a.shape != b.shape for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(template))]
    if any(mismatched):
        raise QlearnError(f"{path} holds parameters of other shapes than the run's network; was it copied from another run?")
    return jax.tree.map(jnp.asarray, restored)
