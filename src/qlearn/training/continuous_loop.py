"""The actor-critic kind's hooks (TD3, SAC): what differs from the DQN's deep kind.

The compiled loop is the DQN's (`qlearn.training.deep_loop`: `train_frequency` env steps of
`num_envs` envs, then `gradient_steps` gradient steps, one `lax.scan` per block, lanes vmapped),
which reads the agent's `act_noise_shape` to hand `act` one uniform per action dimension and to
start a lane with float actions [E, A]. The host loop for Gymnasium envs is the DQN's too
(`qlearn.training.host_deep_loop`). What is the actor-critics' own is here: how an agent is built
from a config, the per-chunk numbers, and the networks in the run folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import numpy as np

import qlearn.agents.dqn as dqn_lib
from qlearn.agents.actor_critic import ActorCriticAgent, check_memory
from qlearn.errors import QlearnError
from qlearn.runs.files import write_json
from qlearn.runs.storage import atomic_write


def build_agent(config, point: dict[str, Any], epsilon, spec=None, network=None) -> ActorCriticAgent:
    """The TD3 or SAC agent of one grid point (its numeric `dqn` fields as the point gives them;
    `epsilon` unused: an actor-critic explores with its own noise)."""
    del epsilon
    if network is not None:
        raise QlearnError(f"{config.algo} builds its own actor and twin critics from --hidden; a network of your own "
                          "is for --algo dqn.")
    return ActorCriticAgent(config=dqn_lib.point_config(config.dqn_config(), point),
                            continuous=config.continuous_config(), spec=spec, gamma=point["gamma"], rule=config.algo)


def lane_stats(before, after) -> dict[str, jax.Array]:
    """Per-chunk numbers of one lane: counters, the latest critic and actor losses, SAC's alpha."""
    del before
    return {"step": after.step, "episode": after.episode, "loss": after.loss, "actor_loss": after.actor_loss,
            "temperature": jax.numpy.exp(after.log_temperature)}


def checked_parts(states) -> dict:
    """The numbers that must stay finite: the losses and every parameter (the best are kept of these)."""
    return {"loss": (states.loss, states.actor_loss), "parameters": states.params}


def check_lanes_memory(agents, spec, lanes: int) -> None:
    del spec
    check_memory(agents[0], lanes=lanes)


def divergence_hint(config) -> str:
    from qlearn.divergence import learning_rate_hint

    return learning_rate_hint("--learning-rate", config.dqn_config().learning_rate)


def no_fraction(config, point: dict) -> float:
    return 0.0


def no_options(config, points: list) -> dict:
    return {}


def save_networks(result, path: Path) -> None:
    """params_final/params_best.msgpack ({"actor", "critic"} parameters, lanes stacked) and
    network.json (what they are: the config rebuilds them)."""
    from flax import serialization

    final = jax.tree.map(np.asarray, result.agent_states.params)
    best = final if result.best_params is None else jax.tree.map(np.asarray, result.best_params)
    for name, params in (("final", final), ("best", best)):
        atomic_write(path / f"params_{name}.msgpack", lambda f, p=params: f.write(serialization.to_bytes(p)), mode="wb")
    agent = result.agent
    write_json(path / "network.json", {
        "network": {"kind": f"{agent.rule}-actor-critic", "hidden": list(agent.config.hidden),
                    "action_dim": agent.action_dim},
        "n_lanes": result.n_lanes, "obs_shape": list(agent.spec.obs_shape), "encoding": "float32",
        "action_low": list(agent.spec.action_low), "action_high": list(agent.spec.action_high),
        "params_best_return": None if result.best_return is None else result.best_return.astype(float).tolist(),
        "format": "flax.serialization.to_bytes of {'actor': ..., 'critic': ...}, every leaf with a leading lane axis",
    })


def no_network(path, spec=None) -> None:
    """None: an actor-critic's networks are rebuilt from the run's config."""
    return None
