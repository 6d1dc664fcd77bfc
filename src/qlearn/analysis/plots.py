"""Plots of runs, drawn with matplotlib's object API (no pyplot, no display: Agg canvases only).

Every `plot_*` function takes plain arrays or run folders and returns a `matplotlib.figure.Figure`;
`save(figure, path)` writes it as PNG or SVG by the path's suffix. `plot_runs` is what
`qlearn plot RUN... --kind KIND -o FILE` calls.

    curve        learning curves: IQM over seeds of a rolling mean of episode returns, 95% band
    qvalues      heat map of max_a Q(s, a) on the grid with the greedy action as an arrow
    policy       the greedy action on the map itself (tiles instead of values)
    schedule     epsilon and alpha over training, from the config (and the chunk log)
    cliff-paths  the greedy path from the start for each run (SARSA's safe path vs Q-learning's edge)
    profile      performance profiles: fraction of seeds scoring above each threshold, 95% band
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from qlearn.analysis import stats
from qlearn.errors import QlearnError

KINDS = ("curve", "qvalues", "policy", "schedule", "cliff-paths", "profile")
FORMATS = {".png": "png", ".svg": "svg"}
ARROWS = {"left": "\u2190", "up": "\u2191", "right": "\u2192", "down": "\u2193"}
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf")


# -- saving ----------------------------------------------------------------------------------------
def save(figure: Figure, path) -> Path:
    """Write `figure` to `path` as PNG or SVG (by suffix); the path written."""
    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise QlearnError(f"Cannot write {path}: give a .png or .svg file name.")
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, format=fmt, dpi=100, bbox_inches="tight")
    return path


def png_bytes(figure: Figure, dpi: int = 90) -> bytes:
    """The figure as PNG bytes (for embedding in the report)."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    return buffer.getvalue()


# -- learning curves -------------------------------------------------------------------------------
def episode_matrix(frame, column: str = "return") -> dict[int, np.ndarray]:
    """{grid point: [seeds, episodes]} of a metrics.csv column (cut to the shortest seed)."""
    matrices = {}
    for point, rows in frame.groupby("point"):
        per_seed = [group.sort_values("episode")[column].to_numpy(float) for _, group in rows.groupby("seed")]
        shortest = min(len(values) for values in per_seed)
        matrices[int(point)] = np.stack([values[:shortest] for values in per_seed])
    return matrices


def plot_learning_curves(curves: dict[str, stats.Curve], ylabel: str = "return", title: str = "") -> Figure:
    """Each curve's statistic over training with its 95% band; curves: {label: Curve}."""
    figure = Figure(figsize=(7, 4))
    ax = figure.subplots()
    for index, (label, curve) in enumerate(curves.items()):
        color = COLORS[index % len(COLORS)]
        ax.plot(curve.x, curve.value, color=color, label=label)
        ax.fill_between(curve.x, curve.low, curve.high, color=color, alpha=0.2, linewidth=0)
    ax.set_xlabel("episode")
    ax.set_ylabel(ylabel)
    ax.set_title(title or f"IQM over seeds of {ylabel}, 95% CI")
    ax.grid(alpha=0.3)
    if curves:
        ax.legend(loc="lower right", fontsize=8)
    return figure


def learning_curves(paths, column: str = "return", window: int = 100, points: int = 60) -> dict[str, stats.Curve]:
    """{label: Curve} of each run (each grid point) from its metrics.csv."""
    import pandas as pd

    curves = {}
    for path in map(Path, paths):
        csv = path / "metrics.csv"
        if not csv.is_file():
            raise QlearnError(f"{path} has no metrics.csv; give a run folder written by `qlearn train`.")
        try:
            frame = pd.read_csv(csv)
        except (OSError, ValueError) as error:
            raise QlearnError(f"{csv} is unreadable ({error}).") from None
        if column not in frame.columns or frame.empty:
            raise QlearnError(f"{csv} has no {column!r} rows to plot.")
        matrices = episode_matrix(frame, column)
        for point, matrix in matrices.items():
            label = str(path) if len(matrices) == 1 else f"{path}#{point}"
            curves[label] = stats.sample_efficiency_curve(matrix, window=window, points=points, reps=500)
    return curves


# -- grids: envs with a grid_layout() (FrozenLake, CliffWalking, Taxi) -------------------------------------------------------------
def grid_layout(env) -> dict[str, Any] | None:
    """How an env's states lie on a grid (the env's own `grid_layout()`: shape, the direction of
    each move action, tile letters), or None for an env not drawn on a grid."""
    layout = getattr(env, "grid_layout", None)
    return None if layout is None else layout()


def _require_layout(env) -> dict[str, Any]:
    layout = grid_layout(env)
    if layout is None:
        raise QlearnError(f"{env.spec.id} is not drawn on a grid; qvalues, policy and cliff-paths plots know "
                          "Taxi, FrozenLake and CliffWalking.")
    return layout


def _greedy_glyphs(q_cells: np.ndarray, moves) -> np.ndarray:
    """[..., A] Q-values -> [...] glyph of the greedy action ('·' where every action ties)."""
    best = np.argmax(q_cells, axis=-1)
    tied = np.all(q_cells == q_cells[..., :1], axis=-1)
    glyphs = np.array([ARROWS.get(move, move) for move in moves], dtype=object)[best]
    return np.where(tied, "\u00b7", glyphs)


def _draw_cells(ax, values: np.ndarray | None, glyphs: np.ndarray, tiles: np.ndarray | None, blocked=(),
                vmin=None, vmax=None, cmap="viridis"):
    """One grid: a heat map of `values` (or the map's tiles) with a glyph in each open cell."""
    rows, cols = glyphs.shape
    if values is not None:
        image = ax.imshow(values, cmap=cmap, vmin=vmin, vmax=vmax)
    else:
        colors = {"H": 0.15, "C": 0.15, "G": 0.6, "S": 0.8}
        shade = np.vectorize(lambda t: colors.get(t, 1.0))(tiles) if tiles is not None else np.ones(glyphs.shape)
        image = ax.imshow(shade, cmap="Blues_r", vmin=0, vmax=1.4)
    for r in range(rows):
        for c in range(cols):
            tile = tiles[r, c] if tiles is not None else " "
            text = tile if tile in blocked else glyphs[r, c]
            ax.text(c, r, text, ha="center", va="center", fontsize=10, color="white" if values is not None else "black")
    ax.set_xticks(range(cols))
    ax.set_yticks(range(rows))
    ax.tick_params(labelsize=6)
    return image


def plot_qvalues(qtable: np.ndarray, env, title: str = "", show_values: bool = True) -> Figure:
    """max_a Q(s, a) as a heat map with the greedy action in each cell; qtable: [S, A] of one lane.

    Taxi draws one 5x5 panel per passenger location (rows: R, G, Y, B, in taxi) and destination
    (columns), with P and D for pickup and dropoff.
    """
    layout = _require_layout(env)
    qtable = np.asarray(qtable, float)
    if layout.get("taxi"):
        return _plot_taxi(qtable, title, show_values, layout["moves"])
    shape = layout["shape"]
    figure = Figure(figsize=(max(5, shape[1] * 0.7), max(3, shape[0] * 0.7) + 0.8))
    ax = figure.subplots()
    values = qtable.max(axis=1).reshape(shape) if show_values else None
    glyphs = _greedy_glyphs(qtable, layout["moves"]).reshape(shape)
    image = _draw_cells(ax, values, glyphs, layout["tiles"], layout["blocked"])
    if show_values:
        figure.colorbar(image, ax=ax, shrink=0.8, label="max Q")
    ax.set_title(title or f"{env.spec.id}: {'max Q and ' if show_values else ''}greedy action")
    return figure


def _plot_taxi(qtable: np.ndarray, title: str, show_values: bool, moves) -> Figure:
    from qlearn.envs.taxi import LOCS, encode

    names = ("R", "G", "Y", "B")
    figure = Figure(figsize=(11, 13))
    axes = figure.subplots(5, 4)
    rows, cols = np.meshgrid(np.arange(5), np.arange(5), indexing="ij")
    best = qtable.max(axis=1)
    vmin, vmax = float(best.min()), float(best.max())
    image = None
    for pass_loc in range(5):
        for dest in range(4):
            ax = axes[pass_loc, dest]
            states = encode(rows, cols, pass_loc, dest)
            glyphs = _greedy_glyphs(qtable[states], moves)
            image = _draw_cells(ax, best[states] if show_values else None, glyphs, None, vmin=vmin, vmax=vmax)
            for index, (r, c) in enumerate(LOCS):
                ax.text(c - 0.42, r - 0.3, names[index], fontsize=6, color="orange")
            where = "in taxi" if pass_loc == 4 else f"at {names[pass_loc]}"
            ax.set_title(f"passenger {where}, to {names[dest]}", fontsize=8)
    if show_values and image is not None:
        figure.colorbar(image, ax=axes, shrink=0.5, label="max Q")
    figure.suptitle(title or "Taxi: max Q and greedy action (P pickup, D dropoff, \u00b7 untrained)")
    return figure


def greedy_path(qtable: np.ndarray, env, start: int, max_steps: int = 200) -> list[int]:
    """States visited by the greedy policy (first best action) from `start`, following each action's
    most likely outcome, until a terminal state, a repeat, or `max_steps`."""
    table = env.transition_table()
    probs, next_state, terminated = (np.asarray(a) for a in (table.probs, table.next_state, table.terminated))
    path, state = [start], start
    for _ in range(max_steps):
        action = int(np.argmax(qtable[state]))
        k = int(np.argmax(probs[state, action]))
        state = int(next_state[state, action, k])
        path.append(state)
        if terminated[path[-2], action, k] or state in path[:-1]:
            break
    return path


def plot_paths(paths: dict[str, list[int]], env, title: str = "") -> Figure:
    """Greedy paths {label: [states]} drawn over the grid's map (e.g. SARSA vs Q-learning on the cliff)."""
    layout = _require_layout(env)
    if layout.get("taxi"):
        raise QlearnError("cliff-paths draws a path on a single grid; use CliffWalking or FrozenLake runs.")
    shape = layout["shape"]
    figure = Figure(figsize=(max(5, shape[1] * 0.7), max(3, shape[0] * 0.7) + 0.8))
    ax = figure.subplots()
    _draw_cells(ax, None, np.full(shape, ""), layout["tiles"], set(layout["tiles"].ravel()) - {" ", "F"})
    for index, (label, states) in enumerate(paths.items()):
        r, c = np.divmod(np.asarray(states), shape[1])
        offset = (index - (len(paths) - 1) / 2) * 0.12
        ax.plot(c + offset, r + offset, "-o", color=COLORS[index % len(COLORS)], markersize=3, label=label)
    ax.legend(loc="upper left", bbox_to_anchor=(0, -0.08), fontsize=8, ncol=2)
    ax.set_title(title or f"{env.spec.id}: greedy path from the start")
    return figure


# -- schedules -------------------------------------------------------------------------------------
def schedule_curves(record: dict, frame=None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{"epsilon": (episodes, values), "alpha": ...} of the first grid point, from run.json's config.

    Per-step schedules are placed by the mean episode length in metrics.csv (`frame`), if given.
    """
    from qlearn.schedules import constant, exponential
    from qlearn.training.config import schedule_from_dict

    config = record["config"]
    point = (record.get("points") or [config])[0]
    episodes = np.arange(int(config["episodes"]))
    steps = episodes * 0.0
    if frame is not None and len(frame):
        lengths = frame[frame["point"] == frame["point"].min()].groupby("episode")["length"].mean().to_numpy(float)
        steps = np.concatenate([[0.0], np.cumsum(lengths)])[: len(episodes)]
        steps = np.pad(steps, (0, len(episodes) - len(steps)), mode="edge")

    def build(name: str, decay=None):
        value = point.get(name, config.get(name))
        if isinstance(value, dict):
            return schedule_from_dict(value)
        if decay is not None:
            return exponential(value, decay, end=point.get("epsilon_min", 0.0), per="episode")
        return constant(value)

    out = {}
    for name, schedule in (("epsilon", build("epsilon", point.get("epsilon_decay"))), ("alpha", build("alpha"))):
        values = np.asarray(schedule(steps, episodes.astype(float)), float)
        out[name] = (episodes, np.broadcast_to(values, episodes.shape))
    return out


def plot_schedules(schedules: dict[str, dict[str, tuple]], chunk_logs: dict[str, list] | None = None) -> Figure:
    """Epsilon and alpha over training; schedules: {run label: schedule_curves(...)}; chunk log dots."""
    figure = Figure(figsize=(7, 5))
    axes = figure.subplots(2, 1, sharex=True)
    for index, (label, curves) in enumerate(schedules.items()):
        color = COLORS[index % len(COLORS)]
        for ax, name in zip(axes, ("epsilon", "alpha")):
            x, y = curves[name]
            ax.plot(x, y, color=color, label=label)
            chunks = (chunk_logs or {}).get(label) or []
            dots = [(c["episodes_done_mean"], c[name]) for c in chunks if name in c]
            if dots:
                ax.plot(*zip(*dots), "o", color=color, markersize=4)
            ax.set_ylabel(name)
            ax.grid(alpha=0.3)
    axes[-1].set_xlabel("episode")
    axes[0].set_title("schedules over training (dots: mean over lanes at the end of each chunk)")
    axes[0].legend(fontsize=8)
    return figure


# -- bandits and profiles ------------------------------------------------------------------------------
def plot_regret(curves: dict[str, np.ndarray], bound: np.ndarray | None = None, title: str = "") -> Figure:
    """Cumulative regret per strategy; curves: {name: [horizon]} or {name: [runs, horizon]} (mean with
    a 2.5-97.5 percentile band); bound: [horizon] the Lai-Robbins lower bound, dashed."""
    figure = Figure(figsize=(7, 4))
    ax = figure.subplots()
    for index, (name, curve) in enumerate(curves.items()):
        curve = np.asarray(curve, float)
        color = COLORS[index % len(COLORS)]
        t = np.arange(1, curve.shape[-1] + 1)
        if curve.ndim == 2:
            low, high = np.percentile(curve, [2.5, 97.5], axis=0)
            ax.fill_between(t, low, high, color=color, alpha=0.2, linewidth=0)
            curve = curve.mean(axis=0)
        ax.plot(t, curve, color=color, label=name)
    if bound is not None:
        bound = np.asarray(bound, float)
        ax.plot(np.arange(1, bound.size + 1), bound, "k--", label="Lai-Robbins bound")
    ax.set_xlabel("round")
    ax.set_ylabel("cumulative regret")
    ax.set_title(title or "regret of bandit strategies")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return figure


def plot_ab_vs_bandit(clicks: dict[str, float], errors: dict[str, tuple[float, float]] | None = None,
                      title: str = "", ylabel: str = "clicks") -> Figure:
    """Total clicks of an A/B test and of bandit strategies as bars; errors: {name: (low, high)}."""
    figure = Figure(figsize=(6, 4))
    ax = figure.subplots()
    names = list(clicks)
    values = np.asarray([clicks[n] for n in names], float)
    ax.bar(names, values, color=[COLORS[i % len(COLORS)] for i in range(len(names))])
    if errors:
        low = [values[i] - errors[n][0] if n in errors else 0 for i, n in enumerate(names)]
        high = [errors[n][1] - values[i] if n in errors else 0 for i, n in enumerate(names)]
        ax.errorbar(names, values, yerr=[low, high], fmt="none", ecolor="black", capsize=4)
    for i, value in enumerate(values):
        ax.text(i, value, f"{value:,.0f}", ha="center", va="bottom", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title or "A/B test vs bandits")
    return figure


def plot_performance_profiles(profiles: dict[str, stats.Profile], xlabel: str = "score") -> Figure:
    """Fraction of seeds with score > tau for each agent, with its 95% band."""
    figure = Figure(figsize=(7, 4))
    ax = figure.subplots()
    for index, (name, profile) in enumerate(profiles.items()):
        color = COLORS[index % len(COLORS)]
        ax.step(profile.taus, profile.fraction, where="post", color=color, label=name)
        ax.fill_between(profile.taus, profile.low, profile.high, step="post", color=color, alpha=0.2, linewidth=0)
    ax.set_xlabel(f"{xlabel} threshold \u03c4")
    ax.set_ylabel("fraction of seeds with score > \u03c4")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return figure


# -- from run folders ------------------------------------------------------------------------------
def profiles_of(paths, metric: str = "return") -> tuple[dict[str, stats.Profile], str]:
    """Performance profiles of each run's per-seed scores (normalised when the envs differ)."""
    from qlearn.analysis.compare import _normalise_entries, read_entries

    entries = read_entries(paths, metric)
    normalised = len({entry.env_id for entry in entries}) > 1
    if normalised:
        _normalise_entries(entries, metric)
    everything = np.concatenate([entry.scores for entry in entries])
    low, high = float(everything.min()), float(everything.max())
    pad = 0.05 * (high - low) or 1.0
    taus = np.linspace(low - pad, high + pad, 101)
    profiles = {entry.label: stats.performance_profile(entry.scores, taus, reps=500) for entry in entries}
    return profiles, f"normalised {metric}" if normalised else metric


def figure_for(paths, kind: str, window: int = 100, lane: int = 0) -> Figure:
    """The figure of one plot kind for the run folders `paths`."""
    if kind not in KINDS:
        raise QlearnError(f"Unknown plot kind {kind!r}; choose one of {', '.join(KINDS)}.")
    paths = [Path(p) for p in paths]
    if not paths:
        raise QlearnError("Give at least one run folder to plot.")
    if kind == "curve":
        return plot_learning_curves(learning_curves(paths, window=window),
                                    ylabel=f"return (rolling mean of {window} episodes)")
    if kind == "profile":
        profiles, label = profiles_of(paths)
        return plot_performance_profiles(profiles, xlabel=label)
    from qlearn.runs.contents import load, read_record

    if kind == "schedule":
        import pandas as pd

        schedules, logs = {}, {}
        for path in paths:
            record = read_record(path)
            frame = pd.read_csv(path / "metrics.csv") if (path / "metrics.csv").is_file() else None
            schedules[str(path)] = schedule_curves(record, frame)
            logs[str(path)] = record.get("chunks", [])
        return plot_schedules(schedules, logs)
    loaded = [load(path) for path in paths]
    for run in loaded:
        if run.qtable is None:
            raise QlearnError(f"{run.path} is a run of the random agent, which has no Q-table to draw.")
        if not 0 <= lane < run.qtable.shape[0]:
            raise QlearnError(f"--lane {lane} is not a lane of {run.path}; it has lanes 0-{run.qtable.shape[0] - 1}.")
    if kind in ("qvalues", "policy"):
        if len(loaded) > 1:
            raise QlearnError(f"--kind {kind} draws one run; give one run folder (got {len(loaded)}).")
        run = loaded[0]
        return plot_qvalues(run.qtable[lane], run.env, show_values=kind == "qvalues",
                            title=f"{run.path} ({run.config.algo}, lane {lane})")
    envs = {run.env.spec.id for run in loaded}
    if len(envs) > 1:
        raise QlearnError(f"cliff-paths draws runs of one env on one grid, got {', '.join(sorted(envs))}.")
    layout = _require_layout(loaded[0].env)
    if layout.get("taxi"):
        raise QlearnError("cliff-paths draws a path on a single grid; use CliffWalking or FrozenLake runs.")
    paths_by_label = {f"{run.path.name} ({run.config.algo})": greedy_path(run.qtable[lane], run.env, layout["start"])
                      for run in loaded}
    return plot_paths(paths_by_label, loaded[0].env)


def plot_runs(paths, kind: str, out, window: int = 100, lane: int = 0) -> Path:
    """Draw `kind` for the run folders and save it to `out` (.png or .svg)."""
    out = Path(out)
    if out.suffix.lower() not in FORMATS:
        raise QlearnError(f"Cannot write {out}: give a .png or .svg file name.")
    if kind not in KINDS:
        raise QlearnError(f"Unknown plot kind {kind!r}; choose one of {', '.join(KINDS)}.")
    return save(figure_for(paths, kind, window=window, lane=lane), out)
