"""Where a job's wall clock went: import, compile, train, evaluate, save (imports no JAX).

The shell marks its steps as phases (`with phase("evaluate"): ...`, or `add("train", seconds)` for
time it measured itself); the seconds go to one ledger for the process. A `Stopwatch` snapshots
the ledger and `qlearn.cache.compile_stats()` when a job starts and reports the difference, so
`qlearn.run` and a CLI command each time exactly their own job, nested or not.

Phases are exclusive: the compiling (XLA's compile or cache load) and the tracing and lowering
that happen inside a phase, and any phase nested in it, are subtracted from it, so

    import + compile + trace + train + evaluate + save + other = total

with `other` what no phase claims (building envs and agents, starting lanes). Compiling in a
background thread overlaps the phases; the phases are then clamped at zero, never negative.

`programs` is the compile table: for each program the job built, its trace, lower and compile
seconds and where it came from (`qlearn.cache.programs`: traced, exported, or loaded from disk).
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from typing import Any, Iterator

from qlearn.cache import compile_stats
from qlearn.cache.compilation import program_seconds
from qlearn.cache.programs import program_sources

PHASES = ("import", "train", "evaluate", "save")
KEYS = ("import", "compile", "trace", "train", "evaluate", "save", "other", "total", "cache_warm", "programs")
# Programs with less than this in all (JAX's own one-op programs) are summed into one row of the table.
SMALL_PROGRAM_SECONDS = 0.05

_lock = threading.Lock()
_ledger = dict.fromkeys(PHASES, 0.0)
_frames = threading.local()  # the open phases of this thread, innermost last


def process_seconds() -> float:
    """Seconds since this process started (Linux: /proc; else since qlearn was imported)."""
    try:
        with open("/proc/self/stat") as stat, open("/proc/uptime") as uptime:
            fields = stat.read().rpartition(")")[2].split()  # the name in parentheses may hold spaces
            started = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22: start time, clock ticks
            return max(0.0, float(uptime.read().split()[0]) - started)
    except (OSError, ValueError, IndexError):
        imported = getattr(sys.modules.get("qlearn"), "IMPORTED_AT", None)
        return 0.0 if imported is None else time.perf_counter() - imported


def _compiling() -> tuple[float, float]:
    """(XLA compile seconds, trace + lower seconds) of this process so far (0 before JAX loads)."""
    stats = compile_stats()
    return stats["compile_seconds"], stats["trace_seconds"] + stats["lower_seconds"]


def add(name: str, seconds: float) -> None:
    """Book `seconds` (measured by the caller, compile-free) to phase `name`."""
    with _lock:
        _ledger[name] += seconds
    stack = getattr(_frames, "stack", None)
    if stack:
        stack[-1]["covered"] += seconds


@contextlib.contextmanager
def phase(name: str) -> Iterator[None]:
    """Book the block's wall clock to phase `name`, less compiling and less nested phases."""
    stack = _frames.__dict__.setdefault("stack", [])
    frame = {"covered": 0.0, "began": time.perf_counter(), "compiling": sum(_compiling())}
    stack.append(frame)
    try:
        yield
    finally:
        stack.pop()
        wall = time.perf_counter() - frame["began"]
        compiling = sum(_compiling()) - frame["compiling"]
        with _lock:
            _ledger[name] += max(0.0, wall - compiling - frame["covered"])
        if stack:
            stack[-1]["covered"] += max(0.0, wall - compiling)


class Stopwatch:
    """The timings of one job, from now (or from the process's start) until `timings()`.

    Args:
        from_process_start: count the process's life before now (interpreter start-up and the
            imports before the job began) as `import`: what a command-line user waits for.
    """

    def __init__(self, from_process_start: bool = False):
        self.began = time.perf_counter()
        self.before = process_seconds() if from_process_start else 0.0
        with _lock:
            self.ledger = dict(_ledger)
        self.compiling = _compiling()
        stats = compile_stats()
        self.hits, self.misses = stats["cache_hits"], stats["cache_misses"]
        self.programs = program_seconds()

    def timings(self) -> dict[str, Any]:
        """Seconds per phase since the start (KEYS order) and `cache_warm`.

        compile: XLA's compile step (a cache hit's load included); trace: tracing and lowering,
        which the persistent cache cannot save; cache_warm: True when nothing had to be compiled
        afresh (every program came from the cache or was compiled already in this process),
        False when something was, None when the job ran no JAX at all; programs: the compile
        table (`programs_since`).
        """
        total = self.before + time.perf_counter() - self.began
        with _lock:
            spent = {name: _ledger[name] - self.ledger[name] for name in PHASES}
        compile_now, trace_now = _compiling()
        out = {"import": self.before + spent["import"], "compile": compile_now - self.compiling[0],
               "trace": trace_now - self.compiling[1], "train": spent["train"], "evaluate": spent["evaluate"],
               "save": spent["save"]}
        out["other"] = max(0.0, total - sum(out.values()))
        out["total"] = total
        out["cache_warm"] = self._warm(out["compile"])
        out["programs"] = programs_since(self.programs)
        return out

    def _warm(self, compile_seconds: float) -> bool | None:
        if "jax" not in sys.modules:
            return None
        stats = compile_stats()
        hits, misses = stats["cache_hits"] - self.hits, stats["cache_misses"] - self.misses
        if misses > 0:
            return False
        # Without a persistent cache JAX asks it nothing: compiling then means a cold start.
        return hits > 0 or compile_seconds == 0.0


def programs_since(before: dict[str, dict[str, float]]) -> dict[str, dict[str, Any]]:
    """The compile table since `before` (a `program_seconds()` snapshot), largest first:
    `{name: {"trace", "lower", "compile", "compiles", "source"}}` with seconds, the XLA compiles
    (or cache loads) and the program's source (`qlearn.cache.programs.program_sources`: "traced",
    "exported", "loaded"; None for programs built outside it, JAX's own small ones)."""
    sources = program_sources()
    rows = {}
    for name, row in program_seconds().items():
        old = before.get(name, {})
        spent = {column: row[column] - old.get(column, 0) for column in ("trace", "lower", "compile", "compiles")}
        if any(spent.values()):
            rows[name] = {**spent, "source": sources.get(name)}
    return dict(sorted(rows.items(), key=lambda item: -(item[1]["trace"] + item[1]["lower"] + item[1]["compile"])))


def program_table(programs: dict[str, dict[str, Any]]) -> str:
    """The compile table as text: a row per program, those under SMALL_PROGRAM_SECONDS summed."""
    columns = ("trace", "lower", "compile")
    lines = [f"{'program':<28}{'trace':>8}{'lower':>8}{'compile':>9}  source"]
    small = [row for row in programs.values() if sum(row[c] for c in columns) < SMALL_PROGRAM_SECONDS]
    for name, row in programs.items():
        if sum(row[c] for c in columns) >= SMALL_PROGRAM_SECONDS:
            lines.append(f"{name[:27]:<28}{row['trace']:>8.2f}{row['lower']:>8.2f}{row['compile']:>9.2f}  "
                         f"{row['source'] or '-'}")
    if small:
        label = f"({len(small)} small programs)"
        trace, lower, compile_ = (sum(row[c] for row in small) for c in columns)
        lines.append(f"{label:<28}{trace:>8.2f}{lower:>8.2f}{compile_:>9.2f}")
    return "\n".join(lines)


def table(timings: dict[str, Any]) -> str:
    """`timings` as a small text table (seconds and share of the total), for `--profile`."""
    total = timings.get("total") or 0.0
    lines = [f"{'phase':<9}{'seconds':>9}{'share':>8}"]
    for name in KEYS[:-3]:
        seconds = timings.get(name)
        if seconds is not None:
            share = f"{seconds / total:.0%}" if total > 0 else "-"
            lines.append(f"{name:<9}{seconds:>9.2f}{share:>8}")
    lines.append(f"{'total':<9}{total:>9.2f}")
    warm = timings.get("cache_warm")
    lines.append(f"cache {'-' if warm is None else ('warm' if warm else 'cold')}")
    if timings.get("programs"):
        lines += ["", program_table(timings["programs"])]
    return "\n".join(lines)
