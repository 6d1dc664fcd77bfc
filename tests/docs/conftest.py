"""The documentation site, built once per test session by `mkdocs build --strict`.

The build runs every code block of the site (markdown-exec), so it takes minutes: it happens once
even under pytest-xdist (the first worker builds under a file lock, the others reuse its site).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from docs_site import build_once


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
    return {**build_once(folder), "site": folder / "site"}


@pytest.fixture(scope="session")
def built_site(site_build) -> Path:
    """The built site's folder; the strict build must have passed."""
    assert site_build["returncode"] == 0, f"mkdocs build --strict failed:\n{site_build['log']}"
    return site_build["site"]
