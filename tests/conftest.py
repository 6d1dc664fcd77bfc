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
