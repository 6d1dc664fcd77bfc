"""JAX's persistent compilation cache, on by default, made safe to share, and its counters.

`configure()` runs from `qlearn/__init__.py` before JAX is imported, and imports no JAX itself:
it waits for JAX's `jax._src.compilation_cache` module to load (an import hook), then, before
anything is compiled,

- points JAX's cache at `qlearn.cache.folder.compiled_dir()` (unless `QLEARN_NO_CACHE` is set or
  the user chose a JAX cache folder: `JAX_COMPILATION_CACHE_DIR` or `jax.config`, which win),
  and caches every program, however quickly it compiled (JAX's default skips those under 1 s,
  which are most of qlearn's: evaluation, initialisation, table building);
- makes the cache safe for several processes at once and for damaged files: JAX writes an entry
  with a plain `write_bytes`, so a reader can see half a file and two writers can interleave, and
  a damaged entry (a failed read: bad zlib checksum, truncation) is only warned about, never
  replaced, so it warns and recompiles on every run. Here entries are written to a temporary file
  and renamed into place (`os.replace` is atomic), and a failed read deletes the entry and counts
  as a miss, so the program is compiled and stored afresh, silently;
- listens to `jax.monitoring`, so `compile_stats()` says how much compiling this process did and
  how much of it the cache served.

If JAX was imported before qlearn, the same is applied at once. JAX private names used here are
checked; where one is missing (another JAX version) the cache is left to JAX's own behaviour.
"""

from __future__ import annotations

import atexit
import importlib.util
import json
import os
import platform
import sys
import threading
from pathlib import Path
from typing import Any

from qlearn.cache.folder import compiled_dir, enabled, write_atomically

JAX_CACHE_MODULE = "jax._src.compilation_cache"
STATS_FILE_VARIABLE = "QLEARN_COMPILE_STATS_FILE"
# Cache every compiled program: reading one back costs milliseconds, compiling even a small one
# tens of them (JAX's default, 1 s, would leave most of qlearn's programs out).
MIN_COMPILE_SECONDS = 0.0
_MIN_COMPILE_VARIABLE = "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"
_JAX_DEFAULT_MIN_COMPILE_SECONDS = 1.0
_ENTRY_SUFFIX = "-cache"  # JAX's LRUCache file naming, kept so plain JAX can share the folder

# jax.monitoring events and durations (jax/_src/compiler.py, jax/_src/dispatch.py).
_REQUEST_EVENT = "/jax/compilation_cache/compile_requests_use_cache"
_HIT_EVENT = "/jax/compilation_cache/cache_hits"
_DURATIONS = {
    "/jax/core/compile/backend_compile_duration": "compile_seconds",  # XLA compile or cache load
    "/jax/core/compile/jaxpr_trace_duration": "trace_seconds",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_seconds",
}

_lock = threading.Lock()
_counts: dict[str, float] = {"requests": 0, "cache_hits": 0, "corrupt_entries": 0, "compile_seconds": 0.0,
                             "trace_seconds": 0.0, "lower_seconds": 0.0}
_state = {"configured": False, "installed": False}
# Seconds per program: {program name: {"trace", "lower", "compile"}} (jax.monitoring names each
# event's function: "chunk" when traced, "jit(chunk)" when lowered and compiled).
_programs: dict[str, dict[str, float]] = {}
_PROGRAM_COLUMNS = {"compile_seconds": "compile", "trace_seconds": "trace", "lower_seconds": "lower"}


def compile_stats() -> dict[str, Any]:
    """What this process compiled so far, and how much of it came from the persistent cache.

    Returns:
        cache_hits: programs loaded from the cache instead of compiled.
        cache_misses: programs that went to the cache and were compiled (not found, or damaged).
        corrupt_entries: damaged entries found (each deleted and compiled again; counted in misses).
        compile_seconds: seconds in XLA's compile step, cache loads included.
        trace_seconds, lower_seconds: seconds tracing Python to a jaxpr and lowering it to MLIR,
            which a cache hit does not save (the cache key is computed from the lowered program).
        cache_dir: the folder JAX's cache uses in this process, or None when it has none.
        warm: True when programs were compiled and every one came from the cache.
    """
    with _lock:
        counts = dict(_counts)
    hits, requests = int(counts["cache_hits"]), int(counts["requests"])
    cache_dir = _jax_cache_dir()
    return {
        "cache_hits": hits,
        "cache_misses": requests - hits,
        "corrupt_entries": int(counts["corrupt_entries"]),
        "compile_seconds": counts["compile_seconds"],
        "trace_seconds": counts["trace_seconds"],
        "lower_seconds": counts["lower_seconds"],
        "cache_dir": cache_dir,
        "warm": requests > 0 and hits == requests,
    }


def program_seconds() -> dict[str, dict[str, float]]:
    """This process's tracing, lowering and compiling so far, per program.

    Returns `{name: {"trace", "lower", "compile", "compiles"}}` in seconds (and the number of XLA
    compiles or cache loads), one row per jitted function's name (`chunk`, `evaluation`, ...; JAX's
    own small programs go by their primitive's name, `broadcast_in_dim`, ...).
    """
    with _lock:
        return {name: dict(row) for name, row in _programs.items()}


def program_name(fun_name: str) -> str:
    """The program of a jax.monitoring event: `jit(chunk)` and `chunk` are both `chunk`."""
    while fun_name.startswith("jit(") and fun_name.endswith(")"):
        fun_name = fun_name[4:-1]
    return fun_name


def _write_stats(path: str) -> None:
    try:
        Path(path).write_text(json.dumps(compile_stats()))
    except OSError:  # a benchmark's problem, not the command's
        pass


def _jax_cache_dir() -> str | None:
    if "jax" not in sys.modules:
        return None
    from jax._src import config

    return config.compilation_cache_dir.value


def configure() -> None:
    """Set the cache up before the first compile, without importing JAX (idempotent).

    With `QLEARN_COMPILE_STATS_FILE=PATH` the process also writes `compile_stats()` as JSON to
    PATH when it exits, so a benchmark can see the compiling of any command it runs.
    """
    if _state["configured"]:
        return
    _state["configured"] = True
    stats_file = os.environ.get(STATS_FILE_VARIABLE)
    if stats_file:
        atexit.register(_write_stats, stats_file)
    module = sys.modules.get(JAX_CACHE_MODULE)
    if module is not None:
        _install(module)
    else:
        sys.meta_path.insert(0, _AfterImport(JAX_CACHE_MODULE, _install))


# The finder and loader below follow importlib's protocols without subclassing importlib.abc,
# whose import pulls in importlib.resources: 25-70 ms of every `qlearn` command's start.
class _AfterImport:
    """A meta path finder that runs `then(module)` right after the module `name` has been executed, once."""

    def __init__(self, name: str, then):
        self.name, self.then = name, then

    def find_spec(self, name, path, target=None):
        if name != self.name:
            return None
        sys.meta_path.remove(self)  # so the lookup below finds the real module
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            spec.loader = _ThenLoader(spec.loader, self.then)
        return spec


class _ThenLoader:
    """A loader that runs `inner`'s, then `then(module)`."""

    def __init__(self, inner, then):
        self.inner, self.then = inner, then

    def create_module(self, spec):
        return self.inner.create_module(spec)

    def exec_module(self, module):
        self.inner.exec_module(module)
        self.then(module)


def _install(cache_module) -> None:
    """Listen to JAX's compile events and, unless turned off or overridden, use our cache folder."""
    if _state["installed"]:
        return
    _state["installed"] = True
    from jax._src import config, monitoring  # loaded already: the cache module imports both

    monitoring.register_event_listener(_on_event)
    monitoring.register_event_duration_secs_listener(_on_duration)
    if not enabled() or config.compilation_cache_dir.value is not None:
        return  # turned off, or the user's own JAX cache folder wins
    if not _writable(compiled_dir()) or not _make_safe(cache_module):
        return  # a read-only home: compile as without a cache, rather than warn at every compile
    if (_MIN_COMPILE_VARIABLE not in os.environ
            and config.persistent_cache_min_compile_time_secs.value == _JAX_DEFAULT_MIN_COMPILE_SECONDS):
        config.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    config.config.update("jax_compilation_cache_dir", str(compiled_dir()))


def host_signature() -> str:
    """The machine and CPU features (`/proc/cpuinfo` flags) that XLA:CPU compiles for.

    JAX's cache key names the CPU only as "cpu", so a folder shared by machines with different
    instruction sets (a network home) could hand one a program it cannot run; this goes into the
    key (JAX's `cache_key.custom_hook`) to keep their programs apart.
    """
    features = platform.processor()
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith(("flags", "Features")):
                    features = " ".join(sorted(line.partition(":")[2].split()))
                    break
    except OSError:
        pass
    return f"{platform.machine()} {features}"


def _on_event(event: str, **_) -> None:
    if event == _REQUEST_EVENT:
        with _lock:
            _counts["requests"] += 1
    elif event == _HIT_EVENT:
        with _lock:
            _counts["cache_hits"] += 1


def _on_duration(event: str, duration_secs: float, fun_name: str | None = None, **_) -> None:
    name = _DURATIONS.get(event)
    if name is None:
        return
    with _lock:
        _counts[name] += duration_secs
        if fun_name:
            row = _programs.setdefault(program_name(fun_name), {"trace": 0.0, "lower": 0.0, "compile": 0.0,
                                                                 "compiles": 0})
            row[_PROGRAM_COLUMNS[name]] += duration_secs
            row["compiles"] += name == "compile_seconds"


def _make_safe(cache_module) -> bool:
    """Swap in atomic writes and self-healing reads; False if this JAX lacks the names used."""
    from jax._src import cache_key as key_module, config
    from jax._src.compilation_cache_interface import CacheInterface

    original_file_cache = getattr(cache_module, "get_file_cache", None)
    original_read = getattr(cache_module, "get_executable_and_time", None)
    if original_file_cache is None or original_read is None:
        return False

    class AtomicFileCache(CacheInterface):
        """JAX's file layout (`<key>-cache`), written atomically; no size limit, so no locks."""

        def __init__(self, path: str):
            self._path = Path(path)
            self._path.mkdir(parents=True, exist_ok=True)

        def get(self, key: str) -> bytes | None:
            try:
                return (self._path / f"{key}{_ENTRY_SUFFIX}").read_bytes()
            except FileNotFoundError:
                return None

        def put(self, key: str, value: bytes) -> None:
            target = self._path / f"{key}{_ENTRY_SUFFIX}"
            if not target.exists():  # an entry already there is left alone, as JAX's cache does
                write_atomically(target, lambda out: out.write(value))

    def file_cache(path):
        # A size limit needs JAX's LRU bookkeeping and a verification run its wrapper: keep JAX's.
        if config.compilation_cache_max_size.value != -1 or config.compilation_cache_check_contents.value:
            return original_file_cache(path)
        return AtomicFileCache(path), path

    def read_or_forget(key, *args, **kwargs):
        try:
            return original_read(key, *args, **kwargs)
        except Exception:  # damaged entry: drop it, so it is compiled and stored afresh
            with _lock:
                _counts["corrupt_entries"] += 1
            _forget(config.compilation_cache_dir.value, key)
            return None, None

    cache_module.get_file_cache = file_cache
    cache_module.get_executable_and_time = read_or_forget
    if getattr(key_module, "custom_hook", None) is not None and key_module.custom_hook() == "":
        signature = host_signature()
        key_module.custom_hook = lambda: signature
    return True


def _forget(cache_dir: str | None, key: str) -> None:
    if cache_dir:
        try:
            Path(cache_dir, f"{key}{_ENTRY_SUFFIX}").unlink(missing_ok=True)
        except OSError:  # not ours to delete (permissions): it stays a miss
            pass


def _writable(path: Path) -> bool:
    """Whether the folder exists or can be made, and files can be written in it."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK)
