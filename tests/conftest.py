"""Test-session set-up shared by every test folder.

The whole suite keeps its compiled programs and per-env values in one temporary cache folder, never
in the user's `~/.cache/qlearn`. It is set in `os.environ` at import time, before any test imports
qlearn, so subprocesses (CLI and benchmark tests) inherit it too; pytest-xdist workers reuse the
folder of the process that started them, and that process removes it at exit.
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
