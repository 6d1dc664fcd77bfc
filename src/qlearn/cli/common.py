"""What every `qlearn` sub-command shares: consoles, the bad-input wrapper and JSON output."""

from __future__ import annotations

import functools
import json
import numbers
import sys
from typing import Any

import typer
from rich.console import Console

from qlearn.errors import QlearnError

console = Console()
errors = Console(stderr=True)
JSON_HELP = "Print a machine-readable JSON summary instead of tables."
# Typer apps of every command group: rich help, no shell-completion options, help when bare.
APP_SETTINGS = {"add_completion": False, "no_args_is_help": True, "rich_markup_mode": "rich"}


def friendly(command):
    """Turn a QlearnError into one red sentence on stderr and exit status 2."""
    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except QlearnError as error:
            errors.print(f"[bold red]Error:[/] {error}", highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
    return wrapper


def _json_default(value):
    """numpy (and JAX) scalars and arrays, tuples, paths and reports (`to_dict()`) as JSON values."""
    import numpy as np

    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, (tuple, set)):
        return list(value)
    if hasattr(value, "__array__"):
        return np.asarray(value).tolist()
    if hasattr(value, "__fspath__"):
        return str(value)
    if hasattr(value, "to_dict"):  # a report dataclass (EvaluationReport): its JSON form
        return value.to_dict()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def emit_json(data: Any) -> None:
    """`data` as indented JSON on stdout (numpy scalars and arrays included)."""
    sys.stdout.write(json.dumps(data, indent=2, default=_json_default) + "\n")


def fmt(value, digits: int = 2) -> str:
    """A table cell: `-` for a missing value, thousands separators for floats."""
    if value is None:
        return "-"
    if isinstance(value, numbers.Real) and not isinstance(value, numbers.Integral):
        return f"{value:,.{digits}f}"
    return str(value)
