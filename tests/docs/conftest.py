"""The documentation site, built once per test session by `mkdocs build --strict`.

The build runs every code block of the site (markdown-exec), so it takes minutes: it happens once
even under pytest-xdist (the first worker builds under a file lock, the others reuse its site).
"""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
BUILD_TIMEOUT_S = 1200


def docs_env() -> dict[str, str]:
    """The build's environment: this Python's `qlearn` on PATH and this checkout's code first."""
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["NO_MKDOCS_2_WARNING"] = "1"
    return env


def mkdocs_build(config: Path, site: Path, timeout: float = BUILD_TIMEOUT_S) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "-d", str(site)],
                          cwd=config.parent, env=docs_env(), capture_output=True, text=True, timeout=timeout)


def _build_once(folder: Path) -> dict:
    """Build into folder/site unless already done; the outcome is kept in folder/build.json."""
    outcome = folder / "build.json"
    with open(folder / "build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not outcome.is_file():
            started = time.perf_counter()
            done = mkdocs_build(ROOT / "mkdocs.yml", folder / "site")
            outcome.write_text(json.dumps({"returncode": done.returncode, "seconds": time.perf_counter() - started,
                                           "log": (done.stdout + done.stderr)[-20000:]}))
    return json.loads(outcome.read_text())


@pytest.fixture(scope="session")
def site_build(tmp_path_factory) -> dict:
    """{"returncode", "seconds", "log", "site": Path} of the one strict build of the site.

    QLEARN_DOCS_SITE=FOLDER tests a site already built there (by `python3 dev.py docs`) instead.
    """
    prebuilt = os.environ.get("QLEARN_DOCS_SITE")
    if prebuilt:
        return {"returncode": 0, "seconds": 0.0, "log": "", "site": Path(prebuilt).resolve()}
    pytest.importorskip("mkdocs", reason="the docs extra is not installed (pip install 'qlearn[docs]')")
    base = tmp_path_factory.getbasetemp()
    # Under pytest-xdist each worker has its own basetemp; their parent is shared by the session.
    folder = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "qlearn-docs-site"
    folder.mkdir(exist_ok=True)
    return {**_build_once(folder), "site": folder / "site"}


@pytest.fixture(scope="session")
def built_site(site_build) -> Path:
    """The built site's folder; the strict build must have passed."""
    assert site_build["returncode"] == 0, f"mkdocs build --strict failed:\n{site_build['log']}"
    return site_build["site"]
