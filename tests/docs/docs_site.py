"""Building the documentation site from the tests: the command, its environment, one build a session."""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
# A guard against a hung build, not a speed target: the site now runs about twice the blocks it
# did (the serve pages start real servers), and on 2 cores shared with the other test worker its
# build took up to 17 minutes here.
BUILD_TIMEOUT_S = 2400


def docs_env() -> dict[str, str]:
    """The build's environment: this Python's `qlearn` on PATH and this checkout's code first."""
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["NO_MKDOCS_2_WARNING"] = "1"
    return env


def mkdocs_build(config: Path, site: Path, timeout: float = BUILD_TIMEOUT_S) -> subprocess.CompletedProcess:
    """`mkdocs build --strict` of `config` into `site`."""
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "-d", str(site)],
                          cwd=config.parent, env=docs_env(), capture_output=True, text=True, timeout=timeout)


def build_once(folder: Path) -> dict:
    """Build the site into folder/site unless already done; the outcome is kept in folder/build.json."""
    outcome = folder / "build.json"
    with open(folder / "build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not outcome.is_file():
            started = time.perf_counter()
            done = mkdocs_build(ROOT / "mkdocs.yml", folder / "site")
            outcome.write_text(json.dumps({"returncode": done.returncode, "seconds": time.perf_counter() - started,
                                           "log": (done.stdout + done.stderr)[-20000:]}))
    return json.loads(outcome.read_text())
