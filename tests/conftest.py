"""Test-session set-up shared by every test folder.

The whole suite keeps its compiled programs and per-env values in one temporary cache folder, never
in the user's `~/.cache/qlearn`. It is set in `os.environ` at import time, before any test imports
qlearn, so subprocesses (CLI and benchmark tests) inherit it too; pytest-xdist workers reuse the
folder of the process that started them, and that process removes it at exit.

It then imports qlearn, before any test module imports JAX, so every test process starts XLA as
`qlearn` does for a user: one CPU device per core and the small-loop threshold (see
`qlearn/__init__.py`). Without this the first test module to `import jax` decides, the test
processes run with one device while the CLI subprocesses they start run with several, and the
same training gives other last bits (a lane's arithmetic depends on how many lanes share a device).
"""

import atexit
import os
import shutil
import tempfile

_SESSION_VARIABLE = "QLEARN_TEST_SESSION_CACHE_DIR"

if not os.environ.get(_SESSION_VARIABLE):
    os.environ[_SESSION_VARIABLE] = tempfile.mkdtemp(prefix="qlearn-test-cache-")
    atexit.register(shutil.rmtree, os.environ[_SESSION_VARIABLE], ignore_errors=True)
os.environ["QLEARN_CACHE_DIR"] = os.environ[_SESSION_VARIABLE]

import qlearn  # noqa: E402,F401  (sets XLA_FLAGS and the compilation cache before any test imports jax)


def pytest_collection_modifyitems(items):
    """Run each module's tests that share a module-scoped fixture on one pytest-xdist worker.

    Such a fixture (a training, a server, a built report) is made once per worker that runs one
    of its tests; spread over both workers, it was made twice. A test that already names its
    group (the docs, the path grid's cells) keeps it. Only `--dist loadgroup` (`python3 dev.py
    test`) reads the groups; other runs ignore them.
    """
    import pytest

    for item in items:
        if item.get_closest_marker("xdist_group"):
            continue
        definitions = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
        if any(defs[-1].scope == "module" for defs in definitions.values() if defs):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
