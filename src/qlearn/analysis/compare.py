"""Compare saved runs with sound statistics: what `qlearn compare` and the report show.

The unit of statistics is the seed. Every run folder's summary.json holds the greedy evaluation of
each lane (seed x grid point) after training: `per_seed_exact_mean_return` (the exact expected
return of the greedy policy, from the transition table, where the env has one), else
`per_seed_mean_return` (the mean over the evaluation episodes), `per_seed_success_rate` and
`per_seed_mean_length`. One number per seed is one independent sample of "train this config and
evaluate it"; the evaluation episodes within a seed are not independent samples of that.

A grid run holds one entry per grid point (labelled `RUN#point`). For each entry: the IQM over its
seeds with a 95% stratified-bootstrap interval, the mean, the solved fraction (seeds whose return
meets the env's reward_threshold, capped at the true optimum where the threshold lies above it, as
Taxi-v4's 8.0 does above its optimum 7.93; the optimum itself where no threshold is registered) and
the distance of the mean to the optimum.

The winner rule: the entry with the best IQM is named only if, against every other entry, the
95% bootstrap interval of the probability of improvement P(best > other) lies entirely above 0.5.
P(X > Y) is the chance that a seed of X beats a seed of Y (ties count half); unlike "the IQM
intervals do not overlap", it stays meaningful with few seeds and with many ties (two runs that
both reach the optimum on every seed have P = 0.5 exactly, and no winner).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from qlearn.analysis import stats
from qlearn.errors import QlearnError
from qlearn.runs.contents import read_record

METRICS = ("return", "success", "length")
# Higher is better for return and success; a shorter episode is better for length.
HIGHER_IS_BETTER = {"return": True, "success": True, "length": False}
WINNER_RULE = ("the best IQM wins only if the 95% interval of P(best > other) lies above 0.5 "
               "against every other run")


@dataclasses.dataclass
class Entry:
    """One compared agent: a run, or one grid point of a grid run.

    Attributes:
        run_dir: the run folder; point: the grid point (None for a single-point run);
        label: `run_dir` or `run_dir#point`; env_id, algo, params: what was trained;
        record, evaluation: run.json and summary.json's `eval`;
        scores: [seeds] the compared per-seed numbers (normalised when asked);
        source: which summary field they came from; returns: [seeds] raw per-seed returns.
    """

    run_dir: str
    point: int | None
    label: str
    env_id: str
    algo: str
    params: dict[str, Any]
    record: dict[str, Any]
    evaluation: dict[str, Any]
    scores: np.ndarray
    source: str
    returns: np.ndarray
    iqm: stats.Estimate | None = None
    solved_fraction: float | None = None
    distance_to_optimum: float | None = None


@dataclasses.dataclass
class Comparison:
    """The result of `compare`: the entries, P(row > column) for each pair, and the winner (a label or None)."""

    metric: str
    normalised: bool
    entries: list[Entry]
    improvement: dict[tuple[str, str], stats.Estimate]
    winner: str | None
    reason: str

    def to_json(self) -> dict[str, Any]:
        runs = []
        for entry in self.entries:
            runs.append({
                "run_dir": entry.run_dir, "label": entry.label, "point": entry.point, "env": entry.env_id,
                "algo": entry.algo, "params": entry.params, "seeds": int(entry.scores.size),
                "scores": entry.scores.tolist(), "source": entry.source,
                "iqm": entry.iqm.value, "ci": entry.iqm.ci, "mean": float(stats.mean(entry.scores)),
                "median": float(stats.median(entry.scores)), "std": float(stats.std(entry.scores)),
                "solved_fraction": entry.solved_fraction, "distance_to_optimum": entry.distance_to_optimum,
            })
        pairs = [{"x": x, "y": y, "value": e.value, "ci": e.ci} for (x, y), e in self.improvement.items()]
        return {"metric": self.metric, "unit": "seed", "normalised": self.normalised, "confidence": 0.95,
                "higher_is_better": HIGHER_IS_BETTER[self.metric], "runs": runs,
                "probability_of_improvement": pairs, "winner": self.winner, "rule": WINNER_RULE,
                "reason": self.reason}


# -- reading run folders ---------------------------------------------------------------------------
def read_summary(path: Path) -> dict[str, Any]:
    """summary.json's contents, or one sentence on why there is none."""
    summary_path = Path(path) / "summary.json"
    if not summary_path.is_file():
        raise QlearnError(f"{path} has no summary.json; the run did not finish (resume it with "
                          f"`qlearn train --resume {path}`).")
    try:
        summary = json.loads(summary_path.read_text())
    except (OSError, ValueError) as error:
        raise QlearnError(f"{summary_path} is unreadable ({error}); the run folder is damaged.") from None
    if not isinstance(summary, dict) or not isinstance(summary.get("eval"), dict):
        raise QlearnError(f"{summary_path} has no evaluation; was this folder written by `qlearn train`?")
    return summary


def per_seed(evaluation: dict, metric: str, path: Path) -> tuple[np.ndarray, str]:
    """[lanes] per-seed numbers of a metric and the summary field they came from."""
    fields = {"return": ("per_seed_exact_mean_return", "per_seed_mean_return"),
              "success": ("per_seed_success_rate",), "length": ("per_seed_mean_length",)}[metric]
    for field in fields:
        values = evaluation.get(field)
        if values:
            scores = np.asarray([np.nan if v is None else v for v in values], dtype=float)
            if not np.all(np.isfinite(scores)):
                # e.g. an exact return of -inf: a greedy policy that loops forever with no time limit
                raise QlearnError(f"{path}/summary.json has per-seed {metric} values that are not finite "
                                  f"({field}: {values}); a greedy policy that never ends an episode has no "
                                  "finite exact return: train with a time limit, e.g. --env-arg "
                                  "max_episode_steps=200.")
            return scores, field
    raise QlearnError(f"{path}/summary.json has no per-seed {metric} ({' or '.join(fields)}); "
                      "evaluate it with `qlearn eval` first.")


def env_key(record: dict) -> str:
    """The env's id with its options, e.g. `FrozenLake-v1 is_slippery=False`."""
    spec = record.get("env_spec") or {}
    kwargs = spec.get("kwargs") or record["config"].get("env_kwargs") or {}
    extra = " ".join(f"{k}={v}" for k, v in sorted(kwargs.items()))
    return f"{spec.get('id', record['config'].get('env'))} {extra}".strip()


def read_entries(paths, metric: str = "return") -> list[Entry]:
    """One Entry per run folder (per grid point in a grid run), with raw per-seed scores."""
    if metric not in METRICS:
        raise QlearnError(f"Unknown metric {metric!r}; choose one of {', '.join(METRICS)}.")
    if not paths:
        raise QlearnError("Give at least one run folder to compare.")
    entries = []
    for path in map(Path, paths):
        record = read_record(path)
        evaluation = read_summary(path)["eval"]
        scores, source = per_seed(evaluation, metric, path)
        returns, _ = per_seed(evaluation, "return", path)
        points = record.get("points") or [{}]
        seeds = int(record["config"].get("seeds", len(scores)))
        if len(scores) != len(points) * seeds:
            raise QlearnError(f"{path}/summary.json has {len(scores)} per-seed values for {len(points)} grid "
                              f"points x {seeds} seeds; the run folder is inconsistent.")
        for p, params in enumerate(points):
            lanes = slice(p * seeds, (p + 1) * seeds)
            entries.append(Entry(
                run_dir=str(path), point=None if len(points) == 1 else p,
                label=str(path) if len(points) == 1 else f"{path}#{p}", env_id=env_key(record),
                algo=record["config"].get("algo", "?"), params=params, record=record, evaluation=evaluation,
                scores=scores[lanes], source=source, returns=returns[lanes]))
    return entries


# -- the numbers beside each entry ------------------------------------------------------------------
def solved_threshold(evaluation: dict) -> float | None:
    """The return that counts as solved: reward_threshold capped at the optimum, or the optimum."""
    threshold = evaluation.get("reward_threshold")
    optimum = (evaluation.get("optimal") or {}).get("horizon_optimum")
    if threshold is None:
        return optimum
    return float(threshold) if optimum is None else min(float(threshold), float(optimum))


def solved_fraction(returns: np.ndarray, evaluation: dict) -> float | None:
    """Fraction of seeds whose return meets `solved_threshold` (None when the env has none)."""
    threshold = solved_threshold(evaluation)
    if threshold is None:
        return None
    tolerance = 1e-6 * max(1.0, abs(threshold))  # the exact return of an optimal policy, in float
    return float(np.mean(returns >= threshold - tolerance))


def distance_to_optimum(entry: Entry, metric: str, normalised: bool) -> float | None:
    """How far the entry's mean is from the optimum (>= 0 means short of it), or None."""
    optimum = entry.evaluation.get("optimal") or {}
    mean = float(np.mean(entry.scores))
    if normalised:
        return 1.0 - mean
    if metric == "return" and optimum.get("horizon_optimum") is not None:
        return float(optimum["horizon_optimum"]) - mean
    if metric == "success" and optimum.get("success_rate") is not None:
        return float(optimum["success_rate"]) - mean
    if metric == "length" and optimum.get("mean_length") is not None:
        return mean - float(optimum["mean_length"])
    return None


def _normalise_entries(entries: list[Entry], metric: str) -> None:
    """Replace each entry's scores by (score - random) / (optimum - random)."""
    for entry in entries:
        reference = stats.reference_scores(entry.evaluation, metric)
        if reference is None:
            raise QlearnError(f"{entry.run_dir} has no random baseline and optimum (or reward_threshold) for "
                              f"{metric}, so it cannot be normalised; compare runs of one env without --normalise.")
        random_score, reference_score, _ = reference
        try:
            entry.scores = stats.normalise(entry.scores, random_score, reference_score)
        except ValueError:
            raise QlearnError(f"{entry.run_dir}: the random policy already scores the optimum on {metric}, "
                              "so normalised scores are undefined.") from None


# -- comparing -------------------------------------------------------------------------------------
def compare(paths, metric: str = "return", normalise: bool = False, *, reps: int = stats.DEFAULT_REPS,
            seed: int = stats.DEFAULT_SEED) -> Comparison:
    """Read the runs at `paths`, compute the table and P(improvement), and name a winner if clear."""
    entries = read_entries(paths, metric)
    envs = sorted({entry.env_id for entry in entries})
    if len(envs) > 1 and not normalise:
        raise QlearnError(f"These runs are of different environments ({', '.join(envs)}), whose raw {metric}s "
                          "do not compare; pass --normalise to compare scores normalised between the random "
                          "policy (0) and the optimum (1).")
    if normalise and metric == "length":
        raise QlearnError("--normalise works for --metric return or success; an episode length has no "
                          "random-to-optimum scale.")
    if normalise:
        _normalise_entries(entries, metric)
    labels = [entry.label for entry in entries]
    if len(set(labels)) < len(labels):
        raise QlearnError("The same run folder is given twice; give each run once.")
    sign = 1.0 if HIGHER_IS_BETTER[metric] else -1.0
    for entry in entries:
        estimate = stats.bootstrap_ci(entry.scores, stats.iqm, reps=reps, seed=seed)
        entry.iqm = estimate
        entry.solved_fraction = solved_fraction(entry.returns, entry.evaluation)
        entry.distance_to_optimum = distance_to_optimum(entry, metric, normalise)
    improvement = {}
    for x in entries:
        for y in entries:
            if x is not y:
                improvement[(x.label, y.label)] = stats.probability_of_improvement(
                    sign * x.scores, sign * y.scores, reps=reps, seed=seed)
    winner, reason = choose_winner(entries, improvement, sign)
    return Comparison(metric, normalise, entries, improvement, winner, reason)


def choose_winner(entries: list[Entry], improvement: dict, sign: float) -> tuple[str | None, str]:
    """The best-IQM entry's label if P(best > every other) is surely above 0.5, else None; and why."""
    if len(entries) < 2:
        return None, "one run alone has nobody to beat"
    best = max(entries, key=lambda entry: sign * entry.iqm.value)
    unsure = [other.label for other in entries
              if other is not best and improvement[(best.label, other.label)].low <= 0.5]
    if unsure:
        return None, (f"the 95% interval of P({best.label} > {unsure[0]}) reaches 0.5: "
                      "no run is clearly better")
    return best.label, f"P({best.label} > every other run) has its 95% interval above 0.5"
