"""`qlearn leaderboard`: the runs under a folder as a score sheet per env (`qlearn.analysis.leaderboard`)."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

import qlearn.cli._api as _api
from qlearn.cli.common import JSON_HELP, console, emit_json, errors, friendly
from qlearn.errors import QlearnError

LEADERBOARD_HELP = ("A score sheet per env of every run under --runs, best first: episodes to solve, the best "
                    "100-episode mean and the greedy evaluation with 95% intervals over seeds, beside the random "
                    "policy, the optimum, the threshold and published figures.")


@friendly
def leaderboard_command(
    envs: Optional[List[str]] = typer.Argument(None, metavar="ENV",
                                               help="Env ids to show (default: every env with a run)."),
    runs: Path = typer.Option(Path("runs"), "--runs", help="Folder holding run folders (where `qlearn runs` looks)."),
    markdown: bool = typer.Option(False, "--markdown", help="Print Markdown tables (for a wiki or a README)."),
    html: Optional[Path] = typer.Option(None, "--html", help="Write a self-contained HTML page here."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """A score sheet per env of every run under --runs, best first, beside reference rows."""
    if sum([markdown, html is not None, as_json]) > 1:
        raise QlearnError("Give one of --markdown, --html FILE and --json (the terminal table is the default).")
    if html is not None and html.suffix.lower() not in (".html", ".htm"):
        raise QlearnError(f"Cannot write {html}: the leaderboard page is an .html file (e.g. --html board.html).")
    wanted = [_api.ENV_ALIASES.get(env, env) for env in envs or []]  # runs record the current id
    board = _api.library("qlearn.analysis.leaderboard").leaderboard(wanted, runs=runs)
    for problem in board.skipped:
        errors.print(problem, highlight=False, soft_wrap=True, markup=False)
    if as_json:
        return emit_json(board.to_dict())
    pages = _api.library("qlearn.analysis.leaderboard_pages")
    if markdown:
        return console.print(pages.to_markdown(board), highlight=False, markup=False, soft_wrap=True)
    if html is not None:
        html.parent.mkdir(parents=True, exist_ok=True)
        html.write_text(pages.to_html(board), encoding="utf-8")
        return console.print(f"Wrote {html}", highlight=False, markup=False, soft_wrap=True)
    console.print(pages.to_text(board, console.width), highlight=False, markup=False, soft_wrap=True)
