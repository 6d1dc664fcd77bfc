"""The documentation site builds with --strict, and every code block on it runs.

markdown-exec runs each ```python and ```console block marked exec="on" while the site is built; a
block that raises or exits non-zero is a warning, and --strict turns any warning into a failed
build. So the strict build is the test that every block runs; the tests below make sure that
nothing escapes it: no code block goes unexecuted without saying why, a failing block does fail
the build, the figures are on the pages, and the CLI reference is the command's own.
"""

from __future__ import annotations

import html
import re
import textwrap
from pathlib import Path

import pytest

from docs_site import DOCS, mkdocs_build

FENCE = re.compile(r"^(?P<indent>[ ]*)```(?P<lang>[\w-]*)(?P<options>[^\n]*)$", re.MULTILINE)
CODE_LANGUAGES = {"python", "py", "console", "bash", "sh", "shell", "pycon"}
NOT_EXECUTED = re.compile(r"<!-- not executed: (?P<reason>[^>]{10,}) -->\s*$")
# The tests that need the built site share one build: one pytest-xdist worker runs them all.
on_the_built_site = pytest.mark.xdist_group("docs")
TUTORIALS = ("concepts", "gym-api", "random-baseline", "q-learning", "numpy-network", "q-network", "dqn", "bandits",
             "more-envs")


def code_blocks(text: str) -> list[dict]:
    """The fenced blocks of a Markdown page: language, options and the text before the fence."""
    blocks, inside = [], False
    for match in FENCE.finditer(text):
        if inside:  # a closing fence
            inside = False
            continue
        inside = True
        blocks.append({"lang": match["lang"], "options": match["options"], "before": text[:match.start()],
                       "line": text[:match.start()].count("\n") + 1})
    return blocks


def pages() -> list[Path]:
    return sorted(path for path in DOCS.rglob("*.md") if "_support" not in path.parts)


def test_every_code_block_runs_or_says_why_not():
    unexplained, executed = [], 0
    for page in pages():
        for block in code_blocks(page.read_text(encoding="utf-8")):
            if block["lang"] not in CODE_LANGUAGES:
                continue
            if re.search(r'\bexec="(on|1|true|yes)"', block["options"]):
                executed += 1
            elif not NOT_EXECUTED.search(block["before"]):
                unexplained.append(f"{page.relative_to(DOCS)}:{block['line']} ```{block['lang']}{block['options']}")
    assert not unexplained, ("code blocks that neither run (exec=\"on\") nor say why not "
                             "(<!-- not executed: REASON --> just before the fence):\n" + "\n".join(unexplained))
    assert executed >= 60, f"only {executed} executed blocks: the check above is reading the pages wrongly"


def test_the_block_finder_sees_unexecuted_code():
    page = textwrap.dedent('''\
        ```python
        print("not run")
        ```

        <!-- not executed: it needs a cluster of machines -->
        ```bash
        ray start --head
        ```

        ```python exec="on"
        print("run")
        ```
        ''')
    blocks = code_blocks(page)
    assert [(b["lang"], 'exec="on"' in b["options"]) for b in blocks] == [("python", False), ("bash", False),
                                                                          ("python", True)]
    assert not NOT_EXECUTED.search(blocks[0]["before"]) and NOT_EXECUTED.search(blocks[1]["before"])


@pytest.mark.slow
@on_the_built_site
def test_the_site_builds_strictly(site_build):
    assert site_build["returncode"] == 0, f"mkdocs build --strict failed:\n{site_build['log']}"
    print(f"\ndocs build: {site_build['seconds']:.0f} s")


@pytest.mark.slow
def test_a_failing_block_fails_the_strict_build(tmp_path):
    pytest.importorskip("mkdocs", reason="the docs extra is not installed (pip install 'qlearn[docs]')")
    (tmp_path / "docs").mkdir()
    (tmp_path / "mkdocs.yml").write_text(textwrap.dedent("""\
        site_name: failing blocks
        plugins: [markdown-exec]
        markdown_extensions: [pymdownx.superfences]
        """))
    (tmp_path / "docs" / "index.md").write_text(textwrap.dedent("""\
        # A page whose blocks fail

        ```python exec="on"
        raise ValueError("this block fails")
        ```

        ```console exec="on" source="console"
        $ qlearn train No-Such-Env-v0
        ```
        """))
    done = mkdocs_build(tmp_path / "mkdocs.yml", tmp_path / "site", timeout=300)
    log = done.stdout + done.stderr
    assert done.returncode != 0, log
    assert "Execution of python code block" in log and "this block fails" in log, log
    assert "Execution of console code block" in log and "unexpected code 2" in log, log


@pytest.mark.slow
@on_the_built_site
@pytest.mark.parametrize("page", TUTORIALS)
def test_each_tutorial_shows_figures_made_by_its_code(built_site, page):
    built = built_site / "tutorials" / page / "index.html"
    sources = re.findall(r'<img src="([^"]+)"', built.read_text(encoding="utf-8"))
    assert sources, f"tutorials/{page} has no figure"
    for source in sources:
        image = (built.parent / source).read_bytes()
        assert image[:8] == b"\x89PNG\r\n\x1a\n" or image[:6] in (b"GIF89a", b"GIF87a"), source


def test_no_figure_is_checked_in():
    images = [p for p in DOCS.rglob("*") if p.suffix.lower() in (".png", ".gif", ".svg", ".jpg", ".jpeg")]
    assert not images, f"figures must be made by the build, not checked in: {images}"


@pytest.mark.slow
@on_the_built_site
def test_the_cli_reference_is_the_commands_own(built_site):
    import typer

    from qlearn.cli import app

    text = (built_site / "reference" / "cli" / "index.html").read_text(encoding="utf-8")

    def walk(command, prefix):
        yield prefix, command
        for name, sub in getattr(command, "commands", {}).items():
            yield from walk(sub, f"{prefix} {name}")

    for path, command in walk(typer.main.get_command(app), "qlearn"):
        assert f"<code>{path}</code>" in text, f"{path} is missing from the CLI reference"
        for param in command.params:
            for flag in getattr(param, "opts", []):
                if flag.startswith("--") and not getattr(param, "hidden", False):
                    assert flag in text, f"{path} {flag} is missing from the CLI reference"


@pytest.mark.slow
@on_the_built_site
def test_the_built_site_runs_this_checkouts_code(built_site):
    # The home page's example is executed, so its output (the optimum 7.93) is on the built page.
    home = (built_site / "index.html").read_text(encoding="utf-8")
    assert "optimum: 7.93" in home and "random policy: -771.09" in home


def support_module(name: str):
    """A module of docs/_support (the build's helpers), imported as the build imports it."""
    import importlib
    import sys

    sys.path.insert(0, str(DOCS / "_support"))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(DOCS / "_support"))


def page_text(built: Path) -> str:
    """The visible text of a built page: tags dropped, entities decoded."""
    return html.unescape(re.sub(r"<[^>]+>", "", built.read_text(encoding="utf-8")))


@pytest.mark.slow
@on_the_built_site
def test_the_serve_page_ran_against_a_live_server(built_site):
    text = page_text(built_site / "how-to" / "serve" / "index.html")
    # Answers only a running server gives: its address, the decision with a propensity the
    # strategy computed, and the same answer for the same id.
    assert re.search(r"started the server on port \d+ and put its address in \$URL \(http://127\.0\.0\.1:\d+\)", text)
    answers = re.findall(r'\{"decision_id":"visit-42".*?"propensity":([0-9.]+).*?\}', text)
    assert len(answers) >= 2 and len(set(answers)) == 1 and 0 < float(answers[0]) <= 1, answers
    assert '"duplicate":true' in text and "(HTTP 409)" in text and "(HTTP 401)" in text
    # The counts add up: 1 decision by curl and 20 batches of 100 by the Client, each rewarded.
    assert "2,001 decisions, 2,001 rewards learned" in text
    per_arm = [int(n) for n in re.findall(r"\{'arm': 'ad-[abc]', 'decisions': (\d+)", text)]
    assert len(per_arm) == 3 and sum(per_arm) == 2001, per_arm
    assert "log.csv: 2,001 rounds, 3 ads" in text  # the exported log, read by qlearn bandit offline
    assert re.search(r"qlearn_serve_decisions_total\{[^}]*\} \d", text)  # /metrics of the same process
    assert "while it is down: cannot reach the service" in text and "the same: True" in text
    assert '"status":"stopped"' in text and 'is stopped for good (a stopped experiment cannot be resumed)' in text and "(HTTP 409)" in text


@pytest.mark.slow
@on_the_built_site
def test_the_http_api_page_lists_every_route_of_the_app(built_site):
    http_api = support_module("http_api")
    text = page_text(built_site / "reference" / "http-api" / "index.html")
    routes = http_api.routes()
    assert len(routes) >= 13 and ("POST", "/v1/experiments/{name}/decisions") in routes
    for method, path in routes:
        assert f"{method} {path}" in text, f"{method} {path} is missing from the HTTP API page"
    for field in ("reward_wait_seconds", "decision_id", "min_weight", "rate_limit"):
        assert field in text


def test_the_http_api_page_draws_fields_from_the_schema():
    http_api = support_module("http_api")
    document = {"paths": {"/v1/things/{name}": {"post": {
        "summary": "Make a thing", "tags": ["things"],
        "parameters": [{"name": "name", "in": "path", "required": True, "schema": {"type": "string"}}],
        "requestBody": {"required": True,
                        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Thing"}}}},
        "responses": {"201": {"description": "Made"}}}}, "/docs": {"get": {"summary": "skipped"}}},
        "components": {"schemas": {"Thing": {"type": "object", "required": ["size"], "properties": {
            "size": {"type": "integer", "description": "How big."},
            "tags": {"type": "array", "items": {"type": "string"}, "default": [], "maxItems": 3},
            "note": {"anyOf": [{"type": "string"}, {"type": "null"}]}}}}}}
    text = http_api.markdown(document)
    assert "## `POST /v1/things/{name}`" in text and "Make a thing" in text and "skipped" not in text
    assert "| `size` | integer | yes |  | How big. |" in text
    assert "| `tags` | array of string | no | `[]` | maxItems 3. |" in text
    assert "| `note` | string or null | no | `null` |" in text
    assert "Responses: 201 Made." in text


@pytest.mark.slow
@on_the_built_site
def test_the_alpha_section_shows_what_its_prose_says(built_site):
    text = page_text(built_site / "tutorials" / "concepts" / "index.html")
    rows = re.findall(r"alpha ([\d.]+) +mean \|Q - Q\*\| ([\d.]+) +greedy policy succeeds ([\d.]+)", text)
    assert len(rows) == 10, rows
    deterministic, slippery = rows[:5], rows[5:]
    error = {kind: [float(r[1]) for r in rows] for kind, rows in (("det", deterministic), ("slip", slippery))}
    success = {kind: [float(r[2]) for r in rows] for kind, rows in (("det", deterministic), ("slip", slippery))}
    assert error["det"][-1] == 0.0 and error["det"] == sorted(error["det"], reverse=True)  # falls to 0 at alpha 1
    assert error["slip"][-1] == max(error["slip"]) and success["slip"][-1] < 0.5 < min(success["slip"][:2])
    optimum = float(re.search(r"slippery ice \(the optimal policy succeeds ([\d.]+)\)", text).group(1))
    assert all(optimum - s < 0.1 for s in success["slip"][:2])  # "within a few points of the optimum"


@pytest.mark.slow
@on_the_built_site
def test_the_book_table_section_shows_what_its_prose_says(built_site):
    text = page_text(built_site / "tutorials" / "bandits" / "index.html")
    shares = [float(s) for s in re.findall(r"^[A-E] +(0\.\d+)$", text, re.MULTILINE)]
    assert len(shares) == 5 and all(0.19 <= s <= 0.21 for s in shares), shares  # the book's 0.19-0.21
    ends = dict(re.findall(r"^(random|greedy|epsilon 1\.0, x0\.999 a view) .*ends on the best ad in (\d+)% of replays",
                           text, re.MULTILINE))
    assert int(ends["epsilon 1.0, x0.999 a view"]) > 75 and int(ends["greedy"]) < 75, ends
