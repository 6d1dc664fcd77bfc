"""One training job as `qlearn train` and `qlearn quickstart` run it: a call of `qlearn.run`
(run folder, checkpoints, resume, Ctrl-C, trackers, evaluation, summary), whose interrupt error
becomes its sentence (what is on disk) and exit status 130; a divergence or a full disk is a
QlearnError like any bad input (one sentence, status 2).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Optional

import typer

import qlearn.cli._api as _api
from qlearn.cli.common import errors
from qlearn.cli.timing import stamp
from qlearn.errors import RunInterrupted


def run_training(config, out: Optional[Path], overwrite: bool, eval_episodes: int, as_json: bool,
                 resume: Optional[Path] = None, prefix: Optional[str] = None,
                 track: Optional[str] = None) -> dict[str, Any]:
    """Train (or resume) into a run folder through `qlearn.run`; the summary dict `--json` prints
    (its `timings` those of the whole process)."""
    config = dataclasses.replace(config, eval_episodes=eval_episodes)
    if resume is None and out is None:
        out = _api.runs().default_run_dir(config, prefix=prefix)
    try:
        run = _api.training().run(config, out=out, resume=resume, track=track, progress=not as_json,
                                  overwrite=overwrite, ctrl_c_exits=True)
    except RunInterrupted as interrupted:
        errors.print(str(interrupted), highlight=False, soft_wrap=True)  # the resume command stays whole
        raise typer.Exit(130) from None
    return stamp(run.summary.to_dict())  # the process's timings: start-up and the CLI's imports too
