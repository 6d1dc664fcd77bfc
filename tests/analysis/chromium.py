"""Drive headless Chromium over the DevTools protocol on a pipe, with the standard library only.

`--remote-debugging-pipe` makes Chromium read protocol commands from file descriptor 3 and write
replies and events to descriptor 4, each message one JSON object ended by a NUL byte. That is
enough to load a page, collect console errors and exceptions, evaluate an expression and take a
screenshot, with no selenium, playwright or websocket library.
"""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-extensions",
         "--disable-dev-shm-usage", "--hide-scrollbars", "--mute-audio"]


def find_chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


class Browser:
    """A headless Chromium process driven over a DevTools pipe."""

    def __init__(self, executable: str, window: tuple[int, int] = (1200, 900), timeout: float = 60.0):
        self.timeout = timeout
        self.profile = tempfile.mkdtemp(prefix="qlearn-chromium-")
        to_browser_read, self._to_browser = os.pipe()
        self._from_browser, from_browser_write = os.pipe()

        # The child's fd 3 reads our commands and fd 4 writes its replies; bash maps the pipe ends
        # onto them (dash cannot name fds above 9; a preexec_fn could, but would fork JAX's threads).
        args = [*FLAGS, f"--user-data-dir={self.profile}", f"--window-size={window[0]},{window[1]}",
                "--remote-debugging-pipe", "about:blank"]
        self.process = subprocess.Popen(
            ["bash", "-c", f'exec "$0" "$@" 3<&{to_browser_read} 4>&{from_browser_write}', executable, *args],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            pass_fds=(to_browser_read, from_browser_write))
        os.close(to_browser_read)
        os.close(from_browser_write)
        self._buffer = b""
        self._next_id = 0
        self.events: list[dict] = []

    # -- the protocol ----------------------------------------------------------------------------
    def _send(self, method: str, params: dict | None = None, session: str | None = None) -> int:
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self._to_browser, json.dumps(message).encode() + b"\0")
        return self._next_id

    def _read_message(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError("Chromium did not answer in time")
            ready, _, _ = select.select([self._from_browser], [], [], remaining)
            if ready:
                chunk = os.read(self._from_browser, 1 << 20)
                if not chunk:
                    raise RuntimeError(f"Chromium closed the pipe: {self.process.stderr.read().decode()[-2000:]}")
                self._buffer += chunk
        raw, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(raw)

    def call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        """Send a command and wait for its reply (events that arrive meanwhile are kept)."""
        wanted = self._send(method, params, session)
        deadline = time.monotonic() + self.timeout
        while True:
            message = self._read_message(deadline)
            if message.get("id") == wanted:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            self.events.append(message)

    def wait_for(self, method: str, session: str | None = None) -> dict:
        """Wait for an event (or return one that already came)."""
        for event in self.events:
            if event.get("method") == method and (session is None or event.get("sessionId") == session):
                return event
        deadline = time.monotonic() + self.timeout
        while True:
            message = self._read_message(deadline)
            self.events.append(message)
            if message.get("method") == method and (session is None or message.get("sessionId") == session):
                return message

    def close(self) -> None:
        try:
            self._send("Browser.close")
            self.process.wait(timeout=10)
        except Exception:
            self.process.kill()
            self.process.wait()
        for fd in (self._to_browser, self._from_browser):
            try:
                os.close(fd)
            except OSError:
                pass
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


IMAGES_JS = """JSON.stringify(Array.from(document.images).map(img => ({
  complete: img.complete, width: img.naturalWidth, height: img.naturalHeight,
  scheme: img.src.split(':')[0]})))"""


def check_page(executable: str, page: Path, screenshot: Path) -> dict:
    """Load `page` from a file:// URL; its console errors, exceptions, images and a screenshot."""
    with Browser(executable) as browser:
        target = browser.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = browser.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log"):
            browser.call(f"{domain}.enable", session=session)
        browser.call("Page.navigate", {"url": page.resolve().as_uri()}, session=session)
        browser.wait_for("Page.loadEventFired", session=session)
        result = browser.call("Runtime.evaluate", {"expression": IMAGES_JS, "returnByValue": True}, session=session)
        images = json.loads(result["result"]["value"])
        title = browser.call("Runtime.evaluate", {"expression": "document.title", "returnByValue": True},
                             session=session)["result"]["value"]
        shot = browser.call("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": True},
                            session=session)
        screenshot.write_bytes(base64.b64decode(shot["data"]))
        errors = console_errors(browser.events)
    return {"images": images, "errors": errors, "title": title}


def console_errors(events: list[dict]) -> list[str]:
    """The uncaught exceptions, console errors and error log entries among DevTools `events`."""
    errors = []
    for event in events:
        method, params = event.get("method"), event.get("params", {})
        if method == "Runtime.exceptionThrown":
            errors.append(params["exceptionDetails"].get("text"))
        elif method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            errors.append(json.dumps(params.get("args")))
        elif method == "Log.entryAdded" and params["entry"].get("level") == "error":
            errors.append(f"{params['entry'].get('text')} {params['entry'].get('url', '')}".strip())
    return errors


def cli_screenshot(executable: str, page: Path, screenshot: Path, window=(1200, 2000)) -> subprocess.CompletedProcess:
    """Chromium's own `--screenshot` of a page (the simplest check that it renders at all)."""
    with tempfile.TemporaryDirectory(prefix="qlearn-chromium-") as profile:
        return subprocess.run([executable, *FLAGS, f"--user-data-dir={profile}", f"--screenshot={screenshot}",
                               f"--window-size={window[0]},{window[1]}", page.resolve().as_uri()],
                              capture_output=True, text=True, timeout=120)
