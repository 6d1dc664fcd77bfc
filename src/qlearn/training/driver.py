"""`train`: every grid point on every seed, one compiled chunk after another, until the budget is used."""

from __future__ import annotations

import time
from typing import Any, Callable

import jax.numpy as jnp
import numpy as np

import qlearn.timings as timings
from qlearn.divergence import check_finite_options
from qlearn.errors import QlearnError
from qlearn.evaluation import EvaluationInBackground
from qlearn.precision import q_precision
from qlearn.training.build import prepare, resolve_config
from qlearn.training.checkpoints import Progress, carry_on
from qlearn.training.chunks import blocks_for_next_chunk, chunk_entry, compile_chunk, place_lanes
from qlearn.training.config import TrainConfig
from qlearn.training.greedy_evaluations import native_returns
from qlearn.training.kinds import kind_of
from qlearn.training.lanes import Lane, initial_lanes
from qlearn.training.result import TrainResult


def train(config: TrainConfig | None = None, *, env=None, resume: Progress | Lane | None = None,
          chunk_log: list | None = None, on_chunk: Callable | None = None,
          points: list[dict[str, Any]] | None = None, network=None, evaluate_episodes: int | None = None,
          **overrides) -> TrainResult | list[TrainResult]:
    """Train every grid point on every seed in one compiled program.

    Args:
        config: a `TrainConfig`; keyword `overrides` replace its fields (or build one).
        env: an env object to use instead of making `config.env`, or an env id (which then
            replaces `config.env`, as `train(env="Taxi-v4", episodes=...)` reads).
        resume: a checkpoint's `Progress` (`qlearn.training.checkpoints.read`) to carry on from,
            exactly: the run goes on as if it had not stopped; or bare lanes (with `chunk_log`).
        chunk_log: the log of the chunks already run, when resuming from bare lanes.
        on_chunk: called after each chunk as `on_chunk(result)` with the result so far (for
            progress bars and checkpoints); returning True stops training.
        points: the grid points to train (full dicts of GRID_PARAMS) instead of `config.grid()`,
            e.g. random-search samples, which are not a product of lists.
        network: a deep agent's network instead of the built-in MLP: any Flax module mapping
            [B, *obs_shape] observations to [B, n_actions] values, or a `KerasQNetwork`.
        evaluate_episodes: the greedy episodes per lane the caller will evaluate the result with
            (`qlearn.evaluation.evaluate`): on a native env that evaluation's program then
            compiles in the background while the training compiles and runs.

    Returns:
        a `TrainResult`; a list of them, one per combination, when structural `dqn` fields are
        lists (`hidden=[(32,), (64, 64)]`: their lanes cannot stack, so each is a program of its
        own, run one after another). A float64 Q-table's arrays stay float64 in it; JAX
        operations on them outside `qlearn.precision.q_precision(config)` compute in float32.
    """
    began = time.perf_counter()
    config = resolve_config(config, env, overrides)
    check_finite_options(config)  # a NaN or infinite option would train to NaN without a word
    kind = kind_of(config)
    structures = kind.structures(config)
    if structures is not None:
        if resume is not None:
            raise QlearnError("resume continues the lanes of one program, and a list in a structural dqn field "
                              "makes one program per value; resume each value's run on its own.")
        return [train(structure, env=env, on_chunk=on_chunk, points=points, network=network)
                for structure in structures]
    with q_precision(config):  # a float64 Q-table's programs trace in x64 mode, this run's alone
        return _train_program(config, env, resume, chunk_log, on_chunk, points, network, evaluate_episodes, began)


def _train_program(config: TrainConfig, env, resume, chunk_log, on_chunk, points, network, evaluate_episodes,
                   began: float) -> TrainResult:
    """`train` of one program (its arguments; `began`: when the call started)."""
    kind = kind_of(config)
    env, points, agents = prepare(config, None if isinstance(env, str) else env, points, network)
    if getattr(env, "is_host", False):
        return kind.train_host(config, env, points, agents, kind, on_chunk=on_chunk)
    params = env.default_params
    if isinstance(resume, Lane):
        resume = Progress(lanes=resume, chunk_log=list(chunk_log or []))
    lanes = place_lanes(initial_lanes(config, env, agents, kind) if resume is None else resume.lanes)
    # Made before the chunk program compiles: a deep kind starts compiling its evaluation rollouts
    # in the background here, alongside (see `native_returns`).
    summarise = kind.summariser(config, env.spec, lambda states=lanes.agent: native_returns(
        config, env, agents[0], params, states))
    evaluation = None if evaluate_episodes is None else EvaluationInBackground(env, agents[0], lanes.agent,
                                                                                 evaluate_episodes)
    started = time.perf_counter()
    chunk_steps = kind.chunk_length(config)
    compiled, lanes = compile_chunk(env, agents[0], kind, config.episodes, chunk_steps, lanes, params, config.steps)
    result = TrainResult(config=config, points=points, env=env, agents=agents, lanes=lanes, chunk_log=[],
                         compile_seconds=time.perf_counter() - started, train_seconds=0.0, began=began,
                         evaluation_in_background=evaluation)
    if resume is not None:
        carry_on(result, resume)
    block = kind.block_steps(agents[0])
    while not finished(config, result):
        started = time.perf_counter()
        done_before = result.episodes_done
        result.plan_blocks = blocks_for_next_chunk(config, done_before, result.plan_before, result.plan_blocks, block,
                                                   np.asarray(result.lanes.agent.step), chunk_steps)
        result.plan_before = done_before
        lanes, stats = compiled(result.lanes, params, jnp.int32(result.plan_blocks))
        done = np.asarray(lanes.episodes_done)  # waits for the chunk to finish
        seconds = time.perf_counter() - started
        result.lanes = lanes
        result.train_seconds += seconds
        timings.add("train", seconds)  # the chunk program is compiled already: no compiling in it
        result.chunk_log.append(chunk_entry(stats, done, seconds))
        with timings.phase("evaluate"):  # a deep agent's greedy evaluations during training
            result.stopped_early = summarise(result)
        if (on_chunk is not None and on_chunk(result)) or result.stopped_early:
            break
    return result


def finished(config: TrainConfig, result: TrainResult) -> bool:
    """Every lane has used its budget: its episodes, or its env steps."""
    if bool(np.all(result.episodes_done >= config.episodes)):
        return True
    return config.steps is not None and bool(np.all(np.asarray(result.lanes.agent.step) >= config.steps))
