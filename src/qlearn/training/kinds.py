"""Agent kinds: what the training loops, the run folder and the summary do differently for a tabular
agent, the random baseline and a deep agent, as one table of hooks chosen once from the config.

    kind = kind_of(config)
    kind.structures(...)        one config per program of a grid over the agent's structure
    kind.build_agent(...)       the agent of one grid point
    kind.lane_numbers(...)      the lanes' numbers, inputs of one compiled init (deep)
    kind.start_lane(...)        env state, obs, first action, running totals of a fresh lane
    kind.make_block(...)        one block of the compiled program (native envs)
    kind.train_host(...)        the whole host loop (Gymnasium envs)
    kind.lane_stats(...)        a lane's per-chunk numbers (epsilon, max |dQ|, loss)
    kind.summariser(...)        after each chunk: the early stop (and a deep agent's greedy
                                evaluations, best parameters and solved records)
    kind.save_state / load_state   the agent on disk: qtable.npy, or params msgpack + network.json
    kind.checked_parts(...)     the numbers that must stay finite (divergence), by name

No class hierarchy: a kind is a frozen dataclass of functions, so adding one is one more table.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

from qlearn.agents.algos import CONTINUOUS_ALGOS, DEEP_ALGOS
from qlearn.training.config import BLOCK_STEPS, TrainConfig


@dataclasses.dataclass(frozen=True)
class AgentKind:
    """The hooks of one kind of agent (see the module docstring).

    Attributes:
        name: "tabular", "random", "deep" or "continuous" (TD3, SAC).
        needs_table: the agent learns a Q-table, so the env's observations must be discrete.
        structures: `(config) -> list[TrainConfig] | None` one config per combination of the
            structural fields a grid lists (a deep agent's layer sizes, ...): their lanes cannot
            stack, so each trains as a program of its own; None when the grid is one program.
        exploration_fraction: `(config, point) -> float` share of a step budget over which epsilon
            falls linearly when no decay is given (0: no fall).
        program_options: `(config, points) -> dict` keyword arguments `build_agent` gives every
            point's agent alike, so that they all make the same program (a deep agent's n-step
            window over a grid of n_step).
        build_agent: `(config, point, epsilon, spec, network, **program_options) -> agent` of one
            grid point.
        lane_numbers: `(config, agents) -> [L] pytree | None` the lanes' numeric hyperparameters
            (grid point major), the inputs of ONE compiled init that starts every lane: a network's
            init is many small ops, and a jit per point cost seconds. None: the agent states are
            made per grid point, uncompiled, and stacked.
        start_lane: `(env, agent, agent_state, params, reset_key, act_key) -> (env_state, obs,
            action, episode_totals)` of a lane at the start of training.
        block_steps: `(agent) -> int` env steps of one block of the compiled program.
        make_block: `(env, agent, episodes, steps) -> run_block(lane, params) -> lane`.
        chunk_length: `(config) -> int` env steps per lane of a full chunk.
        lane_stats: `(agent_state_before, agent_state_after) -> dict` per-chunk numbers of a lane.
        summariser: `(config, spec, returns) -> summarise(result) -> bool` called after
            each chunk; True stops training. `returns` is a zero-argument factory of the greedy
            evaluation function `(states [L]) -> [L, episodes]` returns (built only if used).
        train_host: `(config, env, points, agents, on_chunk) -> TrainResult` on a Gymnasium env.
        save_state: `(result, path)` writes the agent's learned state into the run folder.
        load_state: `(path, template, agents, env, params) -> (states, qtable, params_file)`.
        saved_network: `(path, spec) -> network or None` the network a saved run needs rebuilt first
            (checked against the env's `spec`).
        summary_extras: `(config, result) -> dict` the kind's extra keys in summary.json.
        checked_parts: `(agent_states [L]) -> {name: pytree [L, ...]}` the numbers that stop
            training when one is not finite ("Q-values"; a network's "loss" and "parameters",
            whose "parameters" are also what a deep run keeps the best of).
        divergence_hint: `(config) -> str` the remedy the divergence sentence ends with.
        check_memory: `(agents, spec, lanes)` refuses, in one sentence, agents whose `lanes`
            states cannot fit in memory (a deep agent's replay buffers and networks).
    """

    name: str
    needs_table: bool
    structures: Callable[[TrainConfig], Any]
    exploration_fraction: Callable[[TrainConfig, dict], float]
    program_options: Callable[[TrainConfig, list], dict]
    build_agent: Callable[..., Any]
    lane_numbers: Callable[[TrainConfig, list], Any]
    start_lane: Callable[..., tuple]
    block_steps: Callable[[Any], int]
    make_block: Callable[..., Callable]
    chunk_length: Callable[[TrainConfig], int]
    lane_stats: Callable[[Any, Any], dict]
    summariser: Callable[..., Callable]
    train_host: Callable[..., Any]
    save_state: Callable[..., None]
    load_state: Callable[..., tuple]
    saved_network: Callable[..., Any]
    summary_extras: Callable[..., dict]
    checked_parts: Callable[[Any], dict]
    divergence_hint: Callable[[TrainConfig], str]
    check_memory: Callable[..., None]


def _one_program(config: TrainConfig) -> None:
    return None


def _no_fraction(config: TrainConfig, point: dict) -> float:
    return 0.0


def _no_options(config: TrainConfig, points: list) -> dict:
    return {}


def _no_numbers(config: TrainConfig, agents: list) -> None:
    return None


def _chunk_steps(config: TrainConfig) -> int:
    return config.chunk_steps


def _no_network(path, spec=None) -> None:
    return None


def _no_extras(config: TrainConfig, result) -> dict:
    return {}


def _q_values(states) -> dict:
    return {"Q-values": (states.q, states.q2)}


def _nothing_checked(states) -> dict:
    return {}


def _network_numbers(states) -> dict:
    return {"loss": states.loss, "parameters": states.params}


def _no_memory_check(agents, spec, lanes: int) -> None:
    """A Q-table's size is the env's (checked where the env is made)."""


def _network_memory(agents, spec, lanes: int) -> None:
    from qlearn.agents.memory import check_dqn_memory

    check_dqn_memory(agents[0].config, spec, agents[0].network, lanes=lanes)


def _tabular_hint(config: TrainConfig) -> str:
    return "check the env's rewards, --initial-q and --gamma"


def _learning_rate_hint(config: TrainConfig) -> str:
    from qlearn.divergence import learning_rate_hint

    return learning_rate_hint("--learning-rate", config.dqn_config().learning_rate)


def _tabular_kind(name: str, needs_table: bool) -> AgentKind:
    import qlearn.training.agent_files as agent_files
    import qlearn.training.tabular_loop as tabular_loop
    from qlearn.training.host_loop import train_host
    from qlearn.training.lanes import target_return_reached

    return AgentKind(
        name=name, needs_table=needs_table, structures=_one_program, exploration_fraction=_no_fraction,
        program_options=_no_options, build_agent=tabular_loop.build_agent, lane_numbers=_no_numbers,
        start_lane=tabular_loop.start_lane,
        block_steps=lambda agent: BLOCK_STEPS, make_block=tabular_loop.make_block, chunk_length=_chunk_steps,
        lane_stats=tabular_loop.lane_stats if needs_table else tabular_loop.counter_stats,
        summariser=target_return_reached, train_host=train_host,
        save_state=agent_files.save_qtables if needs_table else agent_files.save_nothing,
        load_state=agent_files.load_qtables if needs_table else agent_files.load_nothing,
        saved_network=_no_network, summary_extras=_no_extras,
        checked_parts=_q_values if needs_table else _nothing_checked, divergence_hint=_tabular_hint,
        check_memory=_no_memory_check)


def _deep_kind() -> AgentKind:
    import qlearn.training.agent_files as agent_files
    import qlearn.training.deep_loop as deep_loop
    from qlearn.training.greedy_evaluations import GreedyEvaluations
    from qlearn.training.host_deep_loop import train_host_deep

    return AgentKind(
        name="deep", needs_table=False, structures=deep_loop.structures,
        exploration_fraction=deep_loop.exploration_fraction, program_options=deep_loop.program_options,
        build_agent=deep_loop.build_agent, lane_numbers=deep_loop.lane_numbers,
        start_lane=deep_loop.start_lane, block_steps=deep_loop.block_steps,
        make_block=deep_loop.make_block, chunk_length=deep_loop.chunk_length, lane_stats=deep_loop.lane_stats,
        summariser=GreedyEvaluations, train_host=train_host_deep,
        save_state=agent_files.save_network, load_state=agent_files.load_network,
        saved_network=agent_files.saved_network, summary_extras=deep_loop.summary_extras,
        checked_parts=_network_numbers, divergence_hint=_learning_rate_hint, check_memory=_network_memory)


def _continuous_kind() -> AgentKind:
    """TD3 and SAC: the deep kind's loops, host loop and greedy evaluations; their own agents,
    stats, files and checks."""
    import qlearn.training.continuous_loop as continuous

    return dataclasses.replace(
        _deep_kind(), name="continuous", exploration_fraction=continuous.no_fraction,
        program_options=continuous.no_options, build_agent=continuous.build_agent, lane_stats=continuous.lane_stats,
        save_state=continuous.save_networks, saved_network=continuous.no_network,
        checked_parts=continuous.checked_parts, divergence_hint=continuous.divergence_hint,
        check_memory=continuous.check_lanes_memory)


_MAKERS = {"deep": _deep_kind, "continuous": _continuous_kind}
_KINDS: dict[str, AgentKind] = {}


def kind_of(config: TrainConfig) -> AgentKind:
    """The agent kind of `config.algo` (built once per process)."""
    name = ("continuous" if config.algo in CONTINUOUS_ALGOS else "deep" if config.algo in DEEP_ALGOS
            else "random" if config.algo == "random" else "tabular")
    if name not in _KINDS:
        make = _MAKERS.get(name, lambda: _tabular_kind(name, needs_table=name == "tabular"))
        _KINDS[name] = make()
    return _KINDS[name]
