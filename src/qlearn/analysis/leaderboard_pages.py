"""The leaderboard (`qlearn.analysis.leaderboard`) as text: a terminal table, Markdown and an HTML page.

Each board is the env's entries best first, then its reference rows; every renderer says how the
numbers are made (the window, the interval, the order) once, under the boards.
"""

from __future__ import annotations

import datetime as _dt
import textwrap
from pathlib import Path

from qlearn.analysis.html_page import escape, page, table
from qlearn.analysis.leaderboard import INTERVAL, SORTED_BY, WINDOW, Board, Entry, Leaderboard, Reference, Score

HOW = (f"solved at: the first episode whose last {WINDOW} training returns average at least the threshold "
       f"(median over seeds; seeds solved in brackets). best {WINDOW}: the best mean of {WINDOW} consecutive "
       f"training returns. greedy: the evaluation after training (the exact expected return where the env has "
       f"a table). Intervals: {INTERVAL}. Sorted by {SORTED_BY}.")


# -- cells ---------------------------------------------------------------------------------------
def number(value: float | None) -> str:
    """Two decimals below 1,000 in size, one above (returns of LunarLander and of Taxi both read)."""
    if value is None:
        return "-"
    return f"{value:,.1f}" if abs(value) >= 1000 else f"{value:,.2f}"


def interval(score: Score | None) -> str:
    return "" if score is None or score.low is None else f"[{number(score.low)}, {number(score.high)}]"


def with_interval(score: Score | None) -> str:
    """"215.30 [201.20, 230.10]"; "-" when there is no score."""
    if score is None:
        return "-"
    return f"{number(score.mean)} {interval(score)}".strip()


def solved_cell(entry: Entry) -> str:
    """"412 (5/5)": the median episode to solve and the seeds that solved; "- (1/5)" short of half."""
    median = "-" if entry.solved_median is None else f"{entry.solved_median:,.0f}"
    return f"{median} ({entry.solved_seeds}/{entry.seeds})"


def wall(seconds: float | None) -> str:
    """12.3 s, 6m12s, 1h02m."""
    if seconds is None:
        return "-"
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, secs = divmod(int(round(seconds)), 60)
    return f"{minutes}m{secs:02d}s" if minutes < 60 else f"{minutes // 60}h{minutes % 60:02d}m"


def reference_value(reference: Reference) -> str:
    spread = "" if reference.spread is None else f" +- {number(reference.spread)}"
    return f"{number(reference.value)}{spread}"


def threshold_text(board: Board) -> str:
    return "no threshold: nothing counts as solved" if board.threshold is None else f"threshold {number(board.threshold)}"


# -- the terminal --------------------------------------------------------------------------------
TEXT_COLUMNS = ("#", "algo", "solved at", f"best {WINDOW} [95% CI]", "greedy [95% CI]", "seeds", "wall")
TEXT_RIGHT = {"#", "solved at", "seeds", "wall"}


def to_text(board_set: Leaderboard, width: int = 80) -> str:
    """Every board as an aligned table, each entry's settings, folder and GIF on lines below it;
    a row wider than `width` puts its intervals on one more line."""
    blocks = [_text_board(board, width) for board in board_set.boards]
    blocks += [f"{env}: no finished runs under {board_set.root}/." for env in board_set.missing]
    if not blocks:
        return f"No finished runs under {board_set.root}/ yet; try `qlearn quickstart`."
    return "\n\n".join(blocks) + "\n\n" + _wrap(HOW, width)


def _text_board(board: Board, width: int) -> str:
    rows = [{"#": str(rank), "algo": entry.algo, "solved at": solved_cell(entry),
             TEXT_COLUMNS[3]: with_interval(entry.best_window), "greedy [95% CI]": with_interval(entry.greedy),
             "seeds": str(entry.seeds), "wall": wall(entry.wall_seconds)}
            for rank, entry in enumerate(board.entries, 1)]
    widths = {name: max(len(name), *(len(row[name]) for row in rows)) for name in TEXT_COLUMNS}
    wide = 2 + sum(widths.values()) + 2 * (len(TEXT_COLUMNS) - 1) > width
    if wide:  # the intervals go on a line of their own
        for row, entry in zip(rows, board.entries):
            row[TEXT_COLUMNS[3]], row["greedy [95% CI]"] = number(entry.best_window.mean), (
                "-" if entry.greedy is None else number(entry.greedy.mean))
        widths = {name: max(len(name), *(len(row[name]) for row in rows)) for name in TEXT_COLUMNS}

    def line(cells: dict[str, str]) -> str:
        return "  " + "  ".join(cells[n].rjust(widths[n]) if n in TEXT_RIGHT else cells[n].ljust(widths[n])
                                for n in TEXT_COLUMNS).rstrip()

    lines = [f"{board.env}: {len(board.entries)} run(s), best first; {threshold_text(board)}",
             line({name: name for name in TEXT_COLUMNS})]
    indent = "     "
    for row, entry in zip(rows, board.entries):
        lines.append(line(row))
        if wide and (interval(entry.best_window) or interval(entry.greedy)):
            lines.append(f"{indent}95% CI: best {WINDOW} {interval(entry.best_window) or '-'}, "
                         f"greedy {interval(entry.greedy) or '-'}")
        lines += textwrap.wrap(entry.settings, width - 1, initial_indent=indent, subsequent_indent=indent)
        lines.append(f"{indent}{entry.label}" + (f"  gif {entry.gif}" if entry.gif else ""))
    if board.references:
        lines.append("  references")
        name_width = max(len(r.name) for r in board.references)
        for reference in board.references:
            source = reference.url or ("" if reference.source == "qlearn" else reference.source)
            row = f"{indent}{reference.name.ljust(name_width)}  {reference_value(reference)}"
            joined = f"{row}  {source}".rstrip()
            lines += [joined] if len(joined) <= width else [row, f"{indent}  {source}"]  # a long note goes below
    return "\n".join(lines)


def _wrap(text: str, width: int) -> str:
    return textwrap.fill(text, width=max(40, width - 1))


# -- Markdown ------------------------------------------------------------------------------------
def _md(text: str) -> str:
    """A Markdown table cell: pipes escaped, no line breaks."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def to_markdown(board_set: Leaderboard) -> str:
    """Every board as a Markdown table of entries and one of references (for a wiki or a README)."""
    parts = []
    for board in board_set.boards:
        parts.append(f"## {board.env}\n\n{len(board.entries)} run(s), best first; {threshold_text(board)}.\n")
        parts.append("| # | algo | settings | solved at | best 100 [95% CI] | greedy [95% CI] | seeds | wall | run | GIF |")
        parts.append("|---:|---|---|---:|---:|---:|---:|---:|---|---|")
        for rank, entry in enumerate(board.entries, 1):
            gif = f"[GIF]({Path(entry.gif).as_posix()})" if entry.gif else ""
            cells = [str(rank), entry.algo, entry.settings, solved_cell(entry), with_interval(entry.best_window),
                     with_interval(entry.greedy), str(entry.seeds), wall(entry.wall_seconds), f"`{entry.label}`"]
            parts.append("| " + " | ".join(_md(cell) for cell in cells) + f" | {gif} |")
        if board.references:
            parts.append("\n| reference | return | source |\n|---|---:|---|")
            for reference in board.references:
                source = f"[{reference.source}]({reference.url})" if reference.url else _md(reference.source)
                parts.append(f"| {_md(reference.name)} | {reference_value(reference)} | {source} |")
        parts.append("")
    parts += [f"No finished runs of {env} under `{board_set.root}/`.\n" for env in board_set.missing]
    if not board_set.boards and not board_set.missing:
        parts.append(f"No finished runs under `{board_set.root}/` yet.\n")
    parts.append(f"_{_md(HOW)}_\n")
    return "\n".join(parts)


# -- HTML ----------------------------------------------------------------------------------------
def to_html(board_set: Leaderboard) -> str:
    """The leaderboard as one self-contained page: inline CSS, no scripts, no external resources
    (a GIF is a link to its file beside the run, not embedded)."""
    sections = []
    for board in board_set.boards:
        rows = []
        for rank, entry in enumerate(board.entries, 1):
            gif = f'<a href="{escape(Path(entry.gif).resolve().as_uri())}">GIF</a>' if entry.gif else ""
            rows.append([str(rank), escape(entry.algo), escape(entry.settings), escape(entry.label),
                         escape(solved_cell(entry)), escape(with_interval(entry.best_window)),
                         escape(with_interval(entry.greedy)), str(entry.seeds), escape(wall(entry.wall_seconds)), gif])
        references = [[escape(r.name), escape(reference_value(r)),
                       f'<a href="{escape(r.url)}">{escape(r.source)}</a>' if r.url else escape(r.source)]
                      for r in board.references]
        sections.append(
            f"<h2>{escape(board.env)}</h2><p>{len(board.entries)} run(s), best first; {escape(threshold_text(board))}.</p>"
            + table(["#", "algo", "settings", "run", "solved at", "best 100 [95% CI]", "greedy [95% CI]", "seeds",
                     "wall", "GIF"], rows, left=4)
            + table(["reference", "return", "source"], references, left=1))
    sections += [f"<p>No finished runs of {escape(env)} under {escape(board_set.root)}/.</p>" for env in board_set.missing]
    if board_set.skipped:
        sections.append("<h2>Skipped</h2><ul>" + "".join(f"<li>{escape(s)}</li>" for s in board_set.skipped) + "</ul>")
    stamp = _dt.datetime.now().isoformat(timespec="seconds")
    body = (f"<h1>qlearn leaderboard</h1><p class=\"note\">The runs under {escape(board_set.root)}/, written "
            f"{escape(stamp)}.</p>" + "".join(sections) + f'<p class="note">{escape(HOW)}</p>')
    return page(f"qlearn leaderboard: {board_set.root}", body)
