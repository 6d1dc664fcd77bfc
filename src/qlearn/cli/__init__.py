"""The `qlearn` command (`qlearn.cli.app`); `main()` runs it. See `qlearn.cli.app` for the layout.

This module imports nothing else, so that `main()` takes Ctrl-C over before the command's imports
(`qlearn.interrupts.exit_quietly_until_writing`); `app` and `run_training` load on first use.
"""

import importlib as _importlib

_LAZY = {"app": "qlearn.cli.app", "run_training": "qlearn.cli.job"}


def main() -> None:
    """Run the `qlearn` command on `sys.argv`."""
    from qlearn.interrupts import exit_quietly_until_writing

    exit_quietly_until_writing()  # first: a Ctrl-C while importing is one sentence, not a traceback
    from qlearn.cli.app import main as run_command

    run_command()


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'qlearn.cli' has no attribute {name!r}")
    value = getattr(_importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value


__all__ = ["app", "main", "run_training"]
