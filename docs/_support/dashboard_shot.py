"""The serve page's screenshot: the live dashboard of a running server, in headless Chromium.

Build-only (the page's hidden block calls it): it opens the server's `/`, types the reader key
into the page's form as a reader would, waits for the first render and saves a PNG. It drives
Chromium with the tests' standard-library DevTools client (`tests/analysis/chromium.py`).
"""

from __future__ import annotations

import base64
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "analysis"))
from chromium import Browser, find_chromium  # noqa: E402


def screenshot(url: str, key: str, path: str, window=(1200, 1150)) -> str:
    """Save the dashboard at `url` as seen with `key` to `path`; returns `path`."""
    executable = find_chromium()
    if executable is None:
        raise RuntimeError("the serve page's screenshot needs Chromium (Debian: apt-get install chromium)")
    with Browser(executable, window=window) as browser:
        target = browser.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = browser.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        browser.call("Page.enable", session=session)
        browser.call("Page.navigate", {"url": url}, session=session)
        browser.wait_for("Page.loadEventFired", session=session)

        def evaluate(expression):
            return browser.call("Runtime.evaluate", {"expression": expression, "returnByValue": True},
                                session=session)["result"].get("value")

        evaluate(f"document.getElementById('key').value = {json.dumps(key)};"
                 f"document.getElementById('key-form').requestSubmit(); true")
        deadline = time.monotonic() + 60
        while not evaluate("window.dashboard.rendered > 0"):
            if time.monotonic() > deadline:
                raise RuntimeError(f"the dashboard did not render: {evaluate('document.body.innerText')}")
            time.sleep(0.2)
        shot = browser.call("Page.captureScreenshot", {"format": "png"}, session=session)
    Path(path).write_bytes(base64.b64decode(shot["data"]))
    return path
