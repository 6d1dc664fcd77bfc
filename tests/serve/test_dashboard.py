"""The live dashboard in headless Chromium against a real server: the page asks for a key, loads
offline assets only, draws both charts, and shows the numbers the JSON API gives."""

from __future__ import annotations

import base64
import json
import sys
import time
from pathlib import Path

import pytest

from serve_helpers import Server, make_key

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "analysis"))
from chromium import Browser, console_errors, find_chromium  # noqa: E402

ROWS_JS = """JSON.stringify(Array.from(document.querySelectorAll('#arms tbody tr')).map(tr =>
  Object.fromEntries(Array.from(tr.cells).map(td => [td.dataset.field, td.textContent]))))"""
CHARTS_JS = """JSON.stringify(Array.from(document.querySelectorAll('#shares canvas, #means canvas')).map(c =>
  [c.width, c.height]))"""


def evaluate(browser, session, expression):
    answer = browser.call("Runtime.evaluate", {"expression": expression, "returnByValue": True}, session=session)
    return answer["result"].get("value")


def wait_until(browser, session, expression, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if evaluate(browser, session, expression):
            return
        time.sleep(0.2)
    raise AssertionError(f"the page never satisfied {expression}: {evaluate(browser, session, 'document.body.innerText')}")


def seeded_server(tmp_path):
    """A server with an A/B experiment that has decisions and rewards; (server, reader key, admin key)."""
    import httpx

    db = str(tmp_path / "serve.sqlite")
    admin, writer, reader = (make_key(db, role) for role in ("admin", "writer", "reader"))
    server = Server(db)
    client = httpx.Client(base_url=server.url, timeout=120)
    created = client.post("/v1/experiments", headers={"Authorization": f"Bearer {admin}"},
                          json={"name": "homepage", "arms": ["red", "green", "blue"], "strategy": "thompson", "mode": "ab"})
    assert created.status_code == 201, created.text
    decided = client.post("/v1/experiments/homepage/decisions/batch", headers={"Authorization": f"Bearer {writer}"},
                          json={"decisions": [{"decision_id": f"v{i}"} for i in range(90)]}).json()["decisions"]
    for i, decision in enumerate(decided):
        if i % 3:
            client.post(f"/v1/decisions/{decision['decision_id']}/reward", headers={"Authorization": f"Bearer {writer}"},
                        json={"value": float(decision["arm"] == "green" or i % 5 == 0)})
    return server, reader, client


@pytest.mark.slow
def test_the_dashboard_draws_its_charts_and_shows_the_apis_numbers(tmp_path):
    executable = find_chromium()
    if executable is None:
        pytest.skip("headless Chromium is not installed (Debian: apt-get install chromium).")
    server, reader, client = seeded_server(tmp_path)
    try:
        with Browser(executable, window=(1200, 1400)) as browser:
            target = browser.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            session = browser.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            for domain in ("Page", "Runtime", "Log", "Network"):
                browser.call(f"{domain}.enable", session=session)
            browser.call("Page.navigate", {"url": server.url + "/"}, session=session)
            browser.wait_for("Page.loadEventFired", session=session)
            assert "Enter a reader key" in evaluate(browser, session, "document.getElementById('status').textContent")
            evaluate(browser, session, f"document.getElementById('key').value = {json.dumps(reader)};"
                                       f"document.getElementById('key-form').requestSubmit(); true")
            wait_until(browser, session, "window.dashboard.rendered > 0")
            assert evaluate(browser, session, "window.dashboard.error") is None
            assert evaluate(browser, session, f"sessionStorage.getItem('qlearn-serve-key') === {json.dumps(reader)}")
            shown = client.get("/v1/experiments/homepage", headers={"Authorization": f"Bearer {reader}"}).json()
            rows = json.loads(evaluate(browser, session, ROWS_JS))
            assert [row["arm"] for row in rows] == ["red", "green", "blue"]
            for row, arm in zip(rows, shown["arms"]):
                assert int(row["decisions"]) == arm["decisions"] and int(row["rewards"]) == arm["rewards"]
                assert row["mean"] == f"{arm['mean']:.4f}"
                assert row["ci95"] == f"{arm['ci95'][0]:.4f} to {arm['ci95'][1]:.4f}"
                assert row["probability_best"] == f"{100 * arm['probability_best']:.1f}%"
            assert sum(int(row["decisions"]) for row in rows) == 90
            srm = evaluate(browser, session, "document.getElementById('srm').textContent")
            assert "Sample-ratio check" in srm and ("matches" in srm) == (not shown["sample_ratio"]["mismatch"])
            canvases = json.loads(evaluate(browser, session, CHARTS_JS))
            assert len(canvases) == 2 and all(w > 100 and h > 100 for w, h in canvases)
            assert evaluate(browser, session, "document.querySelectorAll('#tail tbody tr').length") == 20
            requested = [e["params"]["request"]["url"] for e in browser.events if e.get("method") == "Network.requestWillBeSent"]
            assert requested and all(url.startswith(server.url) for url in requested), requested  # offline: no CDN
            shot = browser.call("Page.captureScreenshot", {"format": "png"}, session=session)
            (tmp_path / "dashboard.png").write_bytes(base64.b64decode(shot["data"]))
            assert console_errors(browser.events) == []
    finally:
        server.terminate()
