"""The training wing: from a config to trained lanes (`train`) and to a run folder (`run`).

One module per stage, in the order the data flows:

    config.py          TrainConfig, its validation and grid (no JAX)
    build.py           the env, grid points and agents of a config
    kinds.py           the agent kinds (tabular, random, deep): one table of hooks each
    lanes.py           Lane, the whole state of one grid point x seed; how lanes start
    tabular_loop.py    the tabular agents' compiled step and block
    deep_loop.py       the deep agents' compiled iteration and block
    chunks.py          blocks -> one compiled chunk; lanes split across devices
    greedy_evaluations.py   deep agents' evaluations during training (best params, solved)
    host_envs.py  host_loop.py  host_deep_loop.py   the same agents on Gymnasium envs
    result.py          TrainResult
    driver.py          train()
    agent_files.py     an agent's state in a run folder (qtable.npy, params msgpack)
    runner.py          run(): train into a run folder with checkpoints, resume, Ctrl-C, trackers

Names are loaded on first use (PEP 562), so `qlearn.training.config` imports without JAX.
"""

from __future__ import annotations

from qlearn._lazy import homes_of, lazy_names

# module -> the names it defines (whole module names: the import-graph test reads them).
_MODULES = {
    "qlearn.training.config": ("TrainConfig", "GRID_PARAMS", "METRIC_COLUMNS", "BLOCK_STEPS", "validate",
                               "schedule_to_dict", "schedule_from_dict"),
    "qlearn.training.build": ("make_env", "unwrap", "prepare", "agent_for", "epsilon_schedule", "resolve_config"),
    "qlearn.training.kinds": ("AgentKind", "kind_of"),
    "qlearn.training.lanes": ("Lane", "initial_lanes", "initial_agent_states", "recent_mean_return"),
    "qlearn.training.result": ("TrainResult",),
    "qlearn.training.greedy_evaluations": ("GreedyEvaluations",),
    "qlearn.training.driver": ("train",),
    "qlearn.training.runner": ("run", "Run", "RunSummary"),
}
_HOMES = homes_of(_MODULES)
__getattr__, __dir__ = lazy_names(__name__, _HOMES)


__all__ = sorted(_HOMES)
