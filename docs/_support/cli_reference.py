"""The reference of the `qlearn` command, generated from its Typer app while the site is built.

Typer's own Markdown generator (what `typer qlearn.cli utils docs` prints) walks the command tree,
so every command, argument, option, type and default on the page is the command's own. The app is
imported only when the page is built; if the CLI moves, `from qlearn.cli import app` is the one line
to change.
"""

from __future__ import annotations


def markdown() -> str:
    """Markdown of every `qlearn` command: usage, arguments and options (headings from level 2)."""
    import typer
    from typer.cli import get_docs_for_click

    from qlearn.cli import app

    command = typer.main.get_command(app)
    context = typer.Context(command, info_name="qlearn")
    text = get_docs_for_click(obj=command, ctx=context, name="qlearn")
    # The generator's first line is a level-1 title; the page has its own.
    return text.split("\n", 1)[1]
