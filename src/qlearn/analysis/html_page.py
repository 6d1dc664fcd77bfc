"""What qlearn's self-contained HTML pages share (`qlearn report`, `qlearn leaderboard --html`):
the inline CSS, escaping, numbers and tables. No scripts and no external URLs: a page opens from disk."""

from __future__ import annotations

import html

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto; max-width: 1100px;
       color: #222; line-height: 1.45; padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ddd; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: 1em 0; font-size: .9em; }
th, td { border: 1px solid #ccc; padding: .3em .6em; text-align: right; }
th { background: #f3f3f3; } td.l, th.l { text-align: left; }
.winner { background: #e8f6e8; padding: .6em 1em; border-left: 4px solid #2a2; }
.nowinner { background: #f6f3e8; padding: .6em 1em; border-left: 4px solid #b90; }
figure { margin: 1em 0; } figcaption { color: #555; font-size: .9em; }
img { max-width: 100%; height: auto; border: 1px solid #eee; }
pre { background: #f7f7f7; padding: .8em; overflow-x: auto; font-size: .85em; }
.note { color: #555; font-size: .9em; }
"""


def escape(value) -> str:
    return html.escape(str(value))


def number(value, digits: int = 2) -> str:
    """A number with thousands separators, `-` when missing."""
    return "-" if value is None else f"{value:,.{digits}f}"


def table(headers: list[str], rows: list[list[str]], left: int = 1) -> str:
    """An HTML table; the first `left` columns align left. Cells are HTML already (escape them first)."""
    head = "".join(f'<th class="l">{escape(h)}</th>' if i < left else f"<th>{escape(h)}</th>" for i, h in enumerate(headers))
    body = "".join("<tr>" + "".join(f'<td class="l">{c}</td>' if i < left else f"<td>{c}</td>" for i, c in enumerate(row))
                   + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def page(title: str, body: str) -> str:
    """A whole page: `title` (plain text) and `body` (HTML), with the shared CSS inline."""
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{escape(title)}</title>
<style>{CSS}</style></head>
<body>
{body}
</body></html>
"""
