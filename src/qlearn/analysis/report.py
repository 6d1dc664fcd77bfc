"""`qlearn report`: one self-contained HTML page about some runs.

The page holds each run's config, the comparison table (`qlearn.analysis.compare`), the plots
(`qlearn.analysis.plots`) as base64 PNG data URIs, and each env's optimum and random baseline.
Its CSS is inline; it has no scripts and no external URLs, so it opens from disk in any browser.
"""

from __future__ import annotations

import base64
import datetime as _dt
import json
from pathlib import Path

from qlearn.analysis import compare as _compare
from qlearn.analysis import plots
from qlearn.analysis.html_page import escape as _e, number as _num, page, table as _table
from qlearn.errors import QlearnError


def _image(figure, caption: str) -> str:
    data = base64.b64encode(plots.png_bytes(figure)).decode("ascii")
    return (f'<figure><img src="data:image/png;base64,{data}" alt="{_e(caption)}">'
            f"<figcaption>{_e(caption)}</figcaption></figure>")


def comparison_section(comparison) -> str:
    """The comparison table, P(improvement) and the verdict as HTML."""
    rows = []
    for entry in comparison.entries:
        solved = "-" if entry.solved_fraction is None else f"{entry.solved_fraction:.0%}"
        rows.append([_e(entry.label), _e(entry.env_id), _e(entry.algo), str(entry.scores.size),
                     f"{_num(entry.iqm.value)} [{_num(entry.iqm.low)}, {_num(entry.iqm.high)}]",
                     _num(float(entry.scores.mean())), solved, _num(entry.distance_to_optimum)])
    scale = " (normalised: random 0, optimum 1)" if comparison.normalised else ""
    parts = [f"<p>Metric: <b>{_e(comparison.metric)}</b>{_e(scale)}, one number per seed (the greedy "
             "evaluation after training; the exact expected return where the env has a transition table).</p>",
             _table(["run", "env", "algo", "seeds", "IQM [95% CI]", "mean", "solved", "to optimum"], rows, left=3)]
    if len(comparison.entries) > 1:
        labels = [entry.label for entry in comparison.entries]
        matrix = []
        for x in labels:
            cells = []
            for y in labels:
                est = comparison.improvement.get((x, y))
                cells.append("" if est is None else f"{est.value:.2f} [{est.low:.2f}, {est.high:.2f}]")
            matrix.append([_e(x), *cells])
        parts.append("<p>P(row beats column): the chance that a seed of the row's run scores better than a "
                     "seed of the column's (ties count half), with its 95% bootstrap interval.</p>")
        parts.append(_table(["", *[f"#{i + 1} {label}" for i, label in enumerate(labels)]], matrix))
    if comparison.winner is None:
        parts.append(f'<p class="nowinner">No winner: {_e(comparison.reason)}.</p>')
    else:
        parts.append(f'<p class="winner">Winner: <b>{_e(comparison.winner)}</b> ({_e(comparison.reason)}).</p>')
    parts.append(f'<p class="note">Rule: {_e(_compare.WINNER_RULE)}.</p>')
    return "\n".join(parts)


def baselines_section(entries) -> str:
    """Each env's optimum (value iteration), random baseline and reward threshold."""
    rows, seen = [], set()
    for entry in entries:
        if entry.env_id in seen:
            continue
        seen.add(entry.env_id)
        evaluation = entry.evaluation
        optimum = evaluation.get("optimal") or {}
        random_ = evaluation.get("random") or {}
        rows.append([_e(entry.env_id), _num(random_.get("mean_return")), _num(optimum.get("mean_return")),
                     _num(optimum.get("horizon_optimum")), _num(evaluation.get("reward_threshold")),
                     _num(random_.get("success_rate"), 3), _num(optimum.get("success_rate"), 3)])
    return _table(["env", "random return", "optimal return", "best within time limit", "reward_threshold",
                   "random success", "optimal success"], rows)


def config_section(entry) -> str:
    """A run's config and timings as a definition table and JSON."""
    record = entry.record
    config = record["config"]
    summary_rows = [[_e(k), _e(v)] for k, v in (
        ("env", config.get("env")), ("algo", config.get("algo")), ("episodes", config.get("episodes")),
        ("seeds", config.get("seeds")), ("seed", config.get("seed")), ("alpha", config.get("alpha")),
        ("gamma", config.get("gamma")), ("epsilon", config.get("epsilon")),
        ("epsilon_decay", config.get("epsilon_decay")), ("grid points", len(record.get("points") or [])),
        ("status", record.get("status")), ("created", record.get("created")),
        ("train seconds", _num((record.get("timings") or {}).get("train_seconds"))))]
    return (f"<h3>{_e(entry.run_dir)}</h3>" + _table(["field", "value"], summary_rows, left=2)
            + f"<details><summary>full config</summary><pre>{_e(json.dumps(config, indent=2))}</pre></details>")


def _plots_section(paths, entries) -> str:
    """Learning curves, profiles, schedules, and per-run Q-values / paths where the env is a grid."""
    from qlearn.runs.contents import load

    figures = [_image(plots.figure_for(paths, "curve"), "Learning curves: IQM over seeds of the rolling mean "
                      "of 100 episode returns, 95% bootstrap band"),
               _image(plots.figure_for(paths, "profile"), "Performance profiles of the per-seed evaluation, 95% band"),
               _image(plots.figure_for(paths, "schedule"), "Epsilon and alpha over training")]
    loaded = []
    for path in paths:
        run = load(path)
        if run.qtable is not None and plots.grid_layout(run.env) is not None:
            loaded.append(run)
            figures.append(_image(plots.plot_qvalues(run.qtable[0], run.env, title=f"{path}: max Q, greedy action"),
                                  f"{path}: max Q and the greedy action of seed 0"))
    grid_runs = [run for run in loaded if not plots.grid_layout(run.env).get("taxi")]
    if grid_runs and len({run.env.spec.id for run in grid_runs}) == 1:
        layout = plots.grid_layout(grid_runs[0].env)
        paths_by_label = {f"{run.path.name} ({run.config.algo})": plots.greedy_path(run.qtable[0], run.env, layout["start"])
                          for run in grid_runs}
        figures.append(_image(plots.plot_paths(paths_by_label, grid_runs[0].env), "Greedy paths from the start (seed 0)"))
    return "\n".join(figures)


def render(paths, metric: str = "return", normalise: bool = False) -> str:
    """The report's HTML for the run folders `paths`."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise QlearnError("Give at least one run folder to report on.")
    comparison = _compare.compare(paths, metric=metric, normalise=normalise)
    runs_html = "\n".join(config_section(entry) for entry in comparison.entries if entry.point in (None, 0))
    stamp = _dt.datetime.now().isoformat(timespec="seconds")
    title = f"qlearn report: {len(paths)} run{'s' if len(paths) > 1 else ''}"
    return page(title, f"""<h1>qlearn report</h1>
<p class="note">{len(paths)} run folder(s), written {_e(stamp)}. The unit of statistics is the seed.</p>
<h2>Comparison</h2>
{comparison_section(comparison)}
<h2>Optimum and random baseline</h2>
{baselines_section(comparison.entries)}
<h2>Plots</h2>
{_plots_section(paths, comparison.entries)}
<h2>Runs</h2>
{runs_html}""")


def write_report(paths, out, metric: str = "return", normalise: bool = False) -> Path:
    """Write the report for `paths` to `out` (an .html file); the path written."""
    out = Path(out)
    if out.suffix.lower() not in (".html", ".htm"):
        raise QlearnError(f"Cannot write {out}: the report is an .html file.")
    text = render(paths, metric=metric, normalise=normalise)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    return out
