"""A trial (one config scored over its seeds by IQM with a bootstrap interval) and a tuning's result."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from qlearn.analysis.stats import bootstrap_ci, iqm


METRICS = {"return": "max", "success": "max", "length": "min"}


# -- statistics ------------------------------------------------------------------------------------
def iqm_with_ci(values) -> tuple[float, float, float]:
    """(IQM, 95% low, 95% high) of per-seed scores: a seeded percentile bootstrap over seeds."""
    estimate = bootstrap_ci(np.asarray(values, float), iqm, reps=2000, seed=0)
    return float(estimate.value), float(estimate.low), float(estimate.high)


# -- trials ----------------------------------------------------------------------------------------
@dataclasses.dataclass
class Trial:
    """One config's outcome: its tuned `params`, per-seed scores, IQM and 95% CI, and run folder."""

    number: int
    params: dict[str, float]
    scores: list[float]
    iqm: float
    ci: tuple[float, float]
    mean: float
    exact: bool
    run_dir: str | None = None
    state: str = "complete"  # or "pruned"

    def to_dict(self) -> dict[str, Any]:
        return {"number": self.number, "params": self.params, "iqm": self.iqm, "ci": list(self.ci),
                "mean": self.mean, "scores": self.scores, "exact": self.exact, "run_dir": self.run_dir,
                "state": self.state}


@dataclasses.dataclass
class TuneResult:
    """What `tune` returns: the trials ranked best first, the winner and the wall time."""

    trials: list[Trial]
    best: Trial
    metric: str
    backend: str
    out: str | None
    wall_seconds: float
    info: dict[str, Any] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"metric": self.metric, "backend": self.backend, "out": self.out,
                "trials": [t.to_dict() for t in self.trials], "best": self.best.to_dict(),
                "wall_seconds": self.wall_seconds, **self.info}


def rank(trials: list[Trial], metric: str) -> list[Trial]:
    """Complete trials best first by IQM (then mean), pruned ones after them."""
    sign = -1.0 if METRICS[metric] == "max" else 1.0
    done = sorted((t for t in trials if t.state == "complete"), key=lambda t: (sign * t.iqm, sign * t.mean))
    return done + [t for t in trials if t.state != "complete"]


def seed_scores(evaluation: dict[str, Any], metric: str) -> tuple[list[float], bool]:
    """Per-seed scores of an evaluation report, and whether they are exact expected returns."""
    if metric == "return":
        if evaluation.get("per_seed_exact_mean_return") is not None:
            return list(evaluation["per_seed_exact_mean_return"]), True
        return list(evaluation["per_seed_mean_return"]), False
    return list(evaluation[{"success": "per_seed_success_rate", "length": "per_seed_mean_length"}[metric]]), False


def score_trial(number: int, params: dict, evaluation: dict, metric: str) -> Trial:
    scores, exact = seed_scores(evaluation, metric)
    value, low, high = iqm_with_ci(scores)
    return Trial(number=number, params=params, scores=[float(s) for s in scores], iqm=value, ci=(low, high),
                 mean=float(np.mean(scores)), exact=exact)
