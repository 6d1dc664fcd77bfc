"""The built site in headless Chromium, served over HTTP from 127.0.0.1 as a reader would see it.

Every page loads with no console error or uncaught exception, every image decodes
(naturalWidth > 0), no internal link is broken (its page exists and so does its #anchor), and the
search box finds "Thompson". Skipped when Chromium is absent (`.ci/run` installs it).
"""

from __future__ import annotations

import functools
import html.parser
import json
import sys
import threading
import time
import urllib.parse
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "analysis"))  # the report test's helper
import chromium  # noqa: E402

# One build of the site serves every docs test: keep them on one pytest-xdist worker (--dist loadgroup).
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("docs")]

WAIT_FOR_IMAGES_JS = """Promise.all(Array.from(document.images).map(img => img.decode().catch(() => null)))
  .then(() => JSON.stringify(Array.from(document.images).map(img => ({src: img.src, width: img.naturalWidth}))))"""

SEARCH_JS = """new Promise(resolve => {
  const input = document.querySelector('input.md-search__input');
  if (!input) { resolve(JSON.stringify({error: 'no search box'})); return; }
  input.focus();
  input.value = %s;
  input.dispatchEvent(new Event('input', {bubbles: true}));
  input.dispatchEvent(new KeyboardEvent('keyup', {bubbles: true, key: 'n'}));
  const started = Date.now();
  const poll = () => {
    const items = Array.from(document.querySelectorAll('.md-search-result__item'));
    if (items.length || Date.now() - started > 20000) {
      resolve(JSON.stringify(items.map(item => ({text: item.innerText, links: Array.from(item.querySelectorAll('a')).map(a => a.href)}))));
    } else { setTimeout(poll, 100); }
  };
  poll();
})"""


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def served(built_site):
    """The site over HTTP on 127.0.0.1 (Material's search runs in a web worker, which file:// forbids)."""
    server = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Quiet, directory=str(built_site)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/", built_site
    server.shutdown()
    server.server_close()


@pytest.fixture(scope="module")
def browser():
    executable = chromium.find_chromium()
    if executable is None:
        pytest.skip("chromium is not installed (CI installs it: apt-get install -y chromium)")
    with chromium.Browser(executable, timeout=60.0) as driver:
        target = driver.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = driver.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log"):
            driver.call(f"{domain}.enable", session=session)
        yield driver, session


def pages_of(site: Path) -> list[str]:
    """Every page of the built site, as a path relative to its root ("" for the home page)."""
    pages = []
    for index in sorted(site.rglob("index.html")):
        relative = index.parent.relative_to(site).as_posix()
        pages.append("" if relative == "." else relative + "/")
    return pages


def evaluate(driver, session, expression: str):
    reply = driver.call("Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True},
                        session=session)
    if "exceptionDetails" in reply:
        raise AssertionError(f"{expression[:60]}...: {reply['exceptionDetails']}")
    return json.loads(reply["result"]["value"])


def open_page(driver, session, url: str) -> list[str]:
    """Load `url`; the console errors and uncaught exceptions it raised while loading."""
    driver.events.clear()
    driver.call("Page.navigate", {"url": url}, session=session)
    driver.wait_for("Page.loadEventFired", session=session)
    time.sleep(0.2)  # let scripts started by the load event report
    driver.call("Runtime.evaluate", {"expression": "1"}, session=session)  # drains pending events
    return chromium.console_errors(driver.events)


class _Anchors(html.parser.HTMLParser):
    """The hrefs of a page's links and the ids it defines."""

    def __init__(self):
        super().__init__()
        self.hrefs: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if attrs.get("id"):
            self.ids.add(attrs["id"])
        if tag == "a" and attrs.get("href"):
            self.hrefs.append(attrs["href"])


@functools.lru_cache(maxsize=None)
def parse(path: Path) -> _Anchors:
    """A built page's links and ids (each page is parsed once: the API page is large)."""
    parser = _Anchors()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser


def target_file(site: Path, url_path: str) -> Path:
    """The file that serves `url_path` (a folder serves its index.html)."""
    local = site / urllib.parse.unquote(url_path).lstrip("/")
    return local / "index.html" if url_path.endswith("/") or local.is_dir() else local


def test_every_page_loads_without_console_errors_and_its_images_decode(served, browser):
    base, site = served
    driver, session = browser
    pages = pages_of(site)
    assert len(pages) >= 20, pages
    problems, images_seen = [], 0
    for page in pages:
        errors = open_page(driver, session, base + page)
        if errors:
            problems.append(f"{page or 'home'}: console errors {errors}")
        images = evaluate(driver, session, WAIT_FOR_IMAGES_JS)
        images_seen += len(images)
        problems += [f"{page}: image {image['src']} does not decode" for image in images if image["width"] <= 0]
    assert not problems, "\n".join(problems)
    assert images_seen >= 10, f"only {images_seen} images on the whole site: the figures are missing"


def test_the_check_sees_a_console_error_and_a_broken_image(served, browser, tmp_path):
    # The check above must be able to fail: a page with a thrown error and an image that is no image.
    base, site = served
    driver, session = browser
    broken = site / "broken-check"
    broken.mkdir(exist_ok=True)
    (broken / "not-an-image.png").write_bytes(b"this is not a PNG")
    (broken / "index.html").write_text('<html><body><img src="not-an-image.png"><script>throw new Error("boom")'
                                       "</script></body></html>")
    try:
        errors = open_page(driver, session, base + "broken-check/")
        images = evaluate(driver, session, WAIT_FOR_IMAGES_JS)
    finally:
        for path in broken.iterdir():
            path.unlink()
        broken.rmdir()
    assert any("boom" in str(error) or "Uncaught" in str(error) for error in errors), errors
    assert images and images[0]["width"] == 0


def test_no_internal_link_is_broken(served):
    _, site = served
    broken = []
    for page in pages_of(site):
        source = site / page / "index.html"
        page_url = "/" + page
        for href in parse(source).hrefs:
            parts = urllib.parse.urlsplit(urllib.parse.urljoin(page_url, href))
            if parts.scheme or parts.netloc:  # an outside link (none should point anywhere else)
                continue
            target = target_file(site, parts.path)
            if not target.is_file():
                broken.append(f"{page or 'home'}: {href} -> no {target.relative_to(site)}")
            elif parts.fragment and target.suffix == ".html" and parts.fragment not in parse(target).ids:
                broken.append(f"{page or 'home'}: {href} -> no #{parts.fragment} on {target.relative_to(site)}")
    assert not broken, "\n".join(broken)


def test_the_search_box_finds_thompson(served, browser):
    base, _ = served
    driver, session = browser
    assert open_page(driver, session, base) == []
    results = evaluate(driver, session, SEARCH_JS % json.dumps("Thompson"))
    assert isinstance(results, list) and results, f"no search results for Thompson: {results}"
    assert any("thompson" in result["text"].lower() for result in results), results
    assert any("/tutorials/bandits/" in link for result in results for link in result["links"]), results
