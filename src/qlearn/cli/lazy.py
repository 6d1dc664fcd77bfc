"""A command whose options are built only when it is run or asked for its own help.

`qlearn --help` lists every command with its one-line help; building `train`'s options reads the
config dataclasses, which may import the library, so `train` and `tune` wait until they are used.
Whatever asks the stand-in for its parameters (the generated CLI reference, shell completion)
gets the real command's: `params` is built on first use, never at start-up.
"""

from __future__ import annotations

import functools
from typing import Any, Callable

import typer
from typer.core import TyperCommand


class LazyCommand(TyperCommand):
    """Stands in for the command `build()` returns, with only its name and help until it runs.

    Args:
        name: the command's name.
        help: its help; the first sentence shows in the parent's command list.
        build: returns the real command's function (what `app.command()` would decorate).
    """

    def __init__(self, name: str, help: str, build: Callable[[], Callable[..., Any]], **settings: Any):
        self.build = build
        super().__init__(name, help=help, **settings)

    @functools.cached_property
    def command(self) -> TyperCommand:
        app = typer.Typer(add_completion=False, rich_markup_mode="rich")
        app.command(self.name, help=self.help)(self.build())
        return typer.main.get_command(app)

    @property
    def params(self) -> list:
        """The real command's arguments and options (built on first use)."""
        return self.command.params

    @params.setter
    def params(self, value: list) -> None:
        # click.Command.__init__ sets the stand-in's own (none); the real command's are the ones.
        pass

    def make_context(self, info_name, args, parent=None, **extra):
        # The group invokes `sub_ctx.command`, so the real command parses, helps and runs.
        return self.command.make_context(info_name, args, parent=parent, **extra)
