"""From a config to the things that train: the env (with its wrappers), the grid points and their agents."""

from __future__ import annotations

import dataclasses
from typing import Any

from qlearn.agents.continuous_config import ContinuousConfig
from qlearn.agents.dqn_config import DQNConfig
from qlearn.errors import QlearnError
from qlearn.training.config import METRIC_COLUMNS, TrainConfig, is_schedule, validate
from qlearn.training.kinds import kind_of

CONTINUOUS_FIELDS = frozenset(f.name for f in dataclasses.fields(ContinuousConfig))


def make_env(config: TrainConfig):
    """The env of `config`: `make(env, **env_kwargs)`, then its wrappers in order."""
    from qlearn.envs import make

    env = make(config.env, **config.env_kwargs)
    if config.wrappers:
        from qlearn.envs import wrappers

        for wrapper in config.wrappers:
            env = wrappers.from_config(env, wrapper)
    return env


def unwrap(env):
    """(the innermost env, the configs of the wrappers around it, innermost first); a host env's
    wrappers are layers of its own (`HostEnv.wrapper_configs`), its innermost env its `base`."""
    configs = []
    while hasattr(env, "wrapper_config"):
        configs.insert(0, env.wrapper_config())
        env = env.env
    if getattr(env, "is_host", False):
        return type(env)(env.base), env.wrapper_configs()
    return env, configs


def epsilon_schedule(config: TrainConfig, point: dict[str, Any], fraction: float = 0.0):
    """The grid point's exploration rate: a schedule as given; a per-episode decay; a linear fall
    over `fraction` of the step budget (a deep agent's `exploration_fraction`); else a constant."""
    from qlearn.schedules import exponential, linear

    epsilon = point["epsilon"]
    if is_schedule(epsilon):
        return epsilon
    if point["epsilon_decay"] is not None:
        return exponential(epsilon, point["epsilon_decay"], end=point["epsilon_min"], per="episode")
    if config.steps is not None and fraction > 0:
        return linear(epsilon, point["epsilon_min"], max(1.0, fraction * config.steps))
    return epsilon


def agent_for(config: TrainConfig, point: dict[str, Any], spec=None, network=None,
              shared: dict[str, Any] | None = None):
    """The agent of one grid point (`spec`: the env's, needed by deep agents; `network`: a user's
    own Flax module or `KerasQNetwork` instead of the built-in one; `shared`: the kind's
    `program_options` of the whole grid, else of this point alone)."""
    kind = kind_of(config)
    epsilon = epsilon_schedule(config, point, kind.exploration_fraction(config, point))
    shared = kind.program_options(config, [point]) if shared is None else shared
    return kind.build_agent(config, point, epsilon, spec, network, **shared)


def prepare(config: TrainConfig, env=None, points: list[dict[str, Any]] | None = None, network=None):
    """Validate `config` and build its env, grid points (`config.grid()` unless given) and agents
    (`network`: a deep agent's own network instead of the built-in one)."""
    validate(config)
    if env is None:
        env = make_env(config)
    spec = env.spec
    if spec.n_actions is None and kind_of(config).name != "continuous":
        raise unusable_actions(spec, config.algo)
    if not spec.is_tabular and kind_of(config).needs_table:
        raise QlearnError(
            f"{spec.id} has a continuous observation space {spec.obs_shape} and {config.algo} needs a "
            "Q-table over discrete states; bin it with --discretize BINS (qlearn.envs.wrappers.discretize), "
            "or use a deep Q-network (--algo dqn).")
    points = config.grid() if points is None else points
    if not points:
        raise QlearnError("The grid has no points: a hyperparameter is an empty list; give it at least one value.")
    check_metrics_memory(config, len(points))
    shared = kind_of(config).program_options(config, points)  # every point's agent makes the same program
    agents = [agent_for(config, point, spec, network, shared) for point in points]
    kind_of(config).check_memory(agents, spec, config.seeds * len(points))
    return env, points, agents


def unusable_actions(spec, algo: str) -> QlearnError:
    """The sentence for an env whose actions are not one of finitely many (`spec.n_actions` None)."""
    if spec.action_shape:
        from qlearn.envs.binning import continuous_action_refusal

        return continuous_action_refusal(spec, algo)
    return QlearnError(f"{spec.id}'s actions are neither Discrete nor a Box, and {algo} picks one of finitely many "
                       "actions; give an env with a Discrete action space, or wrap its actions into one.")


def check_metrics_memory(config: TrainConfig, n_points: int) -> None:
    """Refuse, in one sentence, per-episode metrics (seeds x grid points x episodes rows) that
    cannot fit in memory, before anything is allocated."""
    import qlearn.limits as limits

    nbytes = limits.metrics_bytes(config.seeds, n_points, config.episodes, len(METRIC_COLUMNS))
    limits.check_fits(nbytes, f"the per-episode metrics of {config.seeds:,} seeds x {n_points:,} grid points x "
                              f"{config.episodes:,} episodes", "give fewer --episodes or --seeds")


def resolve_config(config: TrainConfig | None, env, overrides: dict[str, Any]) -> TrainConfig:
    """The config `train` runs: `config` with `overrides` (DQNConfig fields go into `dqn`), and
    the env actually trained on recorded, so the run can be rebuilt."""
    overrides = dict(overrides)
    if isinstance(env, str):  # `env` is both an argument and a config field: an id means the field
        overrides["env"] = env
    config = config or TrainConfig()
    dqn_names = {f.name for f in dataclasses.fields(DQNConfig)} - {f.name for f in dataclasses.fields(TrainConfig)}
    dqn_overrides = {k: overrides.pop(k) for k in list(overrides) if k in dqn_names}
    continuous_overrides = {k: overrides.pop(k) for k in list(overrides) if k in CONTINUOUS_FIELDS}
    unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(TrainConfig)})
    if unknown:
        raise QlearnError(f"train() got unknown option(s) {', '.join(unknown)}; see qlearn.TrainConfig, "
                          "qlearn.agents.dqn.DQNConfig and qlearn.agents.continuous_config.ContinuousConfig for the "
                          "options.")
    config = dataclasses.replace(config, **overrides)
    if dqn_overrides:
        config = dataclasses.replace(config, dqn=dataclasses.replace(config.dqn_config(), **dqn_overrides))
    if continuous_overrides:
        config = dataclasses.replace(config, continuous=dataclasses.replace(config.continuous_config(),
                                                                            **continuous_overrides))
    if env is not None and not isinstance(env, str):
        base, wrappers = unwrap(env)
        config = dataclasses.replace(config, env=base.spec.id, env_kwargs=dict(base.spec.kwargs), wrappers=wrappers)
    return config
