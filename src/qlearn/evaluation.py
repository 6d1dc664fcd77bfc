"""Greedy evaluation of trained agents, beside the random baseline and the optimum.

For every lane (seed x grid point) the greedy policy plays `episodes` episodes in one compiled,
vmapped rollout. For tabular envs whose table is exact the report also holds the greedy policy's
exact expected return (dynamic programming over the table, `qlearn.mdp`), its gap to the best
return any policy can reach within the time limit, and the random policy's exact return.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import qlearn.mdp as mdp
from qlearn.agents.random_agent import random_agent_for
from qlearn.cache import programs
from qlearn.precision import q_precision

# Evaluation episodes of an env without a time limit are cut here (and count as truncated), so a
# greedy policy that walks in circles cannot hang the evaluation.
UNLIMITED_EVAL_STEPS = 1000


# The greedy evaluation's default size after training (`TrainConfig.eval_episodes` None). A native
# env plays its episodes inside one compiled program: 1,000 cost little. A host env steps in Python
# (LunarLander: ~25k sub-env steps a second at best), where 1,000 episodes of up to 1,000 steps,
# and as many random ones, took minutes: 100 episodes, Gymnasium's own "solved" count, give the
# mean a 95% interval of +-1.96 sd / 10 (+-10 on LunarLander for a return spread of sd 50).
NATIVE_EVAL_EPISODES = 1000
HOST_EVAL_EPISODES = 100


def default_eval_episodes(env) -> int:
    """Greedy evaluation episodes per seed after training when none are asked for: 1,000 on a
    native env, 100 on a host env (HOST_EVAL_EPISODES)."""
    return HOST_EVAL_EPISODES if getattr(env, "is_host", False) else NATIVE_EVAL_EPISODES


def eval_step_limit(spec) -> int:
    """Steps an evaluation episode may take: the env's time limit, or UNLIMITED_EVAL_STEPS."""
    return spec.max_steps if spec.max_steps is not None else UNLIMITED_EVAL_STEPS


def rollouts(env, agent, agent_state, params, key: jax.Array, episodes: int, explore: bool = False):
    """Play `episodes` episodes with one agent state; [episodes] arrays per metric.

    Returns a dict of `return`, `length`, `terminated`, `truncated`, `success`, `penalties`.
    """
    limit = eval_step_limit(env.spec)
    act_shape = getattr(agent, "act_noise_shape", None)  # None: one uniform (epsilon-greedy, ties)
    n_act = 1 if act_shape is None else int(np.prod(act_shape))
    n_noise = env.noise_size + n_act

    def episode(key):
        reset_key, noise_key = jax.random.split(key)
        obs, env_state = env.reset(reset_key, params)
        noise = jax.random.uniform(noise_key, (limit, n_noise), jnp.float32)

        def step(carry, u):
            obs, env_state, finished, totals = carry
            u_act = u[-1] if act_shape is None else u[env.noise_size:].reshape(act_shape)
            action = agent.act(agent_state, obs, u_act, explore=explore)
            obs, env_state, reward, terminated, truncated, info = env.step_with_noise(
                u[:env.noise_size], env_state, action, params)
            live = ~finished
            totals = {
                "return": totals["return"] + jnp.where(live, reward, 0.0),
                "length": totals["length"] + live,
                "terminated": totals["terminated"] | (live & terminated),
                "truncated": totals["truncated"] | (live & truncated),
                "success": totals["success"] | (live & info["success"]),
                "penalties": totals["penalties"] + (live & info["penalty"]),
            }
            return (obs, env_state, finished | terminated | truncated, totals), None

        zeros = {"return": jnp.float32(0), "length": jnp.int32(0), "terminated": jnp.bool_(False),
                 "truncated": jnp.bool_(False), "success": jnp.bool_(False), "penalties": jnp.int32(0)}
        (_, _, finished, totals), _ = jax.lax.scan(step, (obs, env_state, jnp.bool_(False), zeros), noise)
        totals["truncated"] = totals["truncated"] | ~finished  # cut by UNLIMITED_EVAL_STEPS
        return totals

    return jax.vmap(episode)(jax.random.split(key, episodes))


def rollouts_per_lane(env, agent, agent_states, params, key: jax.Array, episodes: int, explore: bool = False):
    """`rollouts` for each lane of a batched agent state: [L, episodes] arrays (lanes in sequence)."""
    n_lanes = jax.tree.leaves(agent_states)[0].shape[0]
    keys = jax.random.split(key, n_lanes)
    run = programs.compiled("lane_rollouts", lambda states, keys: _lane_rollouts(
        env, agent, states, params, keys, episodes, explore), (agent_states, keys),
        structure=(env, agent, params, episodes, explore), compiler_options=programs.light_compiler_options())
    return jax.tree.map(np.asarray, run(agent_states, keys))


def _lane_rollouts(env, agent, agent_states, params, keys, episodes: int, explore: bool = False):
    return jax.lax.map(lambda pair: rollouts(env, agent, pair[0], params, pair[1], episodes, explore),
                       (agent_states, keys))


def evaluation_program(env, agent, params, n_lanes: int, episodes: int, random_episodes: int, exact: bool):
    """One compiled program for everything an evaluation simulates or reads off the agent.

    `program(agent_states [L], seed int32) -> (greedy, probs, random)` (compiled by
    `compile_evaluation`): `greedy` the lanes' greedy rollouts ([L, episodes] arrays; None when
    `episodes` is 0), `probs` [L, S, A] each lane's greedy policy for the exact evaluation (None
    unless `exact`), `random` the random policy's rollouts ([random_episodes] arrays; None when 0).
    One program instead of one per part (and the eager key and policy operations between them,
    each compiled on its own): the keys are made inside it, exactly as `evaluate_states` has always
    split them.
    """
    random_agent = random_agent_for(env.spec)

    def program(agent_states, seed):
        eval_key, random_key = jax.random.split(jax.random.key(seed))
        greedy = probs = randoms = None
        if episodes > 0:
            greedy = _lane_rollouts(env, agent, agent_states, params, jax.random.split(eval_key, n_lanes), episodes)
        if exact:
            probs = jax.vmap(lambda state: agent.policy_probs(state, env.spec.n_states))(agent_states)
        if random_episodes > 0:
            state = random_agent.init(random_key, env.spec)
            randoms = rollouts(env, random_agent, state, params, random_key, random_episodes)
        return greedy, probs, randoms

    return program


def compile_evaluation(env, agent, agent_states, episodes: int):
    """The compiled `evaluation_program` of a native env for lanes like `agent_states` [L], with the
    parts `evaluate_states` asks of it: the exact policies where the env's table is exact, else the
    random policy's rollouts (at least 1,000 episodes, so the baseline is not noisier than the
    greedy numbers it stands beside). Kept on disk by `qlearn.cache.programs`."""
    exact_table = has_exact_table(env)
    random_episodes = 0 if exact_table else max(episodes, 1000)
    n_lanes = int(jax.tree.leaves(agent_states)[0].shape[0])
    program = evaluation_program(env, agent, env.default_params, n_lanes, episodes, random_episodes, exact_table)
    return programs.compiled("evaluation", program, (agent_states, np.int32(0)),
                             structure=(env, agent, episodes, random_episodes, exact_table),
                             compiler_options=programs.light_compiler_options())


class EvaluationInBackground:
    """The evaluation program of a native run, compiling in a background thread from the start.

    A run knows from its first moment what it will evaluate (its lanes' shapes, the episodes), so
    `qlearn.run` starts compiling the evaluation beside the training program's compile and the
    training, on a core the training leaves free, instead of after it (seconds of a small run's
    wall clock). XLA compiles without holding Python's lock. `(agent_states, seed)` calls it; the
    states are placed where the compiled program expects them (best parameters arrive on the host).
    """

    def __init__(self, env, agent, agent_states, episodes: int):
        from concurrent.futures import ThreadPoolExecutor

        self.episodes = episodes
        pool = ThreadPoolExecutor(max_workers=1)
        self._compiled = pool.submit(self._compile, env, agent, agent_states, episodes)
        pool.shutdown(wait=False)  # the thread ends with the compile; the interpreter waits for it at exit

    @staticmethod
    def _compile(env, agent, agent_states, episodes: int):
        with q_precision(agent):  # x64 mode is per thread: a float64 table's program enters it here too
            return compile_evaluation(env, agent, agent_states, episodes)

    def __call__(self, agent_states, seed):
        compiled = self._compiled.result()
        agent_states = jax.device_put(agent_states, compiled.input_shardings[0][0])
        return compiled(agent_states, np.int32(seed))


def exact_returns(env, agent, agent_states, probs: np.ndarray | None = None) -> np.ndarray | None:
    """[L] the exact expected return of each lane's greedy policy, or None without an exact table
    (`probs`: the lanes' [L, S, A] policies, when computed already)."""
    if not has_exact_table(env):
        return None
    table, limit = env.transition_table(), env.spec.max_steps
    if probs is None:
        probs = np.asarray(jax.jit(jax.vmap(lambda state: agent.policy_probs(state, table.n_states)))(agent_states))
    return np.asarray([mdp.evaluate_policy(table, lane_probs, limit).mean_return for lane_probs in probs])


def has_exact_table(env) -> bool:
    """Whether value iteration on the env's table gives its true values."""
    return hasattr(env, "transition_table") and getattr(env, "table_is_exact", True)


def optimum(env, gamma: float = 0.99) -> dict[str, Any] | None:
    """The optimal policy's numbers for an exact tabular env (`qlearn.optimal`, cached), else None."""
    if not has_exact_table(env):
        return None
    return mdp.optimal(env, gamma).to_dict()


def _baseline(mean_return, mean_length, success_rate, exact: bool) -> dict[str, Any]:
    return {"mean_return": float(mean_return), "mean_length": float(mean_length),
            "success_rate": float(success_rate), "exact": exact}


def exact_random_baseline(env) -> dict[str, Any]:
    """The uniformly random policy's exact numbers (an exact tabular env; cached on disk)."""
    value = mdp.random_policy_value(env)
    return _baseline(value.mean_return, value.mean_length, value.success_rate, exact=True)


def simulated_baseline(runs: dict[str, np.ndarray]) -> dict[str, Any]:
    """The random policy's numbers from its [episodes] rollouts."""
    return _baseline(runs["return"].mean(), runs["length"].mean(), runs["success"].mean(), exact=False)


def random_baseline(env, params, key: jax.Array, episodes: int) -> dict[str, Any]:
    """The uniformly random policy: exact where the table allows, else simulated."""
    if has_exact_table(env):
        return exact_random_baseline(env)
    agent = random_agent_for(env.spec)
    state = agent.init(key, env.spec)
    if getattr(env, "is_host", False):
        from qlearn.training.host_envs import host_rollouts

        batched = jax.tree.map(lambda x: x[None], state)
        runs = {k: v[0] for k, v in host_rollouts(env, agent, batched, episodes, seed=int(jax.random.randint(key, (), 0, 2**30))).items()}
    else:
        runs = jax.tree.map(np.asarray, jax.jit(lambda k: rollouts(env, agent, state, params, k, episodes))(key))
    return simulated_baseline(runs)


def summarize(runs: dict[str, np.ndarray]) -> dict[str, Any]:
    """Overall and per-lane means of [L, episodes] rollout arrays."""
    per_lane = {name: runs[name].mean(axis=1) for name in ("return", "success", "length", "penalties")}
    return {
        "mean_return": float(per_lane["return"].mean()),
        "success_rate": float(per_lane["success"].mean()),
        "mean_length": float(per_lane["length"].mean()),
        "mean_penalties": float(per_lane["penalties"].mean()),
        "per_seed_mean_return": per_lane["return"].astype(float).tolist(),
        "per_seed_success_rate": per_lane["success"].astype(float).tolist(),
        "per_seed_mean_length": per_lane["length"].astype(float).tolist(),
    }


def evaluate_states(env, agent, agent_states, *, episodes: int = 1000, seed: int = 0,
                    max_abs_dq: list[float] | None = None, gamma: float = 0.99,
                    program: EvaluationInBackground | None = None) -> "EvaluationReport":
    """The evaluation report of batched agent states [L] (see `evaluate`).

    On a native env everything simulated (the greedy episodes, the random policy's where it is
    not exact) and the lanes' policies for the exact returns come from one compiled program
    (`evaluation_program`; `program`, when given for these episodes, is that program compiled
    already); the optimum and the random policy's exact value from the value cache. A float64
    Q-table is evaluated in x64 mode (`qlearn.precision`).
    """
    with q_precision(agent):
        return _evaluate_states(env, agent, agent_states, episodes=episodes, seed=seed, max_abs_dq=max_abs_dq,
                                gamma=gamma, program=program)


def _evaluate_states(env, agent, agent_states, *, episodes, seed, max_abs_dq, gamma, program) -> "EvaluationReport":
    host = getattr(env, "is_host", False)
    report: dict[str, Any] = {"episodes": episodes}
    exact_table = has_exact_table(env)
    if host:
        key = jax.random.key(seed)
        random_key = jax.random.split(key)[1]
        if episodes > 0:
            from qlearn.training.host_envs import host_rollouts

            report.update(summarize(host_rollouts(env, agent, agent_states, episodes, seed,
                                                  max_steps=UNLIMITED_EVAL_STEPS)))
        exact = exact_returns(env, agent, agent_states)
        report["random"] = random_baseline(env, None, random_key, episodes)
    else:
        if program is None or program.episodes != episodes:
            compiled = compile_evaluation(env, agent, agent_states, episodes)
            program = lambda states, seed: compiled(states, np.int32(seed))  # noqa: E731
        greedy, probs, randoms = jax.tree.map(np.asarray, program(agent_states, seed))
        if greedy is not None:
            report.update(summarize(greedy))
        exact = exact_returns(env, agent, agent_states, probs) if exact_table else None
        report["random"] = exact_random_baseline(env) if exact_table else simulated_baseline(randoms)
    best = optimum(env, gamma)
    report["exact_mean_return"] = None if exact is None else float(exact.mean())
    report["per_seed_exact_mean_return"] = None if exact is None else exact.astype(float).tolist()
    report["optimal"] = best
    report["gap_to_optimum"] = None
    if exact is not None and best is not None:
        report["gap_to_optimum"] = float(best["horizon_optimum"] - exact.mean())
    threshold = env.spec.reward_threshold
    report["reward_threshold"] = threshold
    measured = report.get("mean_return") if exact is None else report["exact_mean_return"]
    report["threshold_met"] = None if threshold is None or measured is None else bool(measured >= threshold)
    per_seed = report.get("per_seed_mean_return") if exact is None else report["per_seed_exact_mean_return"]
    report["per_seed_solved"] = (None if threshold is None or per_seed is None
                                 else [bool(value >= threshold) for value in per_seed])
    if max_abs_dq is not None:
        report["max_abs_dq"] = float(np.max(max_abs_dq))
        report["per_seed_max_abs_dq"] = [float(x) for x in max_abs_dq]
    return EvaluationReport(**report)


def evaluate(result, episodes: int | None = None, seed: int = 0) -> "EvaluationReport":
    """Evaluate a `TrainResult` (or a loaded run): greedy play per seed and overall, `episodes` per
    seed (None: the env's default size, `default_eval_episodes`: 1,000 native, 100 on a host env).

    Returns an `EvaluationReport` (a read-only mapping; `to_dict()` for JSON): `mean_return`, `success_rate`, `mean_length` (and `per_seed_*` lists, one
    entry per lane); for exact tabular envs `exact_mean_return`, `per_seed_exact_mean_return`,
    `optimal` (value iteration's numbers) and `gap_to_optimum` (horizon optimum minus the exact
    mean); `random` (the random policy's return, exact where possible); `reward_threshold` and
    `threshold_met` (judged on the exact return where there is one) and `per_seed_solved` (each
    lane's return against the threshold); `max_abs_dq` (the largest Q-value change during the
    last training chunk, a convergence measure).

    A deep agent is evaluated with each lane's best parameters of the evaluations during training
    (`TrainResult.evaluation_states`), on fresh episodes, so the choice of the best does not
    flatter it.
    """
    last = result.chunk_log[-1] if result.chunk_log else {}
    episodes = default_eval_episodes(result.env) if episodes is None else episodes
    return evaluate_states(result.env, result.agent, result.evaluation_states, episodes=episodes, seed=seed,
                           max_abs_dq=last.get("max_abs_dq_per_lane"),
                           program=getattr(result, "evaluation_in_background", None))


# Keys of the report, in the order summary.json has always listed them.
GREEDY_KEYS = ("mean_return", "success_rate", "mean_length", "mean_penalties", "per_seed_mean_return",
               "per_seed_success_rate", "per_seed_mean_length")
EXACT_KEYS = ("exact_mean_return", "per_seed_exact_mean_return", "optimal", "gap_to_optimum", "random",
              "reward_threshold", "threshold_met", "per_seed_solved")
CONVERGENCE_KEYS = ("max_abs_dq", "per_seed_max_abs_dq")


@dataclasses.dataclass(frozen=True, eq=False)
class EvaluationReport(Mapping):
    """The evaluation of a run's greedy policy (see `evaluate`); also a read-only mapping of its
    `to_dict()`, so `report["mean_return"]` reads as it always has.

    Attributes:
        episodes: greedy evaluation episodes per lane (0: none played).
        mean_return, success_rate, mean_length, mean_penalties: means over lanes of each lane's
            mean over its episodes (None when no episode was played).
        per_seed_mean_return, per_seed_success_rate, per_seed_mean_length: [L] per-lane means.
        exact_mean_return: the greedy policies' exact expected return (mean over lanes), None
            without an exact table; per_seed_exact_mean_return: [L] of them.
        optimal: value iteration's numbers for an exact tabular env, else None.
        gap_to_optimum: the horizon optimum minus the exact mean return.
        random: the random policy's mean return, length and success rate (exact where possible).
        reward_threshold: Gymnasium's threshold of the env; threshold_met: whether the (exact,
            where there is one) mean return reaches it; per_seed_solved: [L] the same per lane.
        max_abs_dq: the largest Q-value change of the last training chunk; per_seed_max_abs_dq:
            [L] per lane (None when the run logged none).
    """

    episodes: int
    exact_mean_return: float | None = None
    per_seed_exact_mean_return: list[float] | None = None
    optimal: dict[str, Any] | None = None
    gap_to_optimum: float | None = None
    random: dict[str, Any] | None = None
    reward_threshold: float | None = None
    threshold_met: bool | None = None
    per_seed_solved: list[bool] | None = None
    mean_return: float | None = None
    success_rate: float | None = None
    mean_length: float | None = None
    mean_penalties: float | None = None
    per_seed_mean_return: list[float] | None = None
    per_seed_success_rate: list[float] | None = None
    per_seed_mean_length: list[float] | None = None
    max_abs_dq: float | None = None
    per_seed_max_abs_dq: list[float] | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON form: the greedy keys only when episodes were played, max |dQ| only when logged."""
        out: dict[str, Any] = {"episodes": self.episodes}
        if self.mean_return is not None:
            out.update({name: getattr(self, name) for name in GREEDY_KEYS})
        out.update({name: getattr(self, name) for name in EXACT_KEYS})
        if self.max_abs_dq is not None:
            out.update({name: getattr(self, name) for name in CONVERGENCE_KEYS})
        return out

    def __getitem__(self, key: str):
        return self.to_dict()[key]

    def __iter__(self):
        return iter(self.to_dict())

    def __len__(self) -> int:
        return len(self.to_dict())
