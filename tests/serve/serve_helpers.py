"""Helpers and fixtures of the service's tests: databases (SQLite files and a throwaway PostgreSQL cluster),
an in-process app with keys, and real `qlearn serve` processes on 127.0.0.1."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

SRC = Path(__file__).resolve().parents[2] / "src"


@pytest.fixture(scope="session")
def postgres_cluster():
    """A throwaway PostgreSQL cluster for the session; yields its base URL."""
    from qlearn.serve import pgtemp

    if pgtemp.tool("initdb") is None or pgtemp.tool("pg_ctl") is None:
        pytest.skip("PostgreSQL's initdb/pg_ctl are not installed (Debian: apt-get install postgresql).")
    pytest.importorskip("psycopg")
    with pgtemp.temporary_cluster() as base:
        yield base


def new_postgres_database(base: str) -> str:
    from qlearn.serve import pgtemp

    return pgtemp.new_database(base)


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    """A fresh, empty database of each kind."""
    if request.param == "sqlite":
        return str(tmp_path / "serve.sqlite")
    return new_postgres_database(request.getfixturevalue("postgres_cluster"))


def make_key(url: str, role: str, experiment: str | None = None, rate_limit: float | None = None) -> str:
    from qlearn.serve import key_store
    from qlearn.serve.database import Database
    from qlearn.serve.schema import migrate

    db = Database(url)
    try:
        migrate(db)
        with db.transaction():
            return key_store.create_key(db, None, role, experiment, rate_limit)["key"]
    finally:
        db.close()


class Api:
    """A TestClient with keys: `api.post(path, role, json=...)` sends the role's key."""

    def __init__(self, client, keys):
        self.client, self.keys = client, keys

    def _headers(self, role):
        return {} if role is None else {"Authorization": f"Bearer {self.keys.get(role, role)}"}

    def get(self, path, role="admin", **kwargs):
        return self.client.get(path, headers={**self._headers(role), **kwargs.pop("headers", {})}, **kwargs)

    def post(self, path, role="admin", **kwargs):
        return self.client.post(path, headers={**self._headers(role), **kwargs.pop("headers", {})}, **kwargs)

    def experiment(self, name="ads", **settings):
        body = {"name": name, "arms": ["a", "b", "c"], "strategy": "thompson", **settings}
        answer = self.post("/v1/experiments", json=body)
        assert answer.status_code == 201, answer.text
        return answer.json()


@contextlib.contextmanager
def running_app(url: str, **options):
    from fastapi.testclient import TestClient

    from qlearn.serve.app import create_app

    keys = {role: make_key(url, role) for role in ("admin", "writer", "reader")}
    with TestClient(create_app(url, **options)) as client:
        yield Api(client, keys)


@pytest.fixture
def api(db_url):
    with running_app(db_url, sweep_seconds=0.2) as api:
        yield api


class Server:
    """A `qlearn serve` process on 127.0.0.1."""

    def __init__(self, db: str, port: int | None = None, extra=()):
        from qlearn.serve.pgtemp import free_port

        self.db, self.port = db, port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "PYTHONPATH": str(SRC), "QLEARN_CPU_DEVICES": "1"}
        env.pop("XLA_FLAGS", None)
        self.process = subprocess.Popen([sys.executable, "-m", "qlearn.cli", "serve", "--db", db, "--port",
                                         str(self.port), "--rate-limit", "0", "--log-level", "warning", *extra],
                                        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.wait_ready()

    def wait_ready(self, timeout: float = 180.0) -> None:
        import httpx

        deadline = time.time() + timeout
        while time.time() < deadline:
            if self.process.poll() is not None:
                raise AssertionError(f"qlearn serve exited with {self.process.returncode}: {self.process.stdout.read()}")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{self.url}/healthz", timeout=1.0).status_code == 200:
                    return
            time.sleep(0.2)
        self.kill()
        raise AssertionError("qlearn serve did not answer /healthz in time")

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(timeout=30)

    def terminate(self) -> int:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            return self.process.wait(timeout=60)
        return self.process.returncode
