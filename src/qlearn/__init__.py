"""qlearn: Q-learning that is fast and honest.

JAX-compiled multi-seed training on environments that match Gymnasium step for step, with the
random baseline and the true optimum beside every result.
"""

import importlib as _importlib
import os as _os
import sys as _sys
import time as _time

IMPORTED_AT = _time.perf_counter()  # when qlearn started: `qlearn.timings` without /proc


def _use_every_cpu_core() -> None:
    """Give XLA one CPU device per core, so training lanes run on all of them.

    XLA runs one program on one CPU core; qlearn splits its lanes (seeds x grid points) across
    devices. This only works if set before JAX starts, so it is skipped when JAX is already
    imported or XLA_FLAGS already sets a device count; `QLEARN_CPU_DEVICES=1` turns it off.
    """
    flags = _os.environ.get("XLA_FLAGS", "")
    asked = _os.environ.get("QLEARN_CPU_DEVICES", "")
    if "jax" in _sys.modules or ("xla_force_host_platform_device_count" in flags and not asked):
        return
    # An explicit QLEARN_CPU_DEVICES wins over a count inherited from a parent qlearn process.
    flags = " ".join(f for f in flags.split() if not f.startswith("--xla_force_host_platform_device_count"))
    count = asked or str(min(_os.cpu_count() or 1, 8))
    if count.isdigit() and int(count) > 1:
        flags = f"{flags} --xla_force_host_platform_device_count={count}"
    _os.environ["XLA_FLAGS"] = flags.strip()


# XLA:CPU compiles a `while` loop into one native kernel only when its body is "small" by XLA's cost
# model (about 1 kB accessed per iteration). Otherwise each step of a scan dispatches its ~30
# fusions one by one through the thunk executor, which hands ready ones to its thread pool: the
# tabular training step (env, learn, act, episode counters, metrics row) is just over the limit and
# ran 20x slower for it (0.2 M instead of 4 M Taxi steps/s). The threshold changes how a loop is
# dispatched, not what it computes.
SMALL_LOOP_BYTES = 1 << 30


def _compile_small_loops_natively() -> None:
    """Raise XLA:CPU's small-while-loop limit (before JAX starts; a user's own setting wins)."""
    flags = _os.environ.get("XLA_FLAGS", "")
    if "jax" in _sys.modules or "xla_cpu_small_while_loop_byte_threshold" in flags:
        return
    option = f"--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold={SMALL_LOOP_BYTES}"
    if "xla_backend_extra_options" in flags:  # XLA reads only one such flag: leave the user's alone
        return
    _os.environ["XLA_FLAGS"] = f"{flags} {option}".strip()


_use_every_cpu_core()
_compile_small_loops_natively()

from qlearn.cache import configure as _configure_compilation_cache  # noqa: E402  (imports no JAX)

_configure_compilation_cache()  # before JAX starts: compiled programs persist across runs

from qlearn.version import __version__  # noqa: E402
from qlearn._lazy import lazy_names as _lazy_names  # noqa: E402

# The public API, imported on first use (PEP 562) so that `import qlearn` and `qlearn --help`
# start without JAX. Each name maps to the module that defines it.
_PUBLIC = {
    "make": "qlearn.envs",
    "to_gymnasium": "qlearn.envs",
    "QlearnError": "qlearn.errors",
    "optimal": "qlearn.mdp",
    "load": "qlearn.runs",
    "leaderboard": "qlearn.analysis.leaderboard",
    "TrainConfig": "qlearn.training",
    "TrainResult": "qlearn.training",
    "train": "qlearn.training",
    "run": "qlearn.training",
    "Run": "qlearn.training",
}


# `qlearn.train`, `qlearn.make`, ...: the defining module is imported the first time one is used.
__getattr__, __dir__ = _lazy_names(__name__, _PUBLIC, remember=True)


def evaluate(run, episodes: int | None = None, seed: int = 0) -> dict:
    """Greedy evaluation of a `TrainResult`, a loaded run or a run folder path, `episodes` per seed
    (None: 1,000 on a native env, 100 on a host env; see `qlearn.evaluation.evaluate`)."""
    runs = _importlib.import_module("qlearn.runs")  # through the table's mechanism: the facade imports nothing
    if isinstance(run, (str, _os.PathLike)):
        run = runs.load(run)
    return runs.evaluate_run(run, episodes=episodes, seed=seed)


__all__ = ["QlearnError", "Run", "TrainConfig", "TrainResult", "evaluate", "leaderboard", "load", "make", "optimal",
           "run", "to_gymnasium", "train"]
