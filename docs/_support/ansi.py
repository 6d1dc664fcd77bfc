"""Terminal text with colour codes (an env's `render()` in "ansi" mode) as HTML for a page.

Gymnasium's Taxi draws the taxi and the stands with ANSI SGR codes (a yellow or green background
for the taxi, magenta and bold blue for the destination and the passenger); a page shows them as
coloured spans. A build-only block prints `ansi.html(frame)`, as `figures.show` for a figure.
"""

from __future__ import annotations

import html as html_lib
import re

SGR = re.compile(r"\x1b\[([0-9;]*)m")
STYLES = {"1": "font-weight:bold", "31": "color:#c00", "32": "color:#080", "33": "color:#b80", "34": "color:#15c",
          "35": "color:#b0b", "36": "color:#088", "41": "background:#f99", "42": "background:#8e8",
          "43": "background:#fd4", "44": "background:#9bf", "45": "background:#e9e", "46": "background:#8ee"}


def html(text: str) -> str:
    """`text` as a <pre> block, each coloured run a <span> (unknown codes are dropped)."""
    out, open_span = [], False
    position = 0
    for match in SGR.finditer(text):
        out.append(html_lib.escape(text[position:match.start()]))
        position = match.end()
        if open_span:
            out.append("</span>")
            open_span = False
        styles = [STYLES[code] for code in match.group(1).split(";") if code in STYLES]
        if styles:
            out.append(f'<span style="{";".join(styles)}">')
            open_span = True
    out.append(html_lib.escape(text[position:]))
    if open_span:
        out.append("</span>")
    return f'<pre class="qlearn-ansi">{"".join(out)}</pre>'
