"""`--profile` and the `timings` in every command's `--json`: where the process's wall clock went.

A command decorated with `timed` starts a `qlearn.timings.Stopwatch` counted from the process's
start (interpreter start-up and the CLI's own imports are `import`), marks its steps with
`qlearn.timings.phase`, and puts `stamp(summary)` into what it prints. With `--profile` the same
timings are printed as a small table on stderr once the command is done; the timing lines a
command prints (`timing_lines`) read the very same dict, so the line and the table always agree.
"""

from __future__ import annotations

import functools
import inspect
from typing import Any, Callable

import typer

import qlearn.timings as timings

PROFILE_HELP = "Print where the time went (import, compile, train, evaluate, save) as a table on stderr."
_job: dict[str, Any] = {"stopwatch": None, "timings": None}


def profile_parameter() -> inspect.Parameter:
    """The `--profile` option, for commands whose signature is built from a parameter list."""
    return inspect.Parameter("profile", inspect.Parameter.KEYWORD_ONLY, annotation=bool,
                             default=typer.Option(False, "--profile", help=PROFILE_HELP))


def timed(command: Callable[..., Any]) -> Callable[..., Any]:
    """`command` timed from the process's start, with a `--profile` flag.

    A command with a plain signature gets the flag added to it; one that takes `**values` (its
    signature built from `profile_parameter()` and others) receives it there and it is taken out.
    """
    @functools.wraps(command)
    def wrapper(*args, profile: bool = False, **kwargs):
        _job["stopwatch"], _job["timings"] = timings.Stopwatch(from_process_start=True), None
        outcome = command(*args, **kwargs)
        if profile and _job["timings"] is not None:
            from qlearn.cli.common import errors

            errors.print(timings.table(_job["timings"]), highlight=False, markup=False)
        return outcome

    signature = inspect.signature(command)
    parameters = list(signature.parameters.values())
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        wrapper.__signature__ = signature.replace(parameters=[*parameters, profile_parameter()])
        wrapper.__annotations__ = {**getattr(command, "__annotations__", {}), "profile": bool}
    return wrapper


def stamp(summary: dict[str, Any]) -> dict[str, Any]:
    """`summary` with `timings` of the whole process so far (kept for `--profile`)."""
    stopwatch = _job["stopwatch"] or timings.Stopwatch(from_process_start=True)
    _job["timings"] = stopwatch.timings()
    summary["timings"] = _job["timings"]
    return summary


def timing_lines(summary: dict[str, Any]) -> str:
    """Where a training's time went, from the `timings` that `stamp` put in `summary` (what
    `--profile` prints): train, compiling (XLA's compile plus tracing) and the whole process."""
    spent = summary["timings"]
    compiling = spent["compile"] + spent["trace"]
    return (f"{summary['env_steps']:,} env steps, {summary['steps_per_second']:,.0f} steps/s while training.\n"
            f"train {spent['train']:.2f} s, compiling {compiling:.2f} s (compile {spent['compile']:.2f} + trace "
            f"{spent['trace']:.2f}), {spent['total']:.2f} s in all.")
