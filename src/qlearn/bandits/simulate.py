"""Simulate a strategy on a bandit for many runs: one compiled `lax.scan` over the horizon.

All runs advance together: each step draws the randomness of every run in one call (a block of
random bits for the posterior draws, one uniform per run for the rewards), selects for the whole
batch, and updates the states with `vmap`. On a multi-core CPU the runs are split across the XLA
devices `import qlearn` sets up. Only what the reports need is kept: per-run totals and one mean
regret curve, never a [runs, horizon] array.

    res = simulate.bernoulli([0.10, 0.11, 0.12, 0.09, 0.105], strategies.thompson(), 100_000, 1000, key)
    res.pseudo_regret.mean(), res.regret_curve[-1], res.optimal_action_rate_last100
"""

from __future__ import annotations

import dataclasses
import time
from statistics import NormalDist
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

import qlearn.limits as limits
from qlearn.cache import programs
from qlearn.bandits import arms as arms_lib
from qlearn.bandits import regret as regret_lib
from qlearn.bandits.strategies import Strategy
from qlearn.errors import QlearnError

LAST = 100  # the "last 100 steps" window of the summary numbers


@dataclasses.dataclass
class SimResult:
    """What a simulation returns (numpy arrays; R = runs, H = horizon, A = arms).

    Attributes:
        strategy: the strategy's name; bandit: the bandit's name; horizon, runs.
        total_reward: [R] rewards collected per run.
        pseudo_regret: [R] final cumulative pseudo-regret (sum of mu* - mu_chosen).
        clicks_lost: [R] realised regret: the sum of mu*_t minus the rewards collected.
        regret_curve: [H] mean cumulative pseudo-regret over runs after each step.
        pulls: [R, A] pulls of each arm.
        chose_best: [R] whether the most-pulled arm is the best arm at the end.
        optimal_last100: [R] fraction of the last 100 steps that pulled a best arm.
        reward_last100: [R] mean reward over the last 100 steps.
        lai_robbins_bound: the bound at the horizon, or None where it does not apply.
        compile_seconds, run_seconds: timings (compiling apart from running).
        arm_means: [R, A] each run's arm means at the end (its drawn testbed, for stationary arms;
            None for contextual bandits). The arms, their rewards and their drift come from keys
            apart from the strategy's, so strategies simulated with one key face the same problems.
    """

    strategy: str
    bandit: str
    horizon: int
    runs: int
    total_reward: np.ndarray
    pseudo_regret: np.ndarray
    clicks_lost: np.ndarray
    regret_curve: np.ndarray
    pulls: np.ndarray
    chose_best: np.ndarray
    optimal_last100: np.ndarray
    reward_last100: np.ndarray
    lai_robbins_bound: float | None
    compile_seconds: float = 0.0
    run_seconds: float = 0.0
    arm_means: np.ndarray | None = None

    @property
    def optimal_action_rate_last100(self) -> float:
        """Mean over runs of the fraction of the last 100 steps that pulled a best arm."""
        return float(self.optimal_last100.mean())

    @property
    def mean_reward_last100(self) -> float:
        """Mean reward per step over the last 100 steps, averaged over runs."""
        return float(self.reward_last100.mean())

    @property
    def mean_reward(self) -> float:
        """Mean reward per step over the whole horizon, averaged over runs."""
        return float(self.total_reward.mean() / self.horizon)

    @property
    def decisions_per_second(self) -> float:
        return self.runs * self.horizon / max(self.run_seconds, 1e-9)


def check_sizes(horizon: int, runs: int) -> None:
    """One sentence for a horizon or a run count that is not a whole number from 1 to 2^31 - 1
    (NaN, infinity and 10**30 included: steps are int32 inside the compiled scan)."""
    limits.check_count(horizon, "horizon (steps per run)", hint="e.g. --horizon 10000")
    limits.check_count(runs, "runs", hint="e.g. --runs 1000")


def check_memory(n_arms: int, init, horizon: int, runs: int, what: str) -> None:
    """Refuse, before compiling, a simulation whose arrays cannot fit in memory.

    `init` () -> one run's strategy state; it is traced abstractly (`jax.eval_shape`), so its
    size costs nothing to learn, whatever it is.
    """
    state_bytes = limits.pytree_bytes(jax.eval_shape(init))
    limits.check_fits(limits.bandit_simulation_bytes(n_arms, horizon, runs, state_bytes),
                      f"{what} ({runs:,} runs x {horizon:,} steps x {n_arms:,} arms)",
                      "give fewer --runs or a shorter --horizon")


def check_rewards_fit(bandit: arms_lib.Bandit, strategy: Strategy) -> None:
    """A strategy that models click rates (a Beta posterior, a Bernoulli KL) needs rewards in [0, 1]."""
    if not strategy.bernoulli_only:
        return
    table = None if bandit.table is None else np.asarray(bandit.table)
    if bandit.kind not in ("bernoulli", "table"):
        raise QlearnError(f"strategy {strategy.name} models click rates in [0, 1] and cannot run on {bandit.kind} "
                          f"rewards; use thompson-gaussian, ucb or epsilon-greedy instead.")
    if table is not None and not ((table >= 0) & (table <= 1)).all():
        raise QlearnError(f"strategy {strategy.name} models click rates in [0, 1], but the reward table holds values "
                          f"from {table.min():g} to {table.max():g}; rescale them to [0, 1] or use "
                          f"thompson-gaussian, ucb or epsilon-greedy.")


def compiler_options() -> dict:
    """XLA options for the simulators: on CPU, no YNNPACK library fusions.

    XLA:CPU hands small reductions (argmax over arms, x^T A^-1 x of LinUCB) to YNNPACK as
    separate kernels; for the [runs, arms] shapes of a bandit step their call overhead was
    several times the work (a 500-run LinUCB step: 760 us of CPU with them, 125 us without).
    Set per program, so the rest of qlearn keeps XLA's defaults.
    """
    return {"xla_cpu_experimental_ynn_fusion_type": ""} if jax.default_backend() == "cpu" else {}


def split_runs(runs: int):
    """The device mesh that splits `runs` across CPU devices, or None to keep them on one."""
    devices = jax.local_devices()
    if len(devices) < 2 or runs % len(devices) or devices[0].platform != "cpu":
        return None
    from jax.sharding import Mesh

    return Mesh(np.array(devices), ("runs",))


def step_keys(key: jax.Array, horizon: int, n: int) -> tuple:
    """n keys for each step t, split from fold_in(key, t): [horizon] keys each, drawn before the scan.

    On CPU a Threefry call inside the scan is a five-trip loop of some 80 small kernels; drawn for
    the whole horizon at once it is one vectorised loop, and the keys are the same.
    """
    keys = jax.vmap(lambda t: jax.random.split(jax.random.fold_in(key, t), n))(jnp.arange(horizon))
    return tuple(keys[:, i] for i in range(n))


def _one_block(bandit: arms_lib.Bandit, strategy: Strategy, horizon: int, runs: int):
    """(key) -> per-run sums and the summed regret curve, for `runs` runs on one device."""
    n_arms = bandit.n_arms

    def simulate_block(key):
        key = jax.random.fold_in(key, jax.lax.axis_index("runs")) if _sharded[0] else key
        reset_key, key = jax.random.split(key)
        arms_states = jax.vmap(bandit.reset)(jax.random.split(reset_key, runs))
        states = jax.vmap(lambda _: strategy.init(n_arms))(jnp.arange(runs))
        zeros = jnp.zeros(runs, jnp.float32)
        carry = (states, arms_states, zeros, zeros, zeros, jnp.zeros((runs, n_arms), jnp.float32), zeros, zeros)

        def step(carry, xs):
            t, (select_key, reward_key, drift_key) = xs
            states, arms_states, total, regret, lost, pulls, optimal_late, reward_late = carry
            arm = strategy.select_many(states, select_key, t)
            reward = bandit.pull_many(arms_states, arm, reward_key, t)
            states = jax.vmap(strategy.update)(states, arm, reward)
            means = arms_states.means
            best = means.max(-1)
            chosen = jnp.take_along_axis(means, arm[:, None], axis=-1)[:, 0]
            late = (t >= horizon - LAST).astype(jnp.float32)
            carry = (states, bandit.evolve(arms_states, drift_key), total + reward, regret + best - chosen,
                     lost + best - reward, pulls + jax.nn.one_hot(arm, n_arms),
                     optimal_late + late * (chosen >= best), reward_late + late * reward)
            return carry, jnp.sum(regret + best - chosen)

        carry, curve = jax.lax.scan(step, carry, (jnp.arange(horizon), step_keys(key, horizon, 3)))
        _, arms_states, total, regret, lost, pulls, optimal_late, reward_late = carry
        best_arm = jnp.argmax(arms_states.means, -1)
        most_pulled = jnp.argmax(pulls, -1)
        chose_best = jnp.take_along_axis(arms_states.means, most_pulled[:, None], -1)[:, 0] >= \
            jnp.take_along_axis(arms_states.means, best_arm[:, None], -1)[:, 0]
        window = min(LAST, horizon)
        per_run = dict(total_reward=total, pseudo_regret=regret, clicks_lost=lost, pulls=pulls, chose_best=chose_best,
                       optimal_last100=optimal_late / window, reward_last100=reward_late / window,
                       arm_means=arms_states.means)
        if _sharded[0]:
            curve = jax.lax.psum(curve, "runs")
        return per_run, curve

    _sharded = [False]
    return simulate_block, _sharded


def compile_simulation(bandit: arms_lib.Bandit, strategy: Strategy, horizon: int, runs: int, key):
    """The compiled program (key) -> (per-run dict, summed regret curve), and its compile time."""
    check_sizes(horizon, runs)
    check_memory(bandit.n_arms, lambda: strategy.init(bandit.n_arms), horizon, runs, f"simulating {strategy.name}")
    mesh = split_runs(runs)
    if mesh is None:
        program, _ = _one_block(bandit, strategy, horizon, runs)
    else:
        from jax.sharding import PartitionSpec as P

        block, sharded = _one_block(bandit, strategy, horizon, runs // mesh.size)
        sharded[0] = True
        program = jax.shard_map(block, mesh=mesh, in_specs=P(), out_specs=(P("runs"), P()), check_vma=False)
    started = time.perf_counter()
    compiled = programs.compiled("bandit_simulation", program, (key,), compiler_options=compiler_options(),
                                 structure=(bandit, strategy, horizon, runs, mesh is not None))
    return compiled, time.perf_counter() - started


def run(bandit: arms_lib.Bandit, strategy: Strategy, horizon: int, runs: int, key) -> SimResult:
    """Simulate `runs` independent runs of `horizon` steps of `strategy` on `bandit`."""
    check_rewards_fit(bandit, strategy)
    compiled, compile_seconds = compile_simulation(bandit, strategy, horizon, runs, key)
    started = time.perf_counter()
    per_run, curve = jax.block_until_ready(compiled(key))
    run_seconds = time.perf_counter() - started
    per_run = {name: np.asarray(value) for name, value in per_run.items()}
    return SimResult(strategy=strategy.name, bandit=bandit.name, horizon=int(horizon), runs=int(runs),
                     regret_curve=np.asarray(curve) / runs, lai_robbins_bound=regret_lib.bandit_bound(bandit, horizon),
                     compile_seconds=compile_seconds, run_seconds=run_seconds, **per_run)


def bernoulli(rates: Sequence[float], strategy: Strategy, horizon: int, runs: int, key) -> SimResult:
    """`run` on Bernoulli arms with these click rates."""
    return run(arms_lib.bernoulli(rates), strategy, horizon, runs, key)


def testbed(strategy: Strategy, horizon: int, runs: int, key, n_arms: int = 10) -> SimResult:
    """`run` on the Sutton-Barto testbed: fresh N(0, 1) means for every run."""
    return run(arms_lib.sutton_barto(n_arms), strategy, horizon, runs, key)


def regret_ci(pseudo_regret: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Normal-approximation confidence interval of the mean final regret over runs.

    The quantile comes from the standard library's `NormalDist` (scipy.stats, for this one
    number, took a second to import after every simulation)."""
    values = np.asarray(pseudo_regret, np.float64)
    mean = values.mean()
    if len(values) < 2:
        return float(mean), float(mean)
    half = NormalDist().inv_cdf(0.5 + level / 2) * values.std(ddof=1) / np.sqrt(len(values))
    return float(mean - half), float(mean + half)
