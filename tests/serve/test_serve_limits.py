"""Bad input, size and resources: strict types, numbers within what float32 and the strategies
hold, decision ids the reward URL carries, the arm limit, and connections that never finish a
request closed in time."""

from __future__ import annotations

import socket
import time

import pytest

from serve_helpers import Server, make_key
from test_api import error_of


def test_strict_types_and_numbers_within_float32_and_the_strategy(api):
    create = "/v1/experiments"
    base = {"arms": ["a", "b"], "strategy": "ucb1"}
    cases = [({"name": "y", **base, "burn_in": "5"}, "burn_in"),
             ({"name": "y", **base, "burn_in": True}, "burn_in"),
             ({"name": "y", **base, "burn_in": 10**12}, "burn_in"),
             ({"name": "y", **base, "reward_wait_seconds": "60"}, "reward_wait_seconds"),
             ({"name": "y", **base, "reward_wait_seconds": 1e12}, "366 days"),
             ({"name": "y", "arms": ["a", 1], "strategy": "ucb1"}, "arms"),
             ({"name": "y", **base, "reward_kind": "number", "reward_range": [-1e39, 1e39]}, "within +-1e+09"),
             ({"name": "y", **base, "reward_kind": "number", "reward_range": ["0", 1]}, "reward_range"),
             ({"name": "y", **base, "min_weight": False}, "min_weight"),
             ({"name": "y", "arms": [f"arm-{i}" for i in range(1001)], "strategy": "ucb1"}, "the limit is 1,000"),
             ({"name": "y", **base, "features": [f"f{i}" for i in range(65)]}, "the limit is 64")]
    for body, phrase in cases:
        assert phrase in error_of(api.post(create, json=body), 422), body
    api.experiment("ctx", strategy="linucb", features=["age", "mobile"])
    decide = "/v1/experiments/ctx/decisions"
    for context, phrase in [({"age": 1e300, "mobile": 0}, "within +-1e+06"), ({"age": -2e6, "mobile": 0}, "within"),
                            ({"age": "1", "mobile": 0}, "age"), ({"age": True, "mobile": 0}, "age")]:
        assert phrase in error_of(api.post(decide, "writer", json={"context": context}), 422), context
    answer = api.post(decide, "writer", json={"context": {"age": 1e6, "mobile": -1e6}, "decision_id": "edge"})
    assert answer.status_code == 200  # the limit itself is allowed
    for value in ("1", True, [1]):
        error_of(api.post("/v1/decisions/edge/reward", "writer", json={"value": value}), 422)
    assert api.post("/v1/decisions/edge/reward", "writer", json={"value": 1}).json()["learned"]


def test_decision_ids_are_what_the_reward_url_carries(api):
    api.experiment()
    decide = "/v1/experiments/ads/decisions"
    for bad in ("v/42", "", "..", ".hidden", "a b", "é", "x" * 201, "a?b", "a#b", "a%2Fb"):
        error_of(api.post(decide, "writer", json={"decision_id": bad}), 422)
    for good in ("v-42", "A.b_c~d", "x" * 200, "7"):
        assert api.post(decide, "writer", json={"decision_id": good}).status_code == 200
        assert api.post(f"/v1/decisions/{good}/reward", "writer", json={"value": 1}).status_code == 200


def test_idle_and_slowloris_connections_are_closed_and_others_served(tmp_path):
    db = str(tmp_path / "serve.sqlite")
    make_key(db, "admin")
    server = Server(db, extra=("--head-timeout", "1"))
    try:
        idle = socket.create_connection(("127.0.0.1", server.port))
        slow = socket.create_connection(("127.0.0.1", server.port))
        slow.sendall(b"GET /healthz HTTP/1.1\r\n")
        started = time.monotonic()
        for connection in (idle, slow):
            connection.settimeout(10)
            assert connection.recv(100) == b""  # closed by the server
        assert time.monotonic() - started < 5
        import httpx

        assert httpx.get(f"{server.url}/healthz", timeout=5).status_code == 200
        slow_ok = socket.create_connection(("127.0.0.1", server.port))
        slow_ok.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")  # a whole head in time: answered
        slow_ok.settimeout(10)
        assert slow_ok.recv(100).startswith(b"HTTP/1.1 200")
        for connection in (idle, slow, slow_ok):
            connection.close()
    finally:
        server.terminate()


def rss_bytes(pid: int) -> int:
    """The resident memory of process `pid` (Linux's /proc)."""
    with open(f"/proc/{pid}/status") as status:
        return next(int(line.split()[1]) * 1024 for line in status if line.startswith("VmRSS:"))


@pytest.mark.slow
def test_random_unknown_keys_leave_nothing_behind(tmp_path):
    """Each request with an unknown key used to leave about 280 bytes for good (2.2 MB per 8,000):
    unknown keys are never cached now. `benchmarks/serve_load.py --unknown-keys 50000` is the full
    measurement (the issue's target: under 5 MB for 50,000)."""
    import concurrent.futures
    import secrets

    import httpx

    db = str(tmp_path / "serve.sqlite")
    make_key(db, "admin")
    server = Server(db)

    def refused(count: int) -> set[int]:
        with httpx.Client(base_url=server.url, timeout=30) as client:
            return {client.post("/v1/experiments/x/decisions", json={},
                                headers={"Authorization": f"Bearer qlk_{secrets.token_hex(16)}"}).status_code
                    for _ in range(count)}

    try:
        with concurrent.futures.ThreadPoolExecutor(8) as pool:
            assert set().union(*pool.map(refused, [125] * 8)) == {401}  # warm: pools and caches filled
            before = rss_bytes(server.process.pid)
            assert set().union(*pool.map(refused, [1000] * 8)) == {401}
            after = rss_bytes(server.process.pid)
    finally:
        server.terminate()
    print(f"8,000 unknown keys: RSS {before / 2**20:.1f} -> {after / 2**20:.1f} MiB")
    assert after - before < 2**20, (before, after)
