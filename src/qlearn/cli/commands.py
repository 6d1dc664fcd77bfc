"""The `qlearn` command: a thin Typer layer over the public API.

Every command takes `--json` for a machine-readable summary on stdout. Bad input is one sentence
on stderr and exit status 2, never a traceback. Help, `--version`, `qlearn runs` and the bad-input
errors found before work starts import no JAX: each command imports the library (through
`qlearn.cli._api`) only once it does its work.
"""

from __future__ import annotations


import typer
from typer.core import TyperGroup

import qlearn.cli.analysis as analysis
import qlearn.cli.bandit as bandit
import qlearn.cli.cache as cache
import qlearn.cli.leaderboard as leaderboard
import qlearn.cli.results as results
import qlearn.cli.train as train
import qlearn.cli.serve as serve
import qlearn.cli.tune as tune
from qlearn.cli.common import APP_SETTINGS, console
from qlearn.cli.lazy import LazyCommand
from qlearn.interrupts import files_may_be_written

# Commands that write nothing before their run takes Ctrl-C over (`qlearn.run`'s CtrlC, `tune`'s
# folder), so a press until then may end them saying nothing was written; every other command
# may write as soon as it starts, so Ctrl-C is Python's own there.
QUIET_UNTIL_THEIR_RUN = ("train", "quickstart", "tune")


class QlearnGroup(TyperGroup):
    """The root group: Typer's, plus `train` and `tune`, whose options are built when they run."""

    ORDER = ("quickstart", "train", "eval", "optimal", "runs", "leaderboard", "watch", "compare", "plot", "report", "bandit",
             "tune", "serve", "cache")

    def __init__(self, **settings):
        super().__init__(**settings)
        self.add_command(LazyCommand("train", train.TRAIN_HELP, train.train_command))
        self.add_command(LazyCommand("tune", tune.TUNE_HELP, tune.tune_command))

    def list_commands(self, ctx) -> list[str]:
        known = [name for name in self.ORDER if name in self.commands]
        return known + [name for name in self.commands if name not in known]


app = typer.Typer(cls=QlearnGroup, **APP_SETTINGS)


def _print_version(asked: bool) -> None:
    if asked:
        from qlearn import __version__

        console.print(f"qlearn {__version__}", highlight=False)
        raise typer.Exit()


@app.callback()
def root(ctx: typer.Context,
         version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                      help="Print qlearn's version and exit.")):
    """Q-learning that is fast and honest: compiled multi-seed training, Gymnasium-exact environments,
    the random baseline and the true optimum beside every result."""
    if ctx.invoked_subcommand not in QUIET_UNTIL_THEIR_RUN:
        files_may_be_written()


app.command("quickstart")(train.quickstart_command)
app.command("eval")(results.eval_command)
app.command("optimal")(results.optimal_command)
app.command("runs")(results.runs_command)
app.command("leaderboard", help=leaderboard.LEADERBOARD_HELP)(leaderboard.leaderboard_command)
app.command("watch")(results.watch_command)
app.command("compare", help=analysis.COMPARE_HELP)(analysis.compare_command)
app.command("plot")(analysis.plot_command)
app.command("report")(analysis.report_command)
app.add_typer(bandit.bandit_app, name="bandit",
              help="Bandits for ad selection: simulate strategies, A/B tests, offline evaluation.")
app.add_typer(serve.serve_app, name="serve")
app.add_typer(cache.cache_app, name="cache", help="The cache of compiled programs and per-env values: where, how big, clear.")


def main() -> None:
    app()
