"""The one exception type for bad input.

Its message is one sentence a user can act on: what was given, what is allowed, and a hint. The
`qlearn` command prints it without a traceback and exits with status 2.
"""


class QlearnError(ValueError):
    """Bad input or an unusable file, explained in one sentence."""


class _DetailedError(QlearnError):
    """A QlearnError that carries what was found as attributes (kept when pickled, e.g. by Ray)."""

    def __reduce__(self):
        return _rebuild, (type(self), str(self), self.__dict__)


def _rebuild(kind, message, details):
    error = kind.__new__(kind)
    QlearnError.__init__(error, message)
    error.__dict__.update(details)
    return error


class RunFolderBusy(_DetailedError):
    """Another process is writing the run folder (it holds the folder's lock).

    Attributes:
        path: the run folder; holder_pid: the pid written in the lock file (None if unreadable).
    """

    def __init__(self, message: str, path, holder_pid: int | None):
        super().__init__(message)
        self.path, self.holder_pid = path, holder_pid


class StorageError(_DetailedError):
    """Writing a run failed for want of space or permission, or through a bad path.

    Attributes:
        path: the file or folder that could not be written; errno: the OS error number;
        checkpoint_kept: whether a complete checkpoint of the run is on disk to resume from.
    """

    def __init__(self, message: str, path, errno: int | None, checkpoint_kept: bool):
        super().__init__(message)
        self.path, self.errno, self.checkpoint_kept = path, errno, checkpoint_kept


class TrainingDiverged(_DetailedError):
    """Training produced non-finite numbers (loss, parameters or Q-values) in some lanes.

    Attributes:
        lanes: one `qlearn.divergence.DivergedLane` per diverged lane, earliest step first.
    """

    def __init__(self, message: str, lanes):
        super().__init__(message)
        self.lanes = tuple(lanes)
