#!/usr/bin/env python3
"""Set-up and the two everyday jobs, on a machine that has only Python 3.11+ and pip.

    python3 dev.py quickstart    install qlearn into .venv (once) and run `qlearn quickstart`
    python3 dev.py test          install qlearn with its test extras into .venv (once) and run the tests
    python3 dev.py docs          install the docs extra into .venv (once) and build the site into site/
                                 with --strict, running every code block on it; --serve serves it

They can be run again: the install is skipped while pyproject.toml is unchanged. Arguments after the
job go to `qlearn quickstart`, to pytest (e.g. `python3 dev.py test -k parity`) or to mkdocs.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PYTHON = BIN / ("python.exe" if os.name == "nt" else "python")


def ensure_installed(extras: str) -> None:
    """Create .venv and pip-install qlearn (editable) with `extras`, unless already done."""
    if sys.version_info < (3, 11):
        sys.exit(f"qlearn needs Python 3.11 or newer; this is {sys.version.split()[0]}.")
    stamp = VENV / f".installed-{extras or 'base'}"
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if stamp.is_file() and stamp.read_text() == digest and PYTHON.exists():
        return
    if not PYTHON.exists():
        print(f"Creating {VENV} ...", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    target = f".[{extras}]" if extras else "."
    print(f"Installing qlearn{f'[{extras}]' if extras else ''} into {VENV} (first run only) ...", flush=True)
    subprocess.run([str(PYTHON), "-m", "pip", "install", "--quiet", "--upgrade", "pip"], check=True, cwd=ROOT)
    subprocess.run([str(PYTHON), "-m", "pip", "install", "--quiet", "-e", target], check=True, cwd=ROOT)
    if extras == "test":
        # The Open Bandit Dataset sample ships inside obp; --no-deps takes only its files (its own
        # dependencies pin old pandas and a CUDA torch). qlearn reads the CSVs, never imports obp.
        subprocess.run([str(PYTHON), "-m", "pip", "install", "--quiet", "--no-deps", "obp"], check=True, cwd=ROOT)
    stamp.write_text(digest)


def main(argv: list[str]) -> int:
    job, rest = (argv[0], argv[1:]) if argv else ("", [])
    if job == "quickstart":
        ensure_installed("")
        return subprocess.call([str(BIN / "qlearn"), "quickstart", *rest], cwd=ROOT)
    if job == "test":
        ensure_installed("test")
        # loadgroup keeps the tests marked xdist_group("docs"), which share one build of the site,
        # on one worker, so the other never waits for that build.
        return subprocess.call([str(PYTHON), "-m", "pytest", "-n", "2", "--dist", "loadgroup", "-q", *rest], cwd=ROOT)
    if job == "docs":
        ensure_installed("docs")
        return subprocess.call(docs_command(rest), cwd=ROOT, env=docs_env())
    print(__doc__)
    return 2


def docs_command(rest: list[str]) -> list[str]:
    """`mkdocs build --strict` into site/, or `mkdocs serve` with `--serve`."""
    if "--serve" in rest:
        rest = [arg for arg in rest if arg != "--serve"]
        return [str(PYTHON), "-m", "mkdocs", "serve", "--strict", *rest]
    return [str(PYTHON), "-m", "mkdocs", "build", "--strict", *rest]


def docs_env() -> dict[str, str]:
    """The environment of the docs build: the venv's `qlearn` first on PATH (the site runs it)."""
    return {**os.environ, "PATH": os.pathsep.join([str(BIN), os.environ.get("PATH", "")]),
            "NO_MKDOCS_2_WARNING": "1"}


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
