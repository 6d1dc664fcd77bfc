"""Greedy evaluations of a deep agent during training: each lane's best parameters, and the solved early stop."""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from qlearn.cache import programs
from qlearn.training.config import TrainConfig


def solve_threshold(config: TrainConfig, spec) -> float | None:
    """The mean greedy return that counts as solved: `target_return`, else Gymnasium's threshold."""
    return config.target_return if config.target_return is not None else spec.reward_threshold


def evaluation_key(config: TrainConfig, key_data=None) -> jax.Array:
    """The key greedy evaluations during training draw from: `key_data` saved by a checkpoint,
    or at the start a key of its own, apart from training's."""
    if key_data is not None:
        return jax.random.wrap_key_data(jnp.asarray(key_data, jnp.uint32))
    return jax.random.key(config.seed + 1_000_003)


def native_returns(config: TrainConfig, env, agent, params, states) -> Callable:
    """`returns(states [L], key) -> ([L, solve_episodes] greedy returns, next key)` of every lane
    on a native env: one compiled, vmapped rollout program; `key` (`evaluation_key`) is split for
    each call, and the caller keeps the next one (a checkpoint saves it, so a resume is exact).

    The program compiles in a background thread, started here (`states`: lanes' agent states of
    the right shapes): XLA compiles without holding Python's lock, so on a multi-core CPU it
    overlaps the training program's compile and first chunk instead of adding seconds after them.
    """
    from concurrent.futures import ThreadPoolExecutor

    from qlearn.evaluation import rollouts

    episodes = config.solve_episodes
    n_lanes = jax.tree.leaves(states)[0].shape[0]
    lane_returns = jax.vmap(lambda s, k: rollouts(env, agent, s, params, k, episodes)["return"])
    keys = jax.random.split(evaluation_key(config), n_lanes)
    pool = ThreadPoolExecutor(max_workers=1)
    compiling = pool.submit(programs.compiled, "greedy_evaluations", lane_returns, (states, keys),
                            structure=(env, agent, params, episodes), compiler_options=programs.light_compiler_options())
    pool.shutdown(wait=False)  # the thread ends when the compile does

    def returns(states, key):
        key, now = jax.random.split(key)
        return np.asarray(compiling.result()(states, jax.random.split(now, n_lanes))), key

    return returns


class GreedyEvaluations:
    """Greedy evaluations of a deep agent during training: best parameters and early stop (the deep
    kind's `summariser`; call it after each chunk).

    After each chunk every lane's greedy policy plays `solve_episodes` episodes (`returns()` makes
    the evaluation function `(states, key) -> (returns, next key)`: the native path's compiled
    rollouts, or the host path's vector env, made at once so that a compile can start early; the
    key lives in `result.eval_key`, so a checkpoint holds it); a lane's parameters are kept
    when they beat its best so far; training stops once every lane has been solved at some
    evaluation (its best parameters then are solved ones, whatever later training did to the
    network).
    """

    def __init__(self, config: TrainConfig, spec, returns: Callable[[], Callable]):
        self.config = config
        self.threshold = solve_threshold(config, spec)
        self.returns = returns()

    def __call__(self, result) -> bool:
        """Evaluate every lane, update the result's best/solved records; True when all solved."""
        n_lanes = result.n_lanes
        states = result.lanes.agent
        returns, key = self.returns(states, evaluation_key(self.config, result.eval_key))
        result.eval_key = np.asarray(jax.random.key_data(key))
        mean = np.asarray(returns).mean(axis=1)
        steps = np.asarray(states.step)
        seconds = result.clock_seconds()  # it goes on across a resume
        result.eval_log.append({"step": steps.tolist(), "seconds": seconds, "mean_return": mean.tolist()})
        if result.best_return is None:
            result.best_return = np.full(n_lanes, -np.inf)
            result.solved_seconds = np.full(n_lanes, np.nan)
            result.solved_step = np.full(n_lanes, -1, np.int64)
            result.best_params = states.params
        better = mean > result.best_return
        result.best_return = np.where(better, mean, result.best_return)
        # On the host (numpy): a jnp.where per parameter array would compile one small program each.
        result.best_params = jax.tree.map(
            lambda new, old: np.where(better.reshape(-1, *[1] * (new.ndim - 1)), new, old),
            states.params, result.best_params)
        if self.threshold is None:
            return False
        newly = (mean >= self.threshold) & (result.solved_step < 0)
        result.solved_seconds = np.where(newly, seconds, result.solved_seconds)
        result.solved_step = np.where(newly, steps, result.solved_step)
        return bool(np.all(result.solved_step >= 0))
