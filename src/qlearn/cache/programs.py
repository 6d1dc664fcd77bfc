"""Compiled programs kept as serialised `jax.export` artifacts, so a warm run neither traces nor lowers.

The persistent compilation cache (`qlearn.cache.compilation`) skips XLA's compile, but its key is
computed from the lowered program, so every run still traces Python to a jaxpr and lowers it to
MLIR (seconds for a DQN's chunk). `compiled(name, fun, args, structure)` does better:

- its key names everything that can change the program: qlearn's version and a hash of its source
  files, the jax and jaxlib versions, x64 mode, the platform, device count and XLA flags, the
  program's `structure` (the static choices `fun` closes over: env, agent, budgets; described
  field by field by `fingerprint`) and the arguments' pytree structure, shapes, dtypes and
  shardings;
- on a miss it traces once with `jax.export.export`, writes `exported.serialize()` atomically to
  `programs/<key>.jaxexport` beside the compilation cache, and runs the exported program;
- on a hit it reads the file back (`jax.export.deserialize`) and compiles `exported.call` under
  `jax.jit`, whose XLA compile the compilation cache serves: neither `fun` nor anything it calls
  runs in Python (`trace_counts()` counts the traces of the programs it was handed).

Both paths compile the same exported module, so a cold and a warm run compute the same bytes. An
entry that is truncated, altered, written by another version, or whose arguments no longer match is
deleted and rebuilt, never trusted: the file holds a checksum and its key's whole description. A
structure `fingerprint` cannot describe (a closure, an object without fields), or a program that
`jax.export` cannot serialise (host callbacks), is compiled the plain way, as is everything under
`QLEARN_NO_CACHE=1`. Adopting it is one line where a program is compiled:

    compiled = programs.compiled("chunk", chunk, (lanes, params, blocks), structure=(env, agent, ...))

This module imports no JAX until a program is compiled.
"""

from __future__ import annotations

import hashlib
import json
import sys
import threading
from pathlib import Path
from typing import Any, Callable

from qlearn.cache.folder import enabled, programs_dir, write_atomically

SUFFIX = ".jaxexport"
MAGIC = b"qlearn-exported-program 1\n"
# Modules whose code the key covers already (qlearn's source hash, the versions) or that a user
# does not edit: their classes and functions are named, not hashed. (qlearn's own name is read off
# this module's, as no string constant here may name a qlearn module: tests/test_import_graph.py
# reads those as lazy imports of a module that calls importlib.import_module.)
_TRUSTED_MODULES = (__name__.partition(".")[0], "builtins", "numpy", "jax", "jaxlib", "flax", "optax", "functools",
                    "gymnasium")

_lock = threading.Lock()
_sources: dict[str, str] = {}  # program name -> "traced" | "exported" | "loaded"
_traces: dict[str, int] = {}
_rebuilt = {"entries": 0}
_source_hash: dict[str, str] = {}


def program_sources() -> dict[str, str]:
    """Where each program of this process came from: "loaded" (its serialised file), "exported"
    (traced once and stored), "traced" (compiled the plain way: no cache, or not cacheable)."""
    with _lock:
        return dict(_sources)


def trace_counts() -> dict[str, int]:
    """How often each program handed to `compiled` was traced in this process (0 on a warm run)."""
    with _lock:
        return dict(_traces)


def rebuilt_entries() -> int:
    """Entries found stale, damaged or mismatched in this process (each deleted and rebuilt)."""
    with _lock:
        return _rebuilt["entries"]


def light_compiler_options() -> dict[str, Any]:
    """XLA options for the programs whose compile costs more than their calls: on a CPU, LLVM's
    optimisation level 1 instead of XLA's default 2 (the same bytes, 40-60% less compile).

    Used by the lanes' start (called once a run) and the greedy rollouts (the evaluation, the
    evaluations during training, tune's lane rollouts: calls as fast). Measured with
    `benchmarks/compile_options.py`: every output byte-identical to the default's, for tabular,
    DQN, C51, PQN, TD3 and SAC lanes. The training chunk keeps the default: level 1 saved it no
    compile time and slowed its calls. Level 0 is used nowhere: it changes the numbers.
    """
    import jax

    return {"xla_backend_optimization_level": 1} if jax.default_backend() == "cpu" else {}


def compiled(name: str, fun: Callable, args: tuple, structure: Any = None,
             compiler_options: dict[str, Any] | None = None):
    """`jax.jit(fun).lower(*args).compile()`, kept on disk as an exported program (module docstring).

    Args:
        name: the program's name: its row in the compile table and its traces' counter.
        fun: the function to compile, pure in `args` (no donated buffers).
        args: example arguments: arrays (or `jax.ShapeDtypeStruct`s) with the shapes, dtypes and
            shardings of the calls to come, in any pytree.
        structure: everything `fun` closes over that shapes the program (env, agent, numbers,
            strings); its `fingerprint` is part of the key. None: not cached, compiled the plain way.
        compiler_options: XLA options for this program's compile (part of the key).

    Returns: the compiled program (`jax.stages.Compiled`), called with arguments like `args`.
    """
    import jax

    traced = _counting(name, fun)
    described = None if structure is None or not enabled() else _description(name, structure, args,
                                                                             compiler_options)
    if described is None:
        _note(name, "traced")
        return jax.jit(traced).lower(*args).compile(compiler_options)
    key = hashlib.sha256(json.dumps(described, sort_keys=True).encode()).hexdigest()[:32]
    path = programs_dir() / f"{name}-{key}{SUFFIX}"
    exported = _read(path, described, args)
    if exported is not None:
        try:
            program = _compile_exported(name, exported, args, compiler_options)
            _note(name, "loaded")
            return program
        except Exception:  # read back whole, yet it does not compile for these arguments: rebuild it
            _forget(path)
    try:
        exported = jax.export.export(jax.jit(traced))(*args)
        nodes = register_nodes(exported.in_tree) + register_nodes(exported.out_tree)
        payload = exported.serialize()
    except Exception:  # not serialisable (a host callback, an effect): compile it the plain way
        _note(name, "traced")
        return jax.jit(traced).lower(*args).compile(compiler_options)
    _write(path, described, payload, sorted(set(nodes)))
    _note(name, "exported")
    return _compile_exported(name, exported, args, compiler_options)


def _compile_exported(name: str, exported, args: tuple, compiler_options):
    """An exported program compiled for `args` (its XLA compile from the compilation cache, if there)."""
    import jax

    return jax.jit(_named(name, exported.call)).lower(*args).compile(compiler_options)


def _forget(path: Path) -> None:
    """Delete a bad entry (counted in `rebuilt_entries`)."""
    with _lock:
        _rebuilt["entries"] += 1
    path.unlink(missing_ok=True)


def _counting(name: str, fun: Callable) -> Callable:
    """`fun`, counting its traces (it runs in Python only when traced), under the program's name."""
    def program(*args):
        with _lock:
            _traces[name] = _traces.get(name, 0) + 1
        return fun(*args)

    program.__name__ = program.__qualname__ = name
    return program


def _named(name: str, call: Callable) -> Callable:
    """`call` under the program's name, so its lowering and compile land in the program's row."""
    def program(*args):
        return call(*args)

    program.__name__ = program.__qualname__ = name
    return program


def _note(name: str, source: str) -> None:
    with _lock:
        _sources[name] = source


def _description(name: str, structure: Any, args: tuple, compiler_options) -> dict[str, Any] | None:
    """Everything the key is made of, as JSON; None when the structure has no stable text."""
    import os

    import jax
    import jaxlib

    from qlearn.version import __version__

    try:
        text = fingerprint(structure)
    except Exception:  # _Unstable, or a value that cannot be read (a typed key array, a deep graph)
        return None
    leaves, tree = jax.tree.flatten(args)
    devices = jax.devices()
    return {
        "program": name, "qlearn_version": __version__, "qlearn_source": qlearn_source_hash(),
        "jax": jax.__version__, "jaxlib": jaxlib.__version__, "x64": bool(jax.config.jax_enable_x64),
        "platform": devices[0].platform, "devices": len(devices), "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "structure": text, "tree": str(tree), "arguments": [_argument(leaf) for leaf in leaves],
        "compiler_options": repr(sorted((compiler_options or {}).items())),
    }


def _argument(leaf) -> str:
    """One argument's shape, dtype, weak type and sharding, as text."""
    import jax

    aval = jax.typeof(leaf)
    sharding = getattr(leaf, "sharding", None)
    return f"{aval.str_short()} weak={getattr(aval, 'weak_type', False)} {sharding}"


def qlearn_source_hash() -> str:
    """sha256 of qlearn's own source files (computed once per process): a changed line is a new key."""
    with _lock:
        if "digest" in _source_hash:
            return _source_hash["digest"]
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    with _lock:
        _source_hash["digest"] = digest.hexdigest()
    return _source_hash["digest"]


class _Unstable(Exception):
    """The structure holds something with no stable description (a closure, an unknown object)."""


def fingerprint(value: Any) -> str:
    """A text that changes whenever `value` could make a different program: numbers and strings as
    their repr, arrays as dtype, shape and a hash of their bytes, dataclasses and plain objects as
    their class and their fields (so an env's tables and a wrapper's bins count, not just a repr
    that names the env's id), functions by name. A class or function from outside qlearn and its
    libraries (a user's env or network) also brings the hash of its source file, whose code a
    field cannot show. Raises `_Unstable` for what it cannot describe (a closure, a lambda, an
    object without fields)."""
    return _describe(value, set())


def _describe(value: Any, open_ids: set[int]) -> str:
    import dataclasses
    import types

    import numpy as np

    if value is None or isinstance(value, (bool, int, float, complex, str, bytes)):
        return repr(value)
    if id(value) in open_ids:
        return "<cycle>"
    open_ids = open_ids | {id(value)}
    if isinstance(value, (tuple, list, set, frozenset)):
        items = [_describe(item, open_ids) for item in value]
        return f"{type(value).__name__}({', '.join(sorted(items) if isinstance(value, (set, frozenset)) else items)})"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_describe(k, open_ids)}: {_describe(v, open_ids)}" for k, v in value.items()) + "}"
    if isinstance(value, np.generic) or _is_array(value):
        array = np.asarray(value)
        return f"array({array.dtype}, {array.shape}, {hashlib.sha256(array.tobytes()).hexdigest()[:16]})"
    if isinstance(value, type):
        return _class_name(value)
    if isinstance(value, (types.FunctionType, types.BuiltinFunctionType, types.MethodType)) or callable(value) \
            and hasattr(value, "__qualname__") and not hasattr(value, "__dict__"):
        return _function_name(value, open_ids)
    if dataclasses.is_dataclass(value):
        fields = {f.name: getattr(value, f.name, None) for f in dataclasses.fields(value)}
    elif hasattr(value, "__dict__"):
        fields = vars(value)
    else:
        raise _Unstable(type(value).__qualname__)
    inner = ", ".join(f"{name}={_describe(field, open_ids)}" for name, field in sorted(fields.items()))
    return f"{_class_name(type(value))}({inner})"


def _is_array(value: Any) -> bool:
    return hasattr(value, "__array__") and hasattr(value, "dtype") and hasattr(value, "shape")


def _class_name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}{_foreign_source(cls.__module__)}"


def _function_name(fun: Any, open_ids: set[int]) -> str:
    """A function by its module and name; a lambda, a closure or a local function has no stable name."""
    import types

    if isinstance(fun, types.MethodType):
        return f"{_describe(fun.__self__, open_ids)}.{fun.__func__.__name__}"
    qualname = getattr(fun, "__qualname__", "")
    if "<" in qualname or getattr(fun, "__closure__", None):
        raise _Unstable(qualname)
    module = getattr(fun, "__module__", None) or ""
    return f"{module}.{qualname}{_foreign_source(module)}"


def _foreign_source(module: str) -> str:
    """`@<hash>` of a module's source file when it is not qlearn's or a trusted library's."""
    if module.split(".")[0] in _TRUSTED_MODULES:
        return ""
    file = getattr(sys.modules.get(module), "__file__", None)
    try:
        return "@" + hashlib.sha256(Path(file).read_bytes()).hexdigest()[:16]
    except (TypeError, OSError):
        raise _Unstable(module) from None


# Pytree nodes jax.export serialises itself; every other node class needs a registration.
_BUILTIN_NODES = (tuple, list, dict, type(None))
_registered: set[type] = set()


def register_nodes(tree) -> list[str]:
    """Register the custom pytree node classes of `tree` (a PyTreeDef) with jax.export's
    serialisation; their "module:qualname" names (a warm process registers them from these names
    before it deserialises). A node's auxdata is stored as JSON: tuples and strings, as qlearn's
    dataclasses and optax's named tuples have."""
    names = []
    for cls in _node_classes(tree):
        _register(cls)
        names.append(f"{cls.__module__}:{cls.__qualname__}")
    return names


def _node_classes(tree):
    node = tree.node_data()
    if node is not None and node[0] not in _BUILTIN_NODES:
        yield node[0]
    for child in tree.children():
        yield from _node_classes(child)


def _register(cls: type) -> None:
    import jax

    name = f"qlearn-node:{cls.__module__}:{cls.__qualname__}"
    with _lock:  # held while registering: a program compiling in another thread waits for it
        if cls in _registered:
            return
        if issubclass(cls, tuple) and hasattr(cls, "_fields"):
            jax.export.register_namedtuple_serialization(cls, serialized_name=name)
        else:
            jax.export.register_pytree_node_serialization(cls, serialized_name=name, serialize_auxdata=_auxdata_bytes,
                                                          deserialize_auxdata=_auxdata_value)
        _registered.add(cls)


def _auxdata_bytes(auxdata) -> bytes:
    return json.dumps(_tagged(auxdata)).encode()


def _tagged(value):
    """Auxdata as JSON with its tuples marked (JSON has lists only); anything else fails the export."""
    if isinstance(value, tuple):
        return {"tuple": [_tagged(item) for item in value]}
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"auxdata of type {type(value).__name__} is not serialised")


def _auxdata_value(data: bytes):
    return _untagged(json.loads(data))


def _untagged(value):
    if isinstance(value, dict):
        return tuple(_untagged(item) for item in value["tuple"])
    return value


def _register_named(names: list[str]) -> None:
    """Register the node classes a stored program names (importing their modules)."""
    import importlib

    for name in names:
        module, _, qualname = name.partition(":")
        cls = importlib.import_module(module)
        for part in qualname.split("."):
            cls = getattr(cls, part)
        _register(cls)


def _read(path: Path, described: dict[str, Any], args: tuple):
    """The exported program stored at `path`, or None (missing; or bad, and then deleted)."""
    import jax

    try:
        data = path.read_bytes()
    except OSError:
        return None
    try:
        exported = _checked(data, described)
        leaves, tree = jax.tree.flatten((tuple(args), {}))  # the exported call's (args, kwargs)
        if exported.in_tree != tree or [a.shape for a in exported.in_avals] != [jax.typeof(x).shape for x in leaves]:
            raise ValueError("the stored program's arguments differ")
        return exported
    except Exception:  # truncated, altered, another version's, or for other arguments: rebuild it
        _forget(path)
        return None


def _checked(data: bytes, described: dict[str, Any]):
    """The deserialised program of a file's bytes, after its header and checksum are checked."""
    import jax

    if not data.startswith(MAGIC):
        raise ValueError("not a qlearn program file")
    header, _, rest = data[len(MAGIC):].partition(b"\n")
    meta = json.loads(header)
    payload = rest
    if meta.get("description") != described or meta.get("sha256") != hashlib.sha256(payload).hexdigest():
        raise ValueError("the file's key or checksum differs")
    _register_named(meta["nodes"])
    return jax.export.deserialize(bytearray(payload))


def _write(path: Path, described: dict[str, Any], payload: bytes, nodes: list[str]) -> None:
    """Store a serialised program with its key's description, checksum and pytree node classes, atomically."""
    header = json.dumps({"description": described, "sha256": hashlib.sha256(payload).hexdigest(),
                         "nodes": nodes}).encode()

    def write(out) -> None:
        out.write(MAGIC + header + b"\n")
        out.write(payload)

    try:
        write_atomically(path, write)
    except OSError:  # a read-only or full cache folder: the run goes on without storing it
        pass
