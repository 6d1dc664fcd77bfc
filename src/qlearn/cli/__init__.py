"""The `qlearn` command: `app`, the Typer app `qlearn.cli.commands` builds; `main()` runs it.
See `qlearn.cli.commands` for the layout. (The module is not named `app`: importing a submodule
`qlearn.cli.app` would have replaced the name `app` here with the module.)

This module imports nothing else, so that `main()` takes Ctrl-C over before the command's imports
(`qlearn.interrupts.exit_quietly_until_writing`); `app` and `run_training` load on first use.
"""

from qlearn._lazy import lazy_names as _lazy_names

_LAZY = {"app": "qlearn.cli.commands", "run_training": "qlearn.cli.job"}


def main() -> None:
    """Run the `qlearn` command on `sys.argv`."""
    from qlearn.interrupts import exit_quietly_until_writing

    exit_quietly_until_writing()  # first: a Ctrl-C while importing is one sentence, not a traceback
    from qlearn.cli.commands import main as run_command

    run_command()


__getattr__, __dir__ = _lazy_names(__name__, _LAZY, remember=True)


__all__ = ["app", "main", "run_training"]
