"""No request waits for another's compile, import or statistics: a ticker deciding every 20 ms on
one experiment while a second one (a strategy and shape never compiled in this cache) is
created, shown and sent a batch of 1,000 decisions, and a 10,000-arm one is refused, on a real
`qlearn serve` over loopback."""

from __future__ import annotations

import threading
import time

import pytest

from serve_helpers import Server, make_key

LIMIT_SECONDS = 0.1


@pytest.mark.slow
def test_a_ticker_sees_no_answer_over_100_ms_while_another_experiment_is_created_shown_and_batched(
        tmp_path, monkeypatch):
    import httpx

    monkeypatch.setenv("QLEARN_CACHE_DIR", str(tmp_path / "cache"))  # cold: every program really compiles
    db = str(tmp_path / "serve.sqlite")
    admin, writer = make_key(db, "admin"), make_key(db, "writer")
    server = Server(db)
    try:
        headers = {"Authorization": f"Bearer {admin}"}
        client = httpx.Client(base_url=server.url, headers=headers, timeout=120)
        first = client.post("/v1/experiments", json={"name": "first", "arms": ["a", "b", "c"], "strategy": "thompson"})
        assert first.status_code == 201, first.text
        latencies, moments, failures, stop = [], [], [], threading.Event()
        phases = {}  # phase -> (start, end) in perf_counter seconds

        def tick():
            with httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {writer}"}, timeout=10) as ticker:
                while not stop.is_set():
                    started = time.perf_counter()
                    answer = ticker.post("/v1/experiments/first/decisions", json={})
                    latencies.append(time.perf_counter() - started)
                    moments.append(started)
                    if answer.status_code != 200:
                        failures.append(answer.text)
                    time.sleep(0.02)

        thread = threading.Thread(target=tick, daemon=True)
        thread.start()
        time.sleep(0.5)
        features = ["age", "visits", "mobile"]
        phases["create"] = [time.perf_counter()]
        created = client.post("/v1/experiments", json={"name": "second", "arms": [f"ad-{i}" for i in range(7)],
                                                      "strategy": "linucb:0.5", "features": features})
        assert created.status_code == 201, created.text
        phases["create"].append(time.perf_counter())
        phases["huge"] = [time.perf_counter()]  # over the arm limit: one sentence at once, nobody waits
        huge = client.post("/v1/experiments", json={"name": "huge", "arms": [f"ad-{i}" for i in range(10_000)],
                                                   "strategy": "thompson"})
        assert huge.status_code == 422 and "the limit is 1,000" in huge.json()["error"], huge.text
        phases["huge"].append(time.perf_counter())
        phases["show"] = [time.perf_counter()]
        shown = client.get("/v1/experiments/second")
        phases["show"].append(time.perf_counter())
        phases["batch"] = [time.perf_counter()]
        assert shown.status_code == 200 and len(shown.json()["arms"]) == 7
        batch = client.post("/v1/experiments/second/decisions/batch", headers={"Authorization": f"Bearer {writer}"},
                            json={"decisions": [{"context": {"age": i % 70, "visits": i % 9, "mobile": i % 2}}
                                                for i in range(1000)]})
        phases["batch"].append(time.perf_counter())
        assert batch.status_code == 200 and len(batch.json()["decisions"]) == 1000
        assert client.get("/v1/experiments/second").json()["decisions"] == 1000
        time.sleep(0.5)
        stop.set()
        thread.join(timeout=30)
        assert failures == []
        assert len(latencies) > 20
        slow = [(round(latency * 1e3, 1), next((p for p, (a, b) in phases.items() if a - latency <= moment <= b), "-"))
                for moment, latency in zip(moments, latencies) if latency >= LIMIT_SECONDS]
        print(f"ticker: {len(latencies)} decisions, slowest {sorted(latencies)[-5:]} s; phases "
              f"{ {p: round(b - a, 2) for p, (a, b) in phases.items()} } s")
        assert slow == [], f"answers over {LIMIT_SECONDS * 1e3:g} ms (ms, during): {slow}"
    finally:
        server.terminate()
