"""Per-arm statistics of a served experiment: means with 95% intervals, the probability of being
best, and the sample-ratio check of the traffic actually served against the intended split."""

from __future__ import annotations

import math

import numpy as np

SRM_P_VALUE = 0.001  # GrowthBook's threshold: a sample-ratio mismatch is flagged below it
DRAWS = 20_000  # posterior draws behind the probability of being best ...
DRAW_BUDGET = 4_000_000  # ... fewer with many arms: at most this many numbers drawn (about 0.3 s), at least 1,000 rows


def interval(n: float, total: float, squares: float, clicks: bool) -> tuple[float, float] | None:
    """95% interval of an arm's mean reward: Wilson for clicks, normal for numbers (None if n = 0)."""
    if n <= 0:
        return None
    if clicks:
        from qlearn.bandits.abtest import wilson_interval

        low, high = wilson_interval([total], [n], 0.05)
        return float(low[0]), float(high[0])
    mean = total / n
    variance = max(squares / n - mean * mean, 0.0) * n / max(n - 1, 1)
    half = 1.959964 * math.sqrt(variance / n)
    return mean - half, mean + half


def probability_best(n: np.ndarray, total: np.ndarray, squares: np.ndarray, clicks: bool, seed: int = 0) -> np.ndarray:
    """[A] posterior probability that each arm has the highest mean.

    Clicks: Beta(1 + S, 1 + N - S) per arm. Numbers: Normal(mean, s^2 / N) per arm (an arm with
    fewer than 2 rewards gets the pooled spread). Estimated from `draw_count(A)` joint draws.
    """
    rng = np.random.default_rng(seed)
    n, total, squares = (np.asarray(v, np.float64) for v in (n, total, squares))
    draws = draw_count(n.size)
    if clicks:
        samples = rng.beta(1 + total[None, :], 1 + np.maximum(n - total, 0)[None, :], (draws, n.size))
    else:
        mean = np.divide(total, n, out=np.zeros_like(total), where=n > 0)
        pooled = max((squares.sum() / max(n.sum(), 1)) - (total.sum() / max(n.sum(), 1)) ** 2, 1e-12)
        variance = np.where(n > 1, np.maximum(squares / np.maximum(n, 1) - mean ** 2, 1e-12), pooled)
        samples = rng.normal(mean, np.sqrt(variance / np.maximum(n, 1)), (draws, n.size))
    return np.bincount(samples.argmax(1), minlength=n.size) / draws


def draw_count(arms: int) -> int:
    """Joint posterior draws for `arms` arms: DRAWS, fewer past DRAW_BUDGET numbers, never under 1,000."""
    return int(min(DRAWS, max(1000, DRAW_BUDGET // max(arms, 1))))


def sample_ratio(decisions: np.ndarray, intended: np.ndarray) -> dict:
    """Observed traffic shares against the intended ones and the chi-square test between them."""
    from scipy import stats

    decisions, intended = np.asarray(decisions, np.float64), np.asarray(intended, np.float64)
    total = decisions.sum()
    if total == 0 or intended.sum() <= 0:
        return {"p_value": None, "mismatch": False}
    expected = intended / intended.sum() * total
    used = expected > 0
    if used.sum() < 2 or np.any(decisions[~used] > 0):
        return {"p_value": 0.0 if np.any(decisions[~used] > 0) else None,
                "mismatch": bool(np.any(decisions[~used] > 0))}
    p_value = float(stats.chisquare(decisions[used], expected[used]).pvalue)
    return {"p_value": p_value, "mismatch": p_value < SRM_P_VALUE}


def arm_table(config, decisions, intended, n, total, squares) -> dict:
    """The per-arm statistics the API shows, and the best arm."""
    clicks = config.reward_kind == "clicks"
    best = probability_best(n, total, squares, clicks)
    served = np.asarray(decisions, np.float64)
    share = served / served.sum() if served.sum() else np.zeros_like(served)
    intended = np.asarray(intended, np.float64)
    intended_share = intended / intended.sum() if intended.sum() else np.zeros_like(intended)
    arms = []
    for a, arm in enumerate(config.arms):
        ci = interval(n[a], total[a], squares[a], clicks)
        arms.append({"arm": arm, "decisions": int(served[a]), "rewards": int(n[a]),
                     "mean": float(total[a] / n[a]) if n[a] else None, "ci95": list(ci) if ci else None,
                     "probability_best": float(best[a]), "traffic_share": float(share[a]),
                     "intended_share": float(intended_share[a])})
    top = int(np.argmax(best))
    return {"arms": arms, "best_arm": config.arms[top], "best_probability": float(best[top]),
            "sample_ratio": sample_ratio(served, intended)}
