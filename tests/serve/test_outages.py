"""Database outages: PostgreSQL restarted and stopped under traffic, an SQLite database turned
read-only, and an unexpected error: 503 with Retry-After and a sentence (never a 500), service
back by itself, nothing acknowledged lost, and a request id in the 500 of a real bug."""

from __future__ import annotations

import logging
import sqlite3
import threading
import time

import pytest

from serve_helpers import new_postgres_database, running_app
from test_api import error_of


class Traffic:
    """A thread deciding and rewarding every 10 ms; records statuses and the acknowledged rewards."""

    def __init__(self, api, experiment: str = "ads"):
        self.api, self.experiment = api, experiment
        self.statuses: list[tuple[float, int]] = []
        self.acknowledged: dict[str, float] = {}
        self.unexpected: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=60)

    def _check(self, answer) -> bool:
        self.statuses.append((time.monotonic(), answer.status_code))
        if answer.status_code == 503:
            if not answer.headers.get("retry-after") or not answer.json()["error"].endswith("."):
                self.unexpected.append(answer.text)
        elif answer.status_code != 200:
            self.unexpected.append(f"{answer.status_code} {answer.text}")
        return answer.status_code == 200

    def _run(self) -> None:
        i = 0
        while not self._stop.is_set():
            i += 1
            decision_id = f"t{i}"
            if self._check(self.api.post(f"/v1/experiments/{self.experiment}/decisions", "writer",
                                         json={"decision_id": decision_id})):
                value = float(i % 2)
                if self._check(self.api.post(f"/v1/decisions/{decision_id}/reward", "writer", json={"value": value})):
                    self.acknowledged[decision_id] = value
            time.sleep(0.01)

    def first_success_after(self, moment: float) -> float | None:
        return next((when for when, status in self.statuses if when > moment and status == 200), None)


@pytest.mark.slow
def test_postgresql_restarted_and_stopped_under_traffic_answers_503_and_comes_back():
    from qlearn.serve import pgtemp

    if pgtemp.tool("initdb") is None:
        pytest.skip("PostgreSQL's initdb/pg_ctl are not installed (Debian: apt-get install postgresql).")
    pytest.importorskip("psycopg")
    with pgtemp.cluster() as cluster:
        url = new_postgres_database(cluster.url)
        with running_app(url, sweep_seconds=0.2) as api:
            api.experiment("ads", strategy="ucb1")
            with Traffic(api) as traffic:
                time.sleep(1.0)
                cluster.restart()  # pg_ctl restart -m fast
                time.sleep(1.5)
                cluster.stop()
                time.sleep(1.0)
                health = api.client.get("/healthz")
                assert health.status_code == 503 and health.json()["database"] == "unreachable"
                assert health.headers["retry-after"]
                assert "unavailable" in error_of(api.get("/v1/experiments/ads", "reader"), 503)
                time.sleep(1.0)
                cluster.start()
                back = time.monotonic()
                time.sleep(2.0)
                recovered = traffic.first_success_after(back)
            assert api.client.get("/healthz").json() == {"status": "ok", "database": "reachable"}
            assert traffic.unexpected == []
            codes = {status for _, status in traffic.statuses}
            assert codes == {200, 503}, codes
            assert recovered is not None and recovered - back < 5.0, recovered and recovered - back
            log = api.get("/v1/experiments/ads/log?rewarded=true", "reader").text.splitlines()[1:]
            logged = {line.split(",")[0]: float(line.split(",")[4]) for line in log}
            assert all(logged.get(d) == v for d, v in traffic.acknowledged.items())  # nothing acknowledged lost
            shown = api.get("/v1/experiments/ads", "reader").json()
            assert shown["learned_state"]["rewards"] == shown["rewards_learned"] >= len(traffic.acknowledged)


def test_a_read_only_sqlite_database_answers_503_and_recovers(tmp_path, monkeypatch):
    """Root ignores file modes, so the read-only database is SQLite's own error, raised for every
    write while the flag is up (as a read-only file or a full disk makes it)."""
    from qlearn.serve.database import Database

    read_only = threading.Event()
    execute, executemany = Database.execute, Database.executemany

    def refuse_writes(statement: str) -> None:
        if read_only.is_set() and statement.lstrip().upper().startswith(("INSERT", "UPDATE", "DELETE")):
            raise sqlite3.OperationalError("attempt to write a readonly database")

    monkeypatch.setattr(Database, "execute", lambda self, s, p=(): (refuse_writes(s), execute(self, s, p))[1])
    monkeypatch.setattr(Database, "executemany", lambda self, s, rows: (refuse_writes(s), executemany(self, s, rows))[1])
    with running_app(str(tmp_path / "serve.sqlite"), sweep_seconds=0.2) as api:
        api.experiment("ads")
        read_only.set()
        refused = api.post("/v1/experiments/ads/decisions", "writer", json={"decision_id": "x1"})
        assert "readonly" in error_of(refused, 503) and int(refused.headers["retry-after"]) >= 1
        created = api.post("/v1/experiments", json={"name": "new", "arms": ["a", "b"], "strategy": "ucb1"})
        assert "reconnects by itself" in error_of(created, 503)
        read_only.clear()
        deadline = time.monotonic() + 5
        while (answer := api.post("/v1/experiments/ads/decisions", "writer", json={"decision_id": "x1"})).status_code \
                == 503 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert answer.status_code == 200
        assert api.post("/v1/decisions/x1/reward", "writer", json={"value": 1}).json()["learned"]


def test_an_unexpected_error_is_a_sentence_with_the_request_id_its_log_line_carries(api, monkeypatch, caplog):
    from qlearn.serve import operations

    def broken(db, service, only=None):
        raise RuntimeError("a bug")

    monkeypatch.setattr(operations, "list_experiments", broken)
    with caplog.at_level(logging.ERROR, logger="qlearn.serve.requests"):
        answer = api.get("/v1/experiments", "reader")
    message = error_of(answer, 500)
    request_id = answer.json()["request_id"]
    assert request_id in message and answer.headers["x-request-id"] == request_id
    assert any(request_id in record.getMessage() and record.exc_info for record in caplog.records)
    assert api.client.get("/healthz").headers["x-request-id"] != request_id  # one per request
