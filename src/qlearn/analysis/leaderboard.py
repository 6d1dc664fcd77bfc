"""The leaderboard: every run folder under a root as a score sheet per env, in the spirit of Gym's.

Gym's leaderboard asked of each entry how many episodes it took to solve the env and how well it
scored. Here each finished run (each grid point of a grid run) is one entry, with:

- *solved at*: per seed, the first episode at which the mean of the last 100 training returns
  (episodes E-99..E, a full window) reaches the env's threshold (Gymnasium's `reward_threshold`,
  or qlearn's own for its native envs); the entry shows the median over seeds, counting a seed that
  never got there as never (so it is "-" unless more than half the seeds solved);
- *best 100*: per seed, the best mean of 100 consecutive training returns (the mean of them all
  when a seed trained fewer); the entry shows its mean over seeds;
- *greedy*: the greedy evaluation after training (summary.json: the exact expected return where
  the env has a table, else the mean over the evaluation episodes), its mean over seeds.

Both means carry a 95% percentile bootstrap interval over seeds (`qlearn.analysis.stats.bootstrap_ci`
with the mean, 2,000 resamples, seed 0); one seed gives no interval. Entries are sorted best
first: by the greedy mean, then the best 100, then the fewer episodes to solve. Beside them each
env's reference rows: the random policy, the exact optimum where value iteration knows it, the
threshold, and published figures with their source (`PUBLISHED`).

A folder that cannot be read (bad JSON, a missing file, an unfinished run) is named in one line
(`Leaderboard.skipped`) and left out. Reads only JSON and CSV: no JAX.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from qlearn.analysis import stats
from qlearn.analysis.compare import env_key, per_seed, read_summary
from qlearn.errors import QlearnError

WINDOW = 100  # Gym's "solved" is a mean over 100 consecutive episodes
CONFIDENCE = 0.95
INTERVAL = "95% percentile bootstrap over seeds (2,000 resamples) of the mean"
ZOO_URL = "https://github.com/DLR-RM/rl-baselines3-zoo/blob/master/benchmark.md"


@dataclasses.dataclass(frozen=True)
class Published:
    """A published score: mean and standard deviation of the evaluation episodes, and where from."""

    algo: str
    mean: float
    std: float
    budget: str
    source: str
    url: str
    note: str = ""


# rl-baselines3-zoo's benchmark.md: one trained agent each, deterministic evaluation episodes.
PUBLISHED = {
    "LunarLander-v3": Published("DQN", 154.382, 79.241, "100k steps", "rl-baselines3-zoo benchmark", ZOO_URL,
                                "measured on LunarLander-v2"),
    "Acrobot-v1": Published("DQN", -76.639, 11.752, "100k steps", "rl-baselines3-zoo benchmark", ZOO_URL),
    "MountainCar-v0": Published("DQN", -100.849, 9.925, "120k steps", "rl-baselines3-zoo benchmark", ZOO_URL),
    "CartPole-v1": Published("DQN", 500.0, 0.0, "50k steps", "rl-baselines3-zoo benchmark", ZOO_URL),
}


@dataclasses.dataclass(frozen=True)
class Score:
    """A mean over seeds and its interval (`low`, `high`; None with one seed)."""

    mean: float
    low: float | None = None
    high: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"mean": self.mean, "ci": None if self.low is None else [self.low, self.high]}


@dataclasses.dataclass
class Entry:
    """One run (one grid point of a grid run) on an env's board.

    Attributes:
        env: the board it is on (the env id and its options); run_dir, point (None: one point), algo.
        settings: the run's non-default settings, briefly ("preset cartpole", "alpha=0.5 episodes=200").
        seeds: lanes of this entry; episodes: training episodes per seed (at most).
        solved_at: [seeds] the episode each seed solved at (None: never, or no threshold).
        solved_median: the median of `solved_at`, never counting as infinitely late (None: never).
        best_window: the best 100-episode mean of training returns, over seeds.
        greedy: the greedy evaluation's mean return over seeds (None: not evaluated); greedy_source:
            the summary field ("per_seed_exact_mean_return" or "per_seed_mean_return").
        wall_seconds: the whole job's time; gif: a GIF in the run folder, if one was made.
    """

    env: str
    run_dir: str
    point: int | None
    algo: str
    settings: str
    seeds: int
    episodes: int
    solved_at: list[int | None]
    solved_median: float | None
    best_window: Score
    greedy: Score | None
    greedy_source: str | None
    wall_seconds: float | None
    gif: str | None

    @property
    def label(self) -> str:
        return self.run_dir if self.point is None else f"{self.run_dir}#{self.point}"

    @property
    def solved_seeds(self) -> int:
        return sum(at is not None for at in self.solved_at)

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out.update(label=self.label, best_window=self.best_window.to_dict(),
                   greedy=None if self.greedy is None else self.greedy.to_dict())
        return out


@dataclasses.dataclass(frozen=True)
class Reference:
    """A reference row: what it is, its value (and spread, for published figures), where it comes from."""

    name: str
    value: float
    spread: float | None = None
    source: str = ""
    url: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class Board:
    """One env's score sheet: its entries best first, its threshold and reference rows."""

    env: str
    threshold: float | None
    entries: list[Entry]
    references: list[Reference]

    def to_dict(self) -> dict[str, Any]:
        return {"env": self.env, "threshold": self.threshold, "entries": [e.to_dict() for e in self.entries],
                "references": [r.to_dict() for r in self.references]}


@dataclasses.dataclass
class Leaderboard:
    """Every board under `root`; `missing`: the envs asked for that have no runs; `skipped`: one
    sentence per run folder left out."""

    root: str
    boards: list[Board]
    missing: list[str]
    skipped: list[str]

    @property
    def rows(self) -> list[Entry]:
        """Every entry of every board, board by board, best first within each."""
        return [entry for board in self.boards for entry in board.entries]

    def to_dict(self) -> dict[str, Any]:
        return {"root": self.root, "window": WINDOW, "interval": INTERVAL, "sorted_by": SORTED_BY,
                "boards": [b.to_dict() for b in self.boards], "missing": self.missing, "skipped": self.skipped}


SORTED_BY = "greedy mean, then best 100-episode mean, then fewer episodes to solve"


# -- the numbers ---------------------------------------------------------------------------------
def solved_at(returns, threshold: float, window: int = WINDOW) -> int | None:
    """The first episode E (1-based) whose last `window` returns (E-window+1..E) average at least
    `threshold`; None when no full window does. returns: [episodes] in the order played."""
    returns = np.asarray(returns, dtype=float)
    if returns.size < window:
        return None
    means = stats.rolling_mean(returns, window)[window - 1:]
    reached = np.flatnonzero(means >= threshold)
    return int(reached[0]) + window if reached.size else None


def best_window_mean(returns, window: int = WINDOW) -> float:
    """The best mean of `window` consecutive returns (the mean of all of them when fewer)."""
    returns = np.asarray(returns, dtype=float)
    if returns.size == 0:
        raise ValueError("a seed with no finished episode has no window mean")
    if returns.size < window:
        return float(returns.mean())
    return float(stats.rolling_mean(returns, window)[window - 1:].max())


def median_solved(per_seed: list[int | None]) -> float | None:
    """The median episode to solve, a seed that never solved counting as infinitely late."""
    if not per_seed:
        return None
    value = float(np.median([np.inf if at is None else at for at in per_seed]))
    return None if not np.isfinite(value) else value


def score(per_seed) -> Score:
    """The mean over seeds with its bootstrap interval (`INTERVAL`); one seed, no interval."""
    values = np.asarray(per_seed, dtype=float)
    if values.size < 2:
        return Score(float(values.mean()))
    estimate = stats.bootstrap_ci(values, stats.mean, confidence=CONFIDENCE)
    return Score(estimate.value, estimate.low, estimate.high)


# -- reading run folders -------------------------------------------------------------------------
def leaderboard(envs=(), runs="runs") -> Leaderboard:
    """The leaderboard of the run folders directly under `runs`, one board per env.

    Args:
        envs: env ids to show, as runs record them (the current id: "Taxi-v4" for a run
            trained as "Taxi-v3"); empty: every env with a run.
        runs: the folder `qlearn train` writes runs into (`qlearn runs` lists the same).
    """
    from qlearn.runs.listing import list_runs

    root = Path(runs)
    if not root.is_dir():
        raise QlearnError(f"{root} is not a folder of runs; give --runs the folder `qlearn train` wrote them into.")
    listing = list_runs(root)
    # The folders whose run.json the listing could not read (each sentence starts with its folder);
    # a listed run's own problems (its summary) are found again, and named, when it is read below.
    listed = {f"{row['run_dir']} " for row in listing.rows}
    skipped = [problem for problem in listing.broken if not any(problem.startswith(folder) for folder in listed)]
    wanted = set(envs)
    by_env: dict[str, list[Entry]] = {}
    references: dict[str, tuple[float | None, list[Reference]]] = {}
    for row in sorted(listing.rows, key=lambda r: r["run_dir"]):
        path = Path(row["run_dir"])
        if wanted and _recorded_id(path) not in wanted:
            continue
        if row["status"] != "finished":
            skipped.append(f"{path} is skipped: it has not finished (status {row['status']}); "
                           f"resume it with `qlearn train --resume {path}`.")
            continue
        try:
            entries, evaluation = read_run(path)
        except QlearnError as error:
            skipped.append(f"{path} is skipped: {error}")
            continue
        for entry in entries:
            by_env.setdefault(entry.env, []).append(entry)
            references.setdefault(entry.env, reference_rows(entry.env, evaluation))
    boards = [Board(env, references[env][0], sorted(entries, key=_rank), references[env][1])
              for env, entries in sorted(by_env.items())]
    shown = {_board_id(board.env) for board in boards}
    missing = [env for env in envs if env not in shown]
    return Leaderboard(str(root), boards, missing, skipped)


def _recorded_id(path: Path) -> str | None:
    """The env id run.json's env spec records (the current id, whatever alias the run was given)."""
    from qlearn.runs.listing import read_record

    try:
        record = read_record(path)
    except QlearnError:
        return None
    spec = record.get("env_spec")
    return str(spec.get("id")) if isinstance(spec, dict) and spec.get("id") else str(record["config"]["env"])


def _board_id(board_env: str) -> str:
    """A board's env id without its options ("FrozenLake-v1 is_slippery=False" -> "FrozenLake-v1")."""
    return board_env.split(" ")[0]


def _rank(entry: Entry) -> tuple:
    """Best first: the higher greedy mean, then the higher best 100, then the earlier solve."""
    greedy = -np.inf if entry.greedy is None else entry.greedy.mean
    solved = np.inf if entry.solved_median is None else entry.solved_median
    return (-greedy, -entry.best_window.mean, solved, entry.label)


def read_run(path: Path) -> tuple[list[Entry], dict[str, Any]]:
    """The entries of one finished run folder (one per grid point) and its summary's evaluation;
    a missing or damaged file is one sentence (QlearnError)."""
    from qlearn.runs.contents import read_metrics
    from qlearn.runs.listing import read_record

    record = read_record(path)
    summary = read_summary(path)
    evaluation, config = summary["eval"], record["config"]
    points = record.get("points") or [{}]
    seeds = config.get("seeds")
    if not isinstance(seeds, int) or isinstance(seeds, bool) or seeds < 1:
        raise QlearnError(f"{path}/run.json has seeds={seeds!r} in its config, which qlearn never writes")
    try:
        greedy, greedy_source = per_seed(evaluation, "return", path)
    except QlearnError:  # trained with no greedy evaluation (eval_episodes 0, no table): none to show
        greedy, greedy_source = None, None
    if greedy is not None and greedy.size != len(points) * seeds:
        raise QlearnError(f"{path}/summary.json has {greedy.size} per-seed returns for {len(points)} grid "
                          f"points x {seeds} seeds; the run folder is inconsistent")
    frame = read_metrics(path, record, int(config.get("episodes") or 0))
    threshold = evaluation.get("reward_threshold")
    varying = [name for name in points[0] if len({_json(p.get(name)) for p in points}) > 1]
    returns = {key: rows.sort_values("episode")["return"].to_numpy() for key, rows in frame.groupby(["point", "seed"])}
    entries = []
    for point, params in enumerate(points):
        lanes = [returns.get((point, seed), np.empty(0)) for seed in range(seeds)]
        if any(lane.size == 0 for lane in lanes):
            raise QlearnError(f"{path}/metrics.csv has no episode of some seed of grid point {point}; "
                              "it was cut short or edited")
        per_seed_solved = [None if threshold is None else solved_at(lane, float(threshold)) for lane in lanes]
        entries.append(Entry(
            env=env_key(record), run_dir=str(path), point=None if len(points) == 1 else point,
            algo=str(config["algo"]), settings=settings_text(config, {name: params[name] for name in varying}),
            seeds=seeds, episodes=max(lane.size for lane in lanes), solved_at=per_seed_solved,
            solved_median=median_solved(per_seed_solved),
            best_window=score([best_window_mean(lane) for lane in lanes]),
            greedy=None if greedy is None else score(greedy[point * seeds:(point + 1) * seeds]),
            greedy_source=greedy_source, wall_seconds=_wall_seconds(summary, record), gif=_gif(path)))
    return entries, evaluation


def _wall_seconds(summary: dict[str, Any], record: dict[str, Any]) -> float | None:
    """The whole job's seconds (summary.json), else compile + train seconds (run.json)."""
    wall = summary.get("wall_seconds")
    if isinstance(wall, (int, float)) and not isinstance(wall, bool):
        return float(wall)
    timings = record.get("timings") or {}
    parts = [timings.get("compile_seconds"), timings.get("train_seconds")]
    numbers = [p for p in parts if isinstance(p, (int, float)) and not isinstance(p, bool)]
    return float(sum(numbers)) if numbers else None


def _gif(path: Path) -> str | None:
    """A GIF saved in the run folder (`qlearn watch RUN --gif RUN/play.gif`), the first by name."""
    gifs = sorted(Path(path).glob("*.gif"))
    return str(gifs[0]) if gifs else None


def reference_rows(env: str, evaluation: dict[str, Any]) -> tuple[float | None, list[Reference]]:
    """An env's threshold and reference rows, read off a run's evaluation: the random policy
    (exact where the env has a table), the exact optimum, the threshold, published figures."""
    threshold = evaluation.get("reward_threshold")
    rows = []
    random_ = evaluation.get("random") or {}
    if random_.get("mean_return") is not None:
        kind = "exact" if random_.get("exact") else "simulated"
        rows.append(Reference(f"random policy ({kind})", float(random_["mean_return"]), source="qlearn"))
    optimum = evaluation.get("optimal") or {}
    if optimum.get("horizon_optimum") is not None:
        rows.append(Reference("optimum (value iteration)", float(optimum["horizon_optimum"]),
                              source="exact: the best expected return within the time limit"))
    if threshold is not None:
        note = "the env's reward_threshold"
        if optimum.get("horizon_optimum") is not None and threshold > optimum["horizon_optimum"] + 1e-9:
            note += ", above the optimum: unreachable in expectation"
        rows.append(Reference("threshold", float(threshold), source=note))
    published = PUBLISHED.get(env)
    if published is not None:
        budget = f"{published.budget}, {published.note}" if published.note else published.budget
        rows.append(Reference(f"{published.algo}, {published.source} ({budget})", published.mean, published.std,
                              published.source, published.url))
    return (None if threshold is None else float(threshold)), rows


# -- the settings that tell runs apart -------------------------------------------------------------
# Fields that are the run's identity, budget bookkeeping or shown elsewhere, not its settings.
NOT_SETTINGS = {"env", "algo", "seeds", "seed", "preset", "eval_episodes", "chunk_steps", "dqn"}


def settings_text(config: dict[str, Any], point: dict[str, Any]) -> str:
    """The run's settings that differ from what `qlearn train ENV --algo ALGO [--preset P]` would
    use, briefly: "preset cartpole steps=50000", "alpha=0.5 epsilon_decay=0.99" ("defaults" if none).
    `point`: a grid point's own values, shown first and in place of the config's lists."""
    baseline = _baseline(config)
    parts = [f"preset {config['preset']}"] if isinstance(config.get("preset"), str) else []
    parts += [f"{name}={_value_text(value)}" for name, value in point.items()]  # what tells the points apart
    for name, value in config.items():
        if (name not in NOT_SETTINGS and name not in point and name in baseline
                and _json(value) != _json(baseline[name])):
            parts.append(f"{name}={_value_text(value)}")
    run_dqn, base_dqn = config.get("dqn"), baseline.get("dqn")
    if isinstance(run_dqn, dict) and isinstance(base_dqn, dict):
        parts += [f"{name}={_value_text(value)}" for name, value in run_dqn.items()
                  if name in base_dqn and _json(value) != _json(base_dqn[name])]
    return " ".join(parts) or "defaults"


def _baseline(config: dict[str, Any]) -> dict[str, Any]:
    """The config `qlearn train` builds for the run's env, algo and preset, as a dict (jax-free)."""
    from qlearn.presets import apply_preset
    from qlearn.training.config import TrainConfig

    base = TrainConfig(env=str(config.get("env")), algo=str(config.get("algo")))
    preset = config.get("preset")
    try:
        if isinstance(preset, str):
            base = apply_preset(base, preset)
        out = base.to_dict()
        if config.get("dqn") is not None:
            out["dqn"] = base.dqn_config().to_dict()
    except (QlearnError, TypeError, ValueError):  # an algo or preset this version no longer has
        out = TrainConfig().to_dict()
    return out


def _json(value) -> str:
    return json.dumps(value, sort_keys=True, default=str)


def _value_text(value) -> str:
    """0.001 -> "0.001", [64, 64] -> "64,64", a schedule -> its kind."""
    if isinstance(value, bool) or value is None:
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return ",".join(_value_text(v) for v in value)
    if isinstance(value, dict):
        return str(value.get("kind", "{...}"))
    return str(value)
