"""Real `qlearn serve` processes: SIGKILL under load loses nothing acknowledged, two servers on one
PostgreSQL keep exact counts, SIGTERM drains and exits cleanly."""

from __future__ import annotations

import threading
import time

import httpx
import numpy as np
import pytest

from serve_helpers import Server, make_key, new_postgres_database

pytestmark = pytest.mark.slow


def load(urls, key, experiment, threads, per_thread, stop_after=None, prefix="w"):
    """Threads deciding then rewarding, round-robin over `urls`; returns what was acknowledged (2xx).

    Returns (decisions {id: arm_index}, rewards {id: value}, failures); a connection refused after
    a kill ends a thread."""
    decided, rewarded, failures = {}, {}, []
    lock = threading.Lock()

    def worker(index):
        rng = np.random.default_rng(index)
        clients = [httpx.Client(base_url=u, headers={"Authorization": f"Bearer {key}"}, timeout=30) for u in urls]
        try:
            for i in range(per_thread):
                client = clients[(index + i) % len(clients)]
                decision_id = f"{prefix}{index}-{i}"
                try:
                    answer = client.post(f"/v1/experiments/{experiment}/decisions", json={"decision_id": decision_id})
                    if answer.status_code != 200:
                        failures.append(answer.text)
                        continue
                    with lock:
                        decided[decision_id] = answer.json()["arm_index"]
                    value = int(rng.random() < 0.3)
                    answer = client.post(f"/v1/decisions/{decision_id}/reward", json={"value": value})
                    if answer.status_code == 200:
                        with lock:
                            rewarded[decision_id] = value
                    else:
                        failures.append(answer.text)
                except httpx.HTTPError:
                    if stop_after is None:
                        failures.append("connection")
                    return
        finally:
            for client in clients:
                client.close()

    workers = [threading.Thread(target=worker, args=(i,)) for i in range(threads)]
    for w in workers:
        w.start()
    if stop_after is not None:
        stop_after()
    for w in workers:
        w.join(timeout=120)
    return decided, rewarded, failures


def database_state(url, experiment):
    from qlearn.serve.database import Database

    db = Database(url)
    try:
        with db.transaction(write=False):
            (eid, learned), = db.query("SELECT id, learned FROM experiments WHERE name = ?", (experiment,))
            decisions = dict(db.query("SELECT decision_id, arm FROM decisions WHERE experiment_id = ?", (eid,)))
            rewards = {d: (v, s) for d, v, s in db.query(
                "SELECT decision_id, value, learn_seq FROM rewards WHERE experiment_id = ?", (eid,))}
            totals = [n for _, n in db.query("SELECT arm, decisions FROM arm_totals WHERE experiment_id = ? "
                                             "ORDER BY arm", (eid,))]
    finally:
        db.close()
    return learned, decisions, rewards, totals


def learned_per_arm(decisions, rewards, arms=3):
    counts, sums = np.zeros(arms), np.zeros(arms)
    for decision_id, (value, seq) in rewards.items():
        if seq is not None:
            counts[decisions[decision_id]] += 1
            sums[decisions[decision_id]] += value
    return counts.tolist(), sums.tolist()


def create(url, admin, name, **settings):
    answer = httpx.post(f"{url}/v1/experiments", headers={"Authorization": f"Bearer {admin}"}, timeout=120,
                        json={"name": name, "arms": ["a", "b", "c"], "strategy": "thompson", **settings})
    assert answer.status_code == 201, answer.text


def shown(url, key, name):
    return httpx.get(f"{url}/v1/experiments/{name}", headers={"Authorization": f"Bearer {key}"}, timeout=60).json()


@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_sigkill_under_load_loses_nothing_acknowledged(kind, tmp_path, request):
    url = str(tmp_path / "kill.sqlite") if kind == "sqlite" else \
        new_postgres_database(request.getfixturevalue("postgres_cluster"))
    admin = make_key(url, "admin")
    server = Server(url)
    try:
        create(server.url, admin, "k")

        def kill_midway():
            time.sleep(2.0)
            server.kill()

        decided, rewarded, failures = load([server.url], admin, "k", threads=8, per_thread=400, stop_after=kill_midway)
        assert not failures, failures[:3]
        assert len(decided) > 20, "the load never got going before the kill"
        assert len(decided) < 8 * 400, "the server was killed after the load had finished"
    finally:
        server.kill()
    learned, decisions, rewards, totals = database_state(url, "k")
    assert set(decided) <= set(decisions)  # every acknowledged decision is stored, with its arm
    assert all(decisions[d] == arm for d, arm in decided.items())
    assert all(rewards[d][0] == v and rewards[d][1] is not None for d, v in rewarded.items())
    assert sum(totals) == len(decisions)
    assert learned == sum(seq is not None for _, seq in rewards.values())
    restarted = Server(url)  # the learned state is rebuilt from the database
    try:
        state = shown(restarted.url, admin, "k")["learned_state"]
    finally:
        assert restarted.terminate() == 0
    assert state["rewards"] == learned
    counts, sums = learned_per_arm(decisions, rewards)
    assert state["per_arm"] == {"counts": counts, "sums": sums}


def test_two_servers_on_one_postgresql_keep_exact_counts(postgres_cluster):
    url = new_postgres_database(postgres_cluster)
    admin = make_key(url, "admin")
    servers = [Server(url), Server(url)]
    try:
        create(servers[0].url, admin, "shared")
        decided, rewarded, failures = load([s.url for s in servers], admin, "shared", threads=8, per_thread=30)
        assert not failures, failures[:3]
        assert len(decided) == len(rewarded) == 240
        # the same decisions again, through the other server: the same answers, nothing counted twice
        again, _, failures = load([servers[1].url, servers[0].url], admin, "shared", threads=8, per_thread=30)
        assert not failures and again == decided
        learned, decisions, rewards, totals = database_state(url, "shared")
        assert decisions == decided and {d: v for d, (v, _) in rewards.items()} == rewarded
        assert sum(totals) == 240 and learned == 240
        assert sorted(seq for _, seq in rewards.values()) == list(range(1, 241))  # no gap, no repeat
        counts, sums = learned_per_arm(decisions, rewards)
        for server in servers:  # each process's learned state is the database's
            state = shown(server.url, admin, "shared")["learned_state"]
            assert state["rewards"] == 240 and state["per_arm"] == {"counts": counts, "sums": sums}
    finally:
        for server in servers:
            server.kill()


def test_sigterm_drains_and_exits_cleanly(tmp_path):
    url = str(tmp_path / "term.sqlite")
    admin = make_key(url, "admin")
    server = Server(url)
    create(server.url, admin, "t")
    results = []

    def stop():
        time.sleep(1.0)
        results.append(server.terminate())

    decided, rewarded, failures = load([server.url], admin, "t", threads=4, per_thread=200, stop_after=stop)
    assert results == [0]
    assert not [f for f in failures if f != "connection"]
    _, decisions, rewards, _ = database_state(url, "t")
    assert set(decided) <= set(decisions) and set(rewarded) <= set(rewards)
