"""The service's management work, each a function `(db, service, ...)` run in one transaction on
the database thread: keys, experiments (create, list, show, pause, resume, stop) and the log."""

from __future__ import annotations

import csv
import io
import json
import time

import numpy as np

from qlearn.serve import stats
from qlearn.serve.experiments import ExperimentConfig
from qlearn.serve.keys import KeyInfo, Refused, check_role, key_hash, new_key
from qlearn.serve.learner import settle_heap

TRANSITIONS = {"pause": ("active", "paused"), "resume": ("paused", "active"), "stop": (None, "stopped")}


# -- keys -----------------------------------------------------------------------------------------
def find_key(db, service, hashed: str) -> KeyInfo | None:
    rows = db.query("SELECT role, experiment, rate_limit FROM api_keys WHERE hash = ?", (hashed,))
    return KeyInfo(*rows[0]) if rows else None


def create_key(db, service, role: str, experiment: str | None = None, rate_limit: float | None = None) -> dict:
    """A new key (shown once: only its hash is stored)."""
    check_role(role)
    key = new_key()
    db.execute("INSERT INTO api_keys (hash, role, experiment, created, rate_limit) VALUES (?, ?, ?, ?, ?)",
               (key_hash(key), role, experiment, time.time(), rate_limit))
    return {"key": key, "role": role, "experiment": experiment, "rate_limit": rate_limit}


# -- experiments ----------------------------------------------------------------------------------
def create_experiment(db, service, config: ExperimentConfig) -> dict:
    if db.query("SELECT 1 FROM experiments WHERE name = ?", (config.name,)):
        raise Refused(409, f"an experiment named {config.name!r} exists already; pick another name.")
    (experiment_id,), = db.query("INSERT INTO experiments (name, config, status, created) VALUES (?, ?, ?, ?) "
                                 "RETURNING id", (config.name, config.to_json(), "active", time.time()))
    db.executemany("INSERT INTO arm_totals (experiment_id, arm) VALUES (?, ?)",
                   [(experiment_id, a) for a in range(config.n_arms)])
    if service is not None:  # compile its programs now, so the first decision does not wait for them
        service._refresh(ids=[experiment_id])[0].learner.warm()
        settle_heap()
    return {"name": config.name, "status": "active", "config": config.public()}


def _runtime(db, service, name: str):
    runtimes = service._refresh(names=[name])
    if not runtimes:
        raise Refused(404, f"there is no experiment named {name!r}.")
    return runtimes[0]


def list_experiments(db, service, only: str | None = None) -> list[dict]:
    rows = db.query("SELECT name, status, config FROM experiments ORDER BY id")
    return [{"name": name, "status": status, "strategy": json.loads(config)["strategy"],
             "arms": json.loads(config)["arms"], "mode": json.loads(config)["mode"]}
            for name, status, config in rows if only is None or name == only]


def show_experiment(db, service, name: str) -> dict:
    """Settings, status and per-arm statistics, beside what the learned state holds."""
    runtime = _runtime(db, service, name)
    config, arms = runtime.config, runtime.config.n_arms
    decisions, intended = np.zeros(arms), np.zeros(arms)
    for arm, count, share in db.query("SELECT arm, decisions, intended FROM arm_totals WHERE experiment_id = ?",
                                      (runtime.id,)):
        decisions[arm], intended[arm] = count, share
    n, total, squares = np.zeros(arms), np.zeros(arms), np.zeros(arms)
    for arm, count, value_sum, square_sum in db.query(
            "SELECT d.arm, COUNT(*), SUM(r.value), SUM(r.value * r.value) FROM rewards r "
            "JOIN decisions d ON d.decision_id = r.decision_id WHERE r.experiment_id = ? AND r.learn_seq IS NOT NULL "
            "GROUP BY d.arm", (runtime.id,)):
        n[arm], total[arm], squares[arm] = count, value_sum, square_sum
    (stored,), = db.query("SELECT COUNT(*) FROM rewards WHERE experiment_id = ? AND learn_seq IS NULL", (runtime.id,))
    (report,), = db.query("SELECT report FROM experiments WHERE id = ?", (runtime.id,))
    table = stats.arm_table(config, decisions, intended, n, total, squares)
    learner = runtime.learner
    return {"name": name, "status": runtime.status, "config": config.public(), **table,
            "decisions": int(decisions.sum()), "rewards_learned": int(n.sum()), "rewards_not_learned": int(stored),
            "serving": learner.policy(),
            "learned_state": {"rewards": learner.learned, "per_arm": learner.arm_counts()},
            "report": json.loads(report) if report else None}


def change_status(db, service, name: str, action: str) -> dict:
    runtime = _runtime(db, service, name)
    before, after = TRANSITIONS[action]
    if runtime.status == "stopped" or (before is not None and runtime.status != before):
        raise Refused(409, f"experiment {name!r} is {runtime.status}; it cannot {action} from there.")
    report = None
    if action == "stop":
        shown = show_experiment(db, service, name)
        report = {"best_arm": shown["best_arm"], "probability_best": shown["best_probability"],
                  "stopped": time.time()}
    db.execute("UPDATE experiments SET status = ?, report = ? WHERE id = ?",
               (after, json.dumps(report) if report else None, runtime.id))
    runtime.status = after
    return {"name": name, "status": after, **({"report": report} if report else {})}


# -- the log --------------------------------------------------------------------------------------
def log_rows(db, service, name: str, rewarded_only: bool = False) -> tuple[list[str], list[list]]:
    """(columns, rows) of every decision: decision_id, time, arm (index), propensity, reward and one
    column per context feature. `reward` is the client's value, else the default learned, else empty."""
    runtime = _runtime(db, service, name)
    features = list(runtime.config.features)
    rows = db.query(
        "SELECT d.decision_id, d.time, d.arm, d.propensity, c.value, f.value, d.context FROM decisions d "
        "LEFT JOIN rewards c ON c.decision_id = d.decision_id AND c.source = 'client' "
        "LEFT JOIN rewards f ON f.decision_id = d.decision_id AND f.source = 'default' "
        "WHERE d.experiment_id = ? ORDER BY d.time, d.decision_id", (runtime.id,))
    out = []
    for decision_id, when, arm, propensity, client, default, context in rows:
        reward = client if client is not None else default
        if rewarded_only and reward is None:
            continue
        values = json.loads(context) if context else [None] * len(features)
        out.append([decision_id, when, arm, propensity, reward, *values])
    return ["decision_id", "time", "arm", "propensity", "reward", *features], out


def to_csv(columns: list[str], rows: list[list]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow(["" if v is None else (repr(v) if isinstance(v, float) else v) for v in row])
    return buffer.getvalue()


def to_parquet(columns: list[str], rows: list[list]) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({c: [row[i] for row in rows] for i, c in enumerate(columns)})
    buffer = io.BytesIO()
    pq.write_table(table, buffer)
    return buffer.getvalue()
