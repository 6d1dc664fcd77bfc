"""No page credits the book with a value the book does not print (`qlearn.book` is what it prints).

Every sentence of `docs/**/*.md` (each line of a code block counts as one) that credits the book
("the book", "book's", "as printed", "the chapter's") is read for numbers next to a setting
(gamma, alpha, epsilon, a decay, a learning rate, episodes, a memory, a batch, ...). Each must be a
value the table holds for that setting in the chapter the sentence or its page is about; pages
write them as `{{book:CHAPTER:NAME}}` macros (`docs/_support/book_macros.py`), which the scan reads
as the build renders them. The scanner itself is tested on planted sentences, right and wrong.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from docs_site import DOCS

sys.path.insert(0, str(DOCS / "_support"))
import book_macros  # noqa: E402

from qlearn import book  # noqa: E402
from qlearn.errors import QlearnError  # noqa: E402

CREDIT = re.compile(r"\bthe book\b|\bbook's\b|\bas printed\b|\bthe chapter's\b|\(the book\)", re.IGNORECASE)
# A setting word, and the table names a number next to it must be a value of (None: any number
# the chapter prints, for words that several settings share).
SETTINGS = {
    "gamma": ("gamma",), "discount": ("gamma",), "alpha": ("alpha",), "epsilon": ("epsilon",),
    "epsilon-decay": ("epsilon_decay",), "epsilon_decay": ("epsilon_decay",), "epsilon-min": ("epsilon_min",),
    "epsilon_min": ("epsilon_min",),
    "exploration rate": ("epsilon",), "decay": ("epsilon_decay",), "decaying": ("epsilon_decay",),
    "floor": ("epsilon_min",), "learning rate": ("learning_rate",), "sgd": ("learning_rate",),
    "adam": ("learning_rate",), "episodes": None, "episode": None, "memory": None, "batch": None,
    "batches": None, "transitions": None, "units": None, "layers": None, "timesteps": None, "bins": None, "bin": None,
}
SETTING = re.compile(r"(?<!\w)(" + "|".join(sorted(map(re.escape, SETTINGS), key=len, reverse=True))
                     + r")(?!\w)", re.IGNORECASE)
# A number the sentence itself marks as qlearn's, not the book's: "qlearn's 2,000-transition memory".
OURS_BEFORE = re.compile(r"qlearn's\s+$", re.IGNORECASE)
# A number as prose or code writes it (10,000; 0.995; 1e-3; -1; x0.99), not part of a name
# (Taxi-v4, CartPole-v1) and not a chapter's number.
NUMBER = re.compile(r"(?:(?<=\bx)|(?<![\w.\-/]))(?P<sign>-)?(?P<digits>\d{1,3}(?:,\d{3})+|\d+)(?P<frac>\.\d+)?"
                    r"(?P<exp>e-?\d+)?(?![\w.]\d|\w|%| seeds?\b)")
CHAPTER = re.compile(r"\bchapters? (\d)(?:(?:,| and) (\d))*", re.IGNORECASE)
# How far (characters) a number may sit from its setting word.
NEAR = 24


def sentences(markdown: str) -> list[str]:
    """The page's sentences: prose joined per paragraph and split at sentence ends; each code line
    and each table cell on its own."""
    units, paragraph, in_code = [], [], False
    for line in markdown.splitlines():
        if line.lstrip().startswith("```"):
            in_code = not in_code
            units.append(" ".join(paragraph))
            paragraph = []
            continue
        if in_code:
            units.append(line)
        elif line.lstrip().startswith("|"):
            # A table row: each cell speaks for itself (a migration table puts the book's value and
            # Gymnasium's side by side, and only one cell credits the book).
            units.append(" ".join(paragraph))
            paragraph = []
            units.extend(cell.strip() for cell in line.strip().strip("|").split("|"))
        elif not line.strip() or re.match(r"\s*(?:[-*]|\d+\.) ", line) or line.startswith("#"):
            units.append(" ".join(paragraph))
            paragraph = [line]
        else:
            paragraph.append(line.strip())
    units.append(" ".join(paragraph))
    return [s for unit in units for s in re.split(r"(?<=[.!?])\s+(?=[A-Z`(\[])", unit) if s.strip()]


def page_chapters(markdown: str) -> set[int]:
    """The chapters a page is about, from its title ("... (chapter 4)"); empty: any."""
    title = next((line for line in markdown.splitlines() if line.startswith("# ")), "")
    return {int(n) for match in CHAPTER.finditer(title) for n in match.groups() if n}


def allowed(names, chapters: set[int]) -> set[float]:
    """The values the table holds for `names` (None: every number) in `chapters` (empty: any)."""
    rows = [p for p in book.TABLE if (not chapters or p.chapter in chapters) and (names is None or p.name in names)]
    values = set()
    for printed in rows:
        for v in printed.value if isinstance(printed.value, tuple) else (printed.value,):
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                values.add(float(v))
    return values


def numbers_by_setting(sentence: str) -> list[tuple[float, str]]:
    """(number, its nearest setting word) for each number within NEAR characters of one."""
    words = [(m.start(), m.end(), m[1].lower()) for m in SETTING.finditer(sentence)]
    found = []
    for m in NUMBER.finditer(sentence):
        # a chapter's number: "chapter 4", or code that reads the table, book.value(4, "gamma")
        if re.search(r"(?:chapters?\s*|book\.(?:value|row)\()$", sentence[:m.start()], re.IGNORECASE):
            continue
        if OURS_BEFORE.search(sentence[:m.start()]):
            continue
        # Nearest word first; at equal distance the word before the number ("gamma 0.7, epsilon").
        gaps = [(max(start - m.end(), m.start() - end), start > m.start(), word) for start, end, word in words]
        near = sorted(gap for gap in gaps if gap[0] <= NEAR)
        if near:
            text = (m["sign"] or "") + m["digits"].replace(",", "") + (m["frac"] or "") + (m["exp"] or "")
            found.append((float(text), near[0][2]))
    return found


def wrong_credits(markdown: str, page: str = "page") -> list[str]:
    """'page: number (setting) in: sentence' for every credited number the table does not hold."""
    markdown = book_macros.render(markdown)
    default = page_chapters(markdown)
    wrong = []
    for sentence in sentences(markdown):
        if not CREDIT.search(sentence):
            continue
        named = {int(n) for match in CHAPTER.finditer(sentence) for n in match.groups() if n}
        chapters = named or default
        for number, word in numbers_by_setting(sentence):
            if not any(abs(number - v) <= 1e-9 * max(1.0, abs(v)) for v in allowed(SETTINGS[word], chapters)):
                wrong.append(f"{page}: {number:g} ({word}, chapters {sorted(chapters) or 'any'}) in: {sentence}")
    return wrong


def test_no_page_credits_the_book_with_a_value_it_does_not_print():
    pages = sorted(p for p in DOCS.rglob("*.md") if "_support" not in p.parts)
    wrong = [w for p in pages for w in wrong_credits(p.read_text(encoding="utf-8"), str(p.relative_to(DOCS)))]
    assert not wrong, "values credited to the book that qlearn.book does not hold:\n" + "\n".join(wrong)


PLANTED = """# Q-learning on Taxi (chapter 4)

The book uses alpha 0.1, gamma 0.9 and epsilon 0.1 over 10,000 episodes. The book's gamma is
{{book:4:gamma}}. In chapter 6 the book uses gamma 0.1. The default gamma of qlearn is 0.9. The
book's memory is qlearn's 2,000 transitions.

- `--epsilon 1.0 --epsilon-decay 0.999` decays epsilon once per episode, as the book does.

```python
curve = {"0.999 per episode, floor 0.01 (the book)": schedule}
```
"""


def test_the_scanner_finds_planted_wrong_credits_and_passes_right_ones():
    wrong = wrong_credits(PLANTED)
    flagged = [line.split(" in: ")[0].split(": ", 1)[1] for line in wrong]
    assert flagged == ["0.9 (gamma, chapters [4])",  # chapter 4's gamma is 0.1
                       "0.1 (gamma, chapters [6])",  # 0.1 is chapter 4's gamma and chapter 6's alpha
                       "1 (epsilon, chapters [4])", "0.999 (epsilon-decay, chapters [4])",
                       "0.999 (episode, chapters [4])", "0.01 (floor, chapters [4])"]
    # 0.1 for alpha and epsilon, 10,000 episodes and the macro's 0.1 are the table's; "The default
    # gamma of qlearn is 0.9" credits nothing to the book, and "qlearn's 2,000" says whose it is.
    assert not wrong_credits("# Taxi (chapter 4)\n\nThe book uses gamma {{book:4:gamma}} and 10,000 episodes.\n")
    # In a table each cell is read alone: Gymnasium's cell beside the book's is not credited to it,
    # while a cell that credits the book with a wrong value is still flagged.
    table = ("# Taxi (chapter 4)\n\n| gym | Gymnasium | why |\n|---|---|---|\n"
             "| gamma 0.1 | gamma 0.9 | the book's gamma, Gymnasium's example |\n"
             "| episodes | 500 episodes | the book's 2,000 episodes |\n")
    assert [line.split(" in: ")[0] for line in wrong_credits(table)] == ["page: 2000 (episodes, chapters [4])"]


def test_macros_render_the_tables_values():
    assert book_macros.render("{{book:4:gamma}} {{book:4:episodes}} {{book:6:hidden}} {{book:3:max_episode_steps}}") \
        == "0.1 10,000 24-24 none"
    with pytest.raises(QlearnError, match="prints no 'lambda'"):
        book_macros.render("{{book:4:lambda}}")


def test_the_table_holds_what_the_issue_quotes():
    assert (book.value(4, "gamma"), book.value(4, "alpha"), book.value(4, "epsilon")) == (0.1, 0.1, 0.1)
    assert (book.value(5, "gamma"), book.value(5, "epsilon"), book.value(5, "episodes")) == (0.7, 0.2, 2000)
    assert (book.value(6, "gamma"), book.value(6, "epsilon_decay")) == (1.0, 0.99)
    assert book.value(6, "terminal_reward") == -1.0
    assert book.value(3, "average_steps_10000") == 2255.7757 and book.value(4, "average_steps_10000") == 46.0174
