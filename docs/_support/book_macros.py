"""`{{book:CHAPTER:NAME}}` on a page is the value the book prints, read from `qlearn.book`.

The hook (`hooks.py`) replaces every such macro before the page is converted, so a page that says
"the book uses gamma {{book:4:gamma}}" shows the table's value and can never drift from it; an
unknown name fails the build with the table's own sentence. `tests/docs/test_book_claims.py`
reads the pages through `render` too.
"""

from __future__ import annotations

import re

MACRO = re.compile(r"\{\{book:(?P<chapter>\d+):(?P<name>\w+)\}\}")


def show(value) -> str:
    """A printed value as prose: 10,000; 0.1; 2255.7757; 1 (for 1.0); 24-24 for a tuple; none for None."""
    if value is None:
        return "none"
    if isinstance(value, tuple):
        return "-".join(show(v) for v in value)
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:,}"
    return str(value)  # a fraction as printed: 2255.7757, 0.99


def render(markdown: str) -> str:
    """`markdown` with every `{{book:CHAPTER:NAME}}` replaced by the book's value."""
    from qlearn import book

    return MACRO.sub(lambda m: show(book.value(int(m["chapter"]), m["name"])), markdown)
