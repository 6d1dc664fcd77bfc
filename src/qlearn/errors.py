"""The one exception type for bad input.

Its message is one sentence a user can act on: what was given, what is allowed, and a hint. The
`qlearn` command prints it without a traceback and exits with status 2.
"""


class QlearnError(ValueError):
    """Bad input or an unusable file, explained in one sentence."""


class RunInterrupted(QlearnError):
    """Training stopped by Ctrl-C; every finished chunk is saved in `run_dir` (resume it from there).

    Attributes:
        run_dir: the run folder holding the last checkpoint.
        env: the env id of the run (for the `qlearn train ENV --resume RUN_DIR` hint).
    """

    def __init__(self, run_dir, env: str):
        self.run_dir, self.env = run_dir, env
        super().__init__(f"Interrupted; every finished chunk is saved. Carry on with: qlearn train {env} "
                         f"--resume {run_dir}")
