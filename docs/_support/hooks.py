"""MkDocs hooks: the build runs every executed block of the site in a scratch folder of its own.

- The code blocks (markdown-exec) run with the current directory set to a fresh temporary folder, so
  `qlearn train ... --out runs/taxi` on a page writes there and never into the repository, and two
  pages can name the same run folder only if the later one means to reuse it.
- `qlearn` on a page is this checkout's command: the folder of the Python running MkDocs goes first
  on PATH and this checkout's `src/` first on PYTHONPATH (and on sys.path, for the Python blocks).
- `{{book:CHAPTER:NAME}}` is the value the book prints, from `qlearn.book` (`book_macros.py`).
- Servers: the serve how-to starts a real `qlearn serve` (`serve_docs.py`); the build stops it at
  its end, failed or not.
- Figures: a block saves a PNG in the scratch folder and `figures.show(...)` copies it into the
  built page's own folder of the site (never into the repository; see `figures.py`).
"""

from __future__ import annotations

import logging
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

SUPPORT = Path(__file__).resolve().parent
ROOT = SUPPORT.parent.parent
SRC = ROOT / "src"

_state: dict = {}
log = logging.getLogger("mkdocs.hooks.qlearn")


def _prepend(variable: str, entry: str) -> None:
    parts = [p for p in os.environ.get(variable, "").split(os.pathsep) if p and p != entry]
    os.environ[variable] = os.pathsep.join([entry, *parts])


def on_config(config, **kwargs):
    for entry in (str(SRC), str(SUPPORT)):
        if entry not in sys.path:
            sys.path.insert(0, entry)
    _prepend("PATH", str(Path(sys.executable).parent))
    _prepend("PYTHONPATH", str(SRC))
    os.environ.setdefault("MPLBACKEND", "Agg")
    # Rich draws tables to this width in the shell blocks' output (no terminal to ask).
    os.environ["COLUMNS"] = "100"
    return config


def on_pre_build(config, **kwargs):
    _state["home"] = Path.cwd()
    _state["scratch"] = Path(tempfile.mkdtemp(prefix="qlearn-docs-"))
    os.chdir(_state["scratch"])


def on_page_markdown(markdown, page, config, files, **kwargs):
    import book_macros
    import figures

    figures.set_page(Path(config["site_dir"]), page.file.dest_path)
    _state["page_started"] = time.perf_counter()
    return book_macros.render(markdown)


def on_page_content(html, page, config, files, **kwargs):
    # The blocks ran while the page's Markdown was converted: say how long that took.
    seconds = time.perf_counter() - _state.pop("page_started", time.perf_counter())
    log.info("ran the blocks of %s in %.1f s", page.file.src_path, seconds)
    return html


def _leave_scratch() -> None:
    serving = sys.modules.get("serve_docs")  # imported only by a page that started a server
    if serving is not None:
        serving.stop_all()
    if "home" in _state:
        os.chdir(_state.pop("home"))
    scratch = _state.pop("scratch", None)
    if scratch is not None:
        shutil.rmtree(scratch, ignore_errors=True)


def on_post_build(config, **kwargs):
    _leave_scratch()


def on_build_error(error, **kwargs):
    _leave_scratch()
