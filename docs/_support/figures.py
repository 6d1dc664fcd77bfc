"""Figures of the site: made by the page's own code while the site is built, never checked in.

A page's block saves a PNG (or SVG) in the build's scratch folder, as a reader's script would; a
build-only block then prints `show(file, caption)`, which copies the file into the built page's
folder of the site and returns the HTML that shows it (markdown-exec captures the block's own
`print`, not this module's, so the block prints). The hook (`hooks.py`) says which page is being built.
"""

from __future__ import annotations

import html
import shutil
from pathlib import Path

_page: dict[str, Path] = {}
# Small results of runs too long for the build (each page names the command that made them).
SAVED = Path(__file__).resolve().parent / "saved"


def set_page(site_dir: Path, dest_path: str) -> None:
    """Record the page being built: its output folder under `site_dir`."""
    _page["folder"] = site_dir / Path(dest_path).parent


def show(file: str, caption: str) -> str:
    """Copy `file` (made by the page's code) next to the built page; the <figure> HTML for it."""
    source = Path(file)
    if not source.is_file() or source.stat().st_size == 0:
        raise FileNotFoundError(f"the page's code did not make {file}")
    folder = _page["folder"]
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, folder / source.name)
    text = html.escape(caption)
    return (f'<figure class="qlearn-figure"><img src="{html.escape(source.name)}" alt="{text}">'
            f"<figcaption>{text}</figcaption></figure>")
