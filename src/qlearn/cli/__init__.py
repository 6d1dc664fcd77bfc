"""The `qlearn` command (`qlearn.cli.app`); `main()` runs it. See `qlearn.cli.app` for the layout."""

from qlearn.cli.app import app, main
from qlearn.cli.job import run_training

__all__ = ["app", "main", "run_training"]
