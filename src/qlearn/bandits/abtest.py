"""Classic A/B/n testing beside bandit testing: plan, analyse, and simulate explore-then-commit.

- `plan` gives the sample size per arm of a two-sided two-proportion z-test.
- `analyse` runs the pooled two-proportion z-tests on observed clicks and names the winner.
- `simulate_ab_test` runs the whole A/B test (even split, analyse, commit) over many runs in one
  vectorised draw; `versus` puts it beside bandit strategies on the same click rates and horizon.

Sample sizes (Fleiss, Levin and Paik, *Statistical Methods for Rates and Proportions*, eq. 4.14
without continuity correction) for rates p1 (control) and p2 = p1 + delta::

    n = (z_{1-a/2} sqrt(2 pbar qbar) + z_{1-b} sqrt(p1 q1 + p2 q2))^2 / delta^2,  pbar = (p1 + p2) / 2

`variance="pooled"` (the default) is that formula: the null variance pooled at pbar, as the z-test
of `analyse` pools it. `"baseline"` puts the null variance at p1 (Evan Miller's online calculator)
and `"arcsine"` is Cohen's h, n = ((z_{1-a/2} + z_{1-b}) / h)^2 * 2 (statsmodels' NormalIndPower).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Optional, Sequence

import numpy as np
from scipy import stats

from qlearn.errors import QlearnError
from qlearn.limits import check_count, check_finite, check_fits, dense_table_bytes

CORRECTIONS = ("bonferroni", "sidak", None)
VARIANCES = ("pooled", "baseline", "arcsine")
COMPARE = ("control", "best")


# -- checks ---------------------------------------------------------------------------------------
def check_rates(rates: Sequence[float], name: str = "click rates") -> np.ndarray:
    """Rates as a float array, each in [0, 1], at least two of them."""
    try:
        values = np.asarray([float(r) for r in rates], dtype=np.float64)
    except (TypeError, ValueError):
        raise QlearnError(f"The {name} {rates!r} are not numbers; give them like 0.10,0.11,0.12.") from None
    if values.size < 2:
        raise QlearnError(f"Give at least two {name} (an A/B test compares arms), got {values.size}.")
    bad = [float(v) for v in values if not (0.0 <= v <= 1.0)]
    if bad:
        raise QlearnError(f"Click rates must lie in [0, 1]; {bad[0]:g} does not.")
    return values


def _check_probability(value: float, name: str) -> float:
    value = check_finite(value, name)
    if not (0.0 < value < 1.0):
        raise QlearnError(f"{name} must lie strictly between 0 and 1, got {value:g}.")
    return value


def _check_horizon(horizon: int) -> int:
    return check_count(horizon, "The horizon (impressions per run)", hint="e.g. --horizon 100000")


def _check_runs(runs: int) -> int:
    return check_count(runs, "runs", hint="e.g. --runs 1000")


def _check_choice(value, allowed, name):
    if value not in allowed:
        shown = ", ".join("none" if a is None else a for a in allowed)
        raise QlearnError(f"{name} {value!r} is not one of {shown}.")
    return value


# -- planning -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Plan:
    """A planned A/B/n test: `per_arm` impressions for each of `n_arms` arms.

    `per_test_alpha` is the significance level of each of the `comparisons` z-tests (each variant
    against the control) after the multiple-comparison correction.
    """

    baseline_rate: float
    target_rate: float
    min_detectable_effect: float  # absolute difference in click rate
    alpha: float
    per_test_alpha: float
    power: float
    n_arms: int
    comparisons: int
    correction: Optional[str]
    variance: str
    per_arm: int
    total: int

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def corrected_alpha(alpha: float, comparisons: int, correction: Optional[str]) -> float:
    """The per-test significance level that keeps the family-wise error rate at `alpha`."""
    _check_choice(correction, CORRECTIONS, "correction")
    if comparisons <= 1 or correction is None:
        return alpha
    if correction == "bonferroni":
        return alpha / comparisons
    return 1.0 - (1.0 - alpha) ** (1.0 / comparisons)  # Sidak


def sample_size(p1: float, p2: float, alpha: float, power: float, variance: str = "pooled") -> float:
    """Impressions per arm (not rounded) for a two-sided z-test of p1 against p2 at level alpha."""
    _check_choice(variance, VARIANCES, "variance")
    z_alpha, z_beta = stats.norm.ppf(1 - alpha / 2), stats.norm.ppf(power)
    if variance == "arcsine":
        h = 2 * math.asin(math.sqrt(p2)) - 2 * math.asin(math.sqrt(p1))
        return 2 * ((z_alpha + z_beta) / h) ** 2
    null_rate = (p1 + p2) / 2 if variance == "pooled" else p1
    null_sd = math.sqrt(2 * null_rate * (1 - null_rate))
    alternative_sd = math.sqrt(p1 * (1 - p1) + p2 * (1 - p2))
    return ((z_alpha * null_sd + z_beta * alternative_sd) / (p2 - p1)) ** 2


def plan(baseline_rate: float, min_detectable_effect: float, alpha: float = 0.05, power: float = 0.8,
         n_arms: int = 2, relative: bool = False, correction: Optional[str] = "bonferroni",
         variance: str = "pooled") -> Plan:
    """Sample size per arm to detect a lift of `min_detectable_effect` over `baseline_rate`.

    The effect is absolute (0.01: from 10% to 11%) or, with `relative`, a fraction of the baseline
    (0.1: from 10% to 11%). With more than two arms each of the n_arms - 1 variants is tested
    against the control at the corrected level (`"bonferroni"`, `"sidak"` or None).
    """
    baseline_rate = _check_probability(baseline_rate, "The baseline rate")
    alpha = _check_probability(alpha, "alpha")
    power = _check_probability(power, "power")
    if power <= alpha / 2:
        raise QlearnError(f"power {power:g} must exceed alpha/2 = {alpha / 2:g}; power is usually 0.8 or 0.9.")
    check_count(n_arms, "n_arms (an A/B test compares at least 2 arms)", least=2)
    effect = check_finite(min_detectable_effect, "The minimum detectable effect", least=0.0, strict=True)
    delta = effect * baseline_rate if relative else effect
    target = baseline_rate + delta
    if not target < 1.0:
        raise QlearnError(f"Baseline {baseline_rate:g} plus the effect {delta:g} reaches {target:g}; "
                          f"the target rate must stay below 1.")
    comparisons = int(n_arms) - 1
    per_test = corrected_alpha(alpha, comparisons, correction)
    per_arm = math.ceil(sample_size(baseline_rate, target, per_test, power, variance) - 1e-9)
    return Plan(baseline_rate=baseline_rate, target_rate=target, min_detectable_effect=delta, alpha=alpha,
                per_test_alpha=per_test, power=power, n_arms=int(n_arms), comparisons=comparisons,
                correction=correction if comparisons > 1 else None, variance=variance, per_arm=per_arm,
                total=per_arm * int(n_arms))


# -- analysis -------------------------------------------------------------------------------------
def wilson_interval(clicks, impressions, alpha: float = 0.05):
    """(low, high) arrays: the Wilson score interval of a click rate at confidence 1 - alpha."""
    clicks, impressions = np.asarray(clicks, float), np.asarray(impressions, float)
    z = stats.norm.ppf(1 - alpha / 2)
    rate = np.divide(clicks, impressions, out=np.zeros_like(clicks), where=impressions > 0)
    centre = (rate + z * z / (2 * impressions)) / (1 + z * z / impressions)
    half = z * np.sqrt(rate * (1 - rate) / impressions + z * z / (4 * impressions ** 2)) / (1 + z * z / impressions)
    return centre - half, centre + half


def z_tests(clicks: np.ndarray, impressions: np.ndarray, reference: np.ndarray):
    """Pooled two-proportion z statistics and two-sided p-values of every arm against `reference`.

    clicks, impressions: [..., A]; reference: [...] arm index. Returns z [..., A] and p [..., A]
    (the reference arm itself gets z = 0, p = 1).
    """
    clicks, impressions = np.asarray(clicks, float), np.asarray(impressions, float)
    reference = np.asarray(reference)[..., None]
    ref_clicks = np.take_along_axis(clicks, reference, -1)
    ref_impressions = np.take_along_axis(impressions, reference, -1)
    rate = clicks / impressions
    ref_rate = ref_clicks / ref_impressions
    pooled = (clicks + ref_clicks) / (impressions + ref_impressions)
    se = np.sqrt(pooled * (1 - pooled) * (1 / impressions + 1 / ref_impressions))
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(se > 0, (rate - ref_rate) / se, 0.0)
    return z, 2 * stats.norm.sf(np.abs(z))


def choose_winner(clicks, impressions, alpha: float = 0.05, control: int = 0, compare: str = "control",
                  correction: Optional[str] = None):
    """[...] the winning arm, or -1 where no arm wins (vectorised over leading axes).

    compare="control": the best-observed arm among those significantly better than the control.
    compare="best": the best-observed arm, if it is significantly better than every other arm.
    """
    clicks, impressions = np.asarray(clicks, float), np.asarray(impressions, float)
    arms = clicks.shape[-1]
    level = corrected_alpha(alpha, arms - 1, correction)
    rate = clicks / impressions
    if compare == "control":
        z, p = z_tests(clicks, impressions, np.full(clicks.shape[:-1], control))
        better = (z > 0) & (p < level)
        masked = np.where(better, rate, -np.inf)
        best = np.argmax(masked, -1)
        return np.where(better.any(-1), best, -1)
    best = np.argmax(rate, -1)
    z, p = z_tests(clicks, impressions, best)
    others = np.arange(arms) != best[..., None]
    beats_all = np.all(~others | ((z < 0) & (p < level)), -1)
    return np.where(beats_all, best, -1)


def analyse(clicks: Sequence[float], impressions: Sequence[float], alpha: float = 0.05, control: int = 0,
            compare: str = "control", correction: Optional[str] = "bonferroni",
            names: Optional[Sequence[str]] = None) -> dict[str, Any]:
    """Per arm click rate with its Wilson interval, z-tests against the control (or the best arm).

    The z-test pools the two arms' clicks for its standard error; the interval of each difference
    is the unpooled Wald interval. p-values are two-sided and compared with alpha after the
    correction over the A - 1 comparisons. Returns a dict with `arms`, `comparisons`, `winner`
    (an arm name, or None where no arm is significantly better).
    """
    clicks_ = np.asarray(clicks, dtype=float)
    impressions_ = np.asarray(impressions, dtype=float)
    if clicks_.ndim != 1 or clicks_.shape != impressions_.shape:
        raise QlearnError(f"Give one click count per impression count; got {clicks_.size} clicks and "
                          f"{impressions_.size} impressions.")
    if clicks_.size < 2:
        raise QlearnError("An A/B test compares at least two arms; give two or more click counts.")
    if np.any(impressions_ < 1) or not np.all(np.isfinite(impressions_)):
        raise QlearnError(f"Every arm needs at least one impression; got impressions {impressions_.tolist()}.")
    if np.any(clicks_ < 0) or np.any(clicks_ > impressions_) or np.any(np.isnan(clicks_)):
        raise QlearnError(f"Clicks must lie between 0 and the arm's impressions; got clicks {clicks_.tolist()} "
                          f"for impressions {impressions_.tolist()}.")
    alpha = _check_probability(alpha, "alpha")
    _check_choice(compare, COMPARE, "compare")
    arms = clicks_.size
    if not 0 <= control < arms:
        raise QlearnError(f"The control arm {control} is not one of the {arms} arms (0 to {arms - 1}).")
    names = list(names) if names is not None else [chr(ord("A") + i) if arms <= 26 else str(i) for i in range(arms)]
    rate = clicks_ / impressions_
    low, high = wilson_interval(clicks_, impressions_, alpha)
    reference = control if compare == "control" else int(np.argmax(rate))
    z, p = z_tests(clicks_, impressions_, np.asarray(reference))
    level = corrected_alpha(alpha, arms - 1, correction)
    z_crit = stats.norm.ppf(1 - alpha / 2)
    rows = []
    for arm in range(arms):
        if arm == reference:
            continue
        diff = rate[arm] - rate[reference]
        se = math.sqrt(rate[arm] * (1 - rate[arm]) / impressions_[arm]
                       + rate[reference] * (1 - rate[reference]) / impressions_[reference])
        rows.append({"arm": names[arm], "versus": names[reference], "difference": float(diff),
                     "difference_ci": [float(diff - z_crit * se), float(diff + z_crit * se)],
                     "relative_lift": float(diff / rate[reference]) if rate[reference] > 0 else None,
                     "z": float(z[arm]), "p_value": float(p[arm]), "significant": bool(p[arm] < level)})
    winner = int(choose_winner(clicks_, impressions_, alpha, control, compare, correction))
    return {
        "alpha": alpha, "per_test_alpha": level, "correction": correction if arms > 2 else None,
        "compare": compare, "control": names[control], "interval": "wilson", "test": "pooled two-proportion z",
        "arms": [{"arm": names[i], "clicks": float(clicks_[i]), "impressions": float(impressions_[i]),
                  "rate": float(rate[i]), "ci": [float(low[i]), float(high[i])]} for i in range(arms)],
        "comparisons": rows,
        "winner": None if winner < 0 else names[winner],
    }


# -- simulation -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class SimulationResult:
    """Per-run outcomes of a strategy on Bernoulli arms; shapes in brackets."""

    total_reward: np.ndarray    # [runs] clicks earned
    pseudo_regret: np.ndarray   # [runs] sum over steps of best rate - chosen arm's rate
    regret_curve: np.ndarray    # [horizon] mean cumulative pseudo-regret after each impression
    chose_best: np.ndarray      # [runs] whether it ended on (committed to) the truly best arm
    committed_arm: Optional[np.ndarray] = None  # [runs] the A/B test's final arm
    winner_found: Optional[np.ndarray] = None   # [runs] a significant winner was found
    explored: Optional[np.ndarray] = None       # [A] impressions per arm in the test phase
    finished: bool = True       # the test reached its planned sample size within the horizon


def default_plan(rates: np.ndarray, control: int = 0) -> Plan:
    """The plan `simulate_ab_test` uses when given none: see the module's reference numbers.

    A 10% relative lift over the control's rate (0.10 -> 0.11 for the book's ads), alpha 0.05,
    power 0.8, pooled variance, no correction in the plan.
    """
    return plan(float(rates[control]), 0.10, alpha=0.05, power=0.8, n_arms=len(rates), relative=True,
                correction=None)


def simulate_ab_test(rates: Sequence[float], horizon: int, runs: int, key, plan: Plan | int | None = None,
                     alpha: float = 0.05, control: int = 0, compare: str = "best",
                     correction: Optional[str] = None) -> SimulationResult:
    """Explore-then-commit: an even split until each arm has `plan.per_arm` impressions, then commit.

    After the test the analysis (`choose_winner` with `compare` and `correction`) names a winner;
    the remaining impressions all go to it, or to the control when no arm wins. If the planned
    test does not fit in the horizon, traffic stays split evenly to the end (`finished` False).
    Clicks are drawn per arm as binomials (NumPy, seeded from `key`).
    """
    import jax

    rates_ = check_rates(rates)
    horizon, runs = _check_horizon(horizon), _check_runs(runs)
    _check_choice(compare, COMPARE, "compare")
    arms = rates_.size
    if not 0 <= control < arms:
        raise QlearnError(f"The control arm {control} is not one of the {arms} arms (0 to {arms - 1}).")
    # The regret curve and its step counter are [horizon] float64 arrays (four of them at once
    # while it is built); the clicks are [runs, arms].
    check_fits(dense_table_bytes(horizon, 1, copies=4) + dense_table_bytes(runs, arms, copies=6),
               f"simulating the A/B test ({runs:,} runs x {horizon:,} impressions)", "give a shorter --horizon")
    if plan is None:
        plan = default_plan(rates_, control)
    per_arm = plan.per_arm if isinstance(plan, Plan) else int(plan)
    if per_arm < 1:
        raise QlearnError(f"The planned sample size per arm must be at least 1, got {per_arm}.")
    finished = per_arm * arms <= horizon
    if finished:
        explored = np.full(arms, per_arm, dtype=np.int64)
    else:  # round robin over the whole horizon
        explored = np.full(arms, horizon // arms, dtype=np.int64) + (np.arange(arms) < horizon % arms)
    remaining = int(horizon - explored.sum())
    # Binomial draws per arm are exact for a fixed number of impressions and need no compiling; the
    # generator is seeded from the JAX key, so the same key gives the same runs.
    rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).ravel().tolist())
    explore_clicks = rng.binomial(explored, rates_, size=(runs, arms)).astype(np.float64)
    winner = choose_winner(explore_clicks, np.broadcast_to(explored, (runs, arms)).astype(float), alpha, control,
                           compare, correction)
    committed = np.where(winner >= 0, winner, control)
    commit_clicks = rng.binomial(remaining, rates_[committed]).astype(np.float64)
    gaps = rates_.max() - rates_
    explore_regret = float(explored @ gaps)
    pseudo = explore_regret + remaining * gaps[committed]
    steps = np.arange(1, horizon + 1, dtype=np.float64)
    tested = int(explored.sum())
    curve = np.where(steps <= tested, steps * explore_regret / max(tested, 1),
                     explore_regret + (steps - tested) * gaps[committed].mean())
    best = np.flatnonzero(rates_ == rates_.max())
    return SimulationResult(total_reward=explore_clicks.sum(-1) + commit_clicks, pseudo_regret=pseudo,
                            regret_curve=curve, chose_best=np.isin(committed, best), committed_arm=committed,
                            winner_found=winner >= 0, explored=explored, finished=finished)


def _mean_ci(values: np.ndarray) -> tuple[float, list[float]]:
    values = np.asarray(values, dtype=np.float64)
    mean = float(values.mean())
    half = 1.96 * float(values.std(ddof=1)) / math.sqrt(values.size) if values.size > 1 else 0.0
    return mean, [mean - half, mean + half]


def summarise(result, horizon: int, rates: np.ndarray) -> dict[str, Any]:
    """One strategy's row of a comparison: clicks, regret and best-arm rate, with 95% CIs over runs."""
    clicks, clicks_ci = _mean_ci(result.total_reward)
    regret, regret_ci = _mean_ci(result.pseudo_regret)
    return {"total_clicks": clicks, "total_clicks_ci": clicks_ci,
            "clicks_lost": float(horizon * rates.max() - clicks),
            "pseudo_regret": regret, "pseudo_regret_ci": regret_ci,
            "best_arm_rate": float(np.mean(result.chose_best))}


def _named_strategies(strategies) -> list[tuple[str, Any]]:
    """[(name, strategy)] from names ("thompson", "epsilon-greedy:0.1"), pairs or a mapping."""
    if isinstance(strategies, Mapping):
        return list(strategies.items())
    named = []
    for item in strategies:
        if isinstance(item, str):
            from qlearn.bandits import strategies as strategy_module

            named.append((item, strategy_module.parse(item)))
        elif isinstance(item, tuple) and len(item) == 2:
            named.append(item)
        else:
            named.append((getattr(item, "name", type(item).__name__), item))
    return named


def versus(rates: Sequence[float], horizon: int, runs: int, strategies=("thompson", "epsilon-greedy:0.1"),
           key=None, plan: Plan | int | None = None, alpha: float = 0.05, compare: str = "best",
           correction: Optional[str] = None, simulate: Optional[Callable] = None) -> dict[str, Any]:
    """The A/B test beside bandit strategies on the same click rates and number of impressions.

    Returns {"horizon", "runs", "rates", "oracle_clicks" (expected clicks of always showing the
    best ad), "plan", "ab_test": {...}, "strategies": {name: {...}}, "curves": {name: [horizon]}}
    where each row has total_clicks, clicks_lost (oracle_clicks - total_clicks), pseudo_regret
    (expected clicks lost), their 95% CIs over runs, and best_arm_rate (how often the run ends on
    the truly best ad: the A/B test's committed arm, a bandit's `chose_best`). `simulate` is the
    bandit simulator, `qlearn.bandits.simulate.bernoulli` by default.
    """
    import jax

    rates_ = check_rates(rates)
    horizon, runs = _check_horizon(horizon), _check_runs(runs)
    if key is None:
        key = jax.random.key(0)
    if simulate is None:
        from qlearn.bandits import simulate as simulate_module

        simulate = simulate_module.bernoulli
    named = _named_strategies(strategies)
    if plan is None:
        plan = default_plan(rates_)
    ab_key, *keys = jax.random.split(key, len(named) + 1)
    ab = simulate_ab_test(rates_, horizon, runs, ab_key, plan=plan, alpha=alpha, compare=compare,
                          correction=correction)
    rows, curves = {}, {"A/B test": np.asarray(ab.regret_curve)}
    for (name, strategy), strategy_key in zip(named, keys):
        result = simulate(rates_, strategy, horizon, runs, strategy_key)
        rows[name] = summarise(result, horizon, rates_)
        curves[name] = np.asarray(result.regret_curve, dtype=np.float64)
    ab_row = summarise(ab, horizon, rates_)
    ab_row.update({"finished": ab.finished, "winner_found_rate": float(ab.winner_found.mean()),
                   "test_impressions": int(ab.explored.sum())})
    return {"horizon": horizon, "runs": runs, "rates": rates_.tolist(), "oracle_clicks": float(horizon * rates_.max()),
            "plan": plan.to_dict() if isinstance(plan, Plan) else {"per_arm": int(plan)},
            "ab_test": ab_row, "strategies": rows, "curves": curves}


def plot_versus(result: Mapping[str, Any], path=None, title: Optional[str] = None):
    """Cumulative pseudo-regret (expected clicks lost) of the A/B test and each bandit, per impression.

    result: the dict `versus` returns. Saves to `path` when given; returns the matplotlib figure.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(7, 4.2))
    for name, curve in result["curves"].items():
        curve = np.asarray(curve)
        stride = max(1, curve.size // 2000)
        steps = np.arange(1, curve.size + 1)[::stride]
        axes.plot(steps, curve[::stride], label=name, lw=2 if name == "A/B test" else 1.5,
                  ls="--" if name == "A/B test" else "-")
    tested = result["ab_test"].get("test_impressions")
    if tested and tested < result["horizon"]:
        axes.axvline(tested, color="grey", lw=0.8, ls=":")
        axes.annotate(" A/B test ends", (tested, 0), color="grey", fontsize=8, va="bottom")
    axes.set_xlabel("impressions")
    axes.set_ylabel("clicks lost to the best ad (pseudo-regret)")
    axes.set_title(title or f"A/B test vs bandits: {result['runs']} runs, click rates "
                            f"{', '.join(f'{r:g}' for r in result['rates'])}", fontsize=9)
    axes.legend()
    axes.grid(alpha=0.3)
    figure.tight_layout()
    if path is not None:
        figure.savefig(path, dpi=120)
        plt.close(figure)
    return figure
