"""The service's management work, each a function `(db, service, ...)` run in one transaction on
the database thread: experiments (create, list, show, pause, resume, stop) and the log (keys are
`key_store`'s)."""

from __future__ import annotations

import csv
import io
import json
import time

import numpy as np

from qlearn.serve import stats
from qlearn.serve.experiments import ExperimentConfig
from qlearn.serve.keys import Refused

TRANSITIONS = {"pause": ("active", "paused"), "resume": ("paused", "active"), "stop": (None, "stopped")}


def ping(db, service) -> bool:
    """The health check: one round trip to the database."""
    db.query("SELECT 1")
    return True


# -- experiments ----------------------------------------------------------------------------------
def create_experiment(db, service, config: ExperimentConfig) -> dict:
    if db.query("SELECT 1 FROM experiments WHERE name = ?", (config.name,)):
        raise Refused(409, f"an experiment named {config.name!r} exists already; pick another name.")
    (experiment_id,), = db.query("INSERT INTO experiments (name, config, status, created) VALUES (?, ?, ?, ?) "
                                 "RETURNING id", (config.name, config.to_json(), "active", time.time()))
    db.executemany("INSERT INTO arm_totals (experiment_id, arm) VALUES (?, ?)",
                   [(experiment_id, a) for a in range(config.n_arms)])
    if service is not None:  # its programs compile on the warming thread: nothing waits for them here
        service._refresh(ids=[experiment_id])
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


def experiment_numbers(db, service, name: str) -> dict:
    """What GET /v1/experiments/{name} shows, before its statistics: settings, status, per-arm totals
    and the learned state's counts. Cheap (a few indexed queries), so it runs on the database
    thread; `describe` computes the statistics from it elsewhere."""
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
    learner = runtime.learner
    return {"config": config, "status": runtime.status, "totals": (decisions, intended, n, total, squares),
            "rewards_not_learned": int(stored), "serving": learner.policy(),
            "learned_state": {"rewards": learner.learned, "per_arm": learner.arm_counts()},
            "report": json.loads(report) if report else None}


def describe(numbers: dict) -> dict:
    """Settings, status and per-arm statistics (means, intervals, probability of being best, the
    sample-ratio check) from `experiment_numbers`; pure, for a worker thread."""
    config = numbers["config"]
    decisions, intended, n, total, squares = numbers["totals"]
    table = stats.arm_table(config, decisions, intended, n, total, squares)
    return {"name": config.name, "status": numbers["status"], "config": config.public(), **table,
            "decisions": int(decisions.sum()), "rewards_learned": int(n.sum()),
            "rewards_not_learned": numbers["rewards_not_learned"], "serving": numbers["serving"],
            "learned_state": numbers["learned_state"], "report": numbers["report"]}


def stop_report(numbers: dict) -> dict:
    """The report a stopped experiment keeps: its best arm and that arm's probability of being best."""
    shown = describe(numbers)
    return {"best_arm": shown["best_arm"], "probability_best": shown["best_probability"], "stopped": time.time()}


def change_status(db, service, name: str, action: str, report: dict | None = None) -> dict:
    """Pause, resume or stop (with the `stop_report` computed beforehand)."""
    runtime = _runtime(db, service, name)
    before, after = TRANSITIONS[action]
    if runtime.status == "stopped" or (before is not None and runtime.status != before):
        raise Refused(409, f"experiment {name!r} is {runtime.status}; it cannot {action} from there.")
    db.execute("UPDATE experiments SET status = ?, report = ? WHERE id = ?",
               (after, json.dumps(report) if report else None, runtime.id))
    runtime.status = after
    return {"name": name, "status": after, **({"report": report} if report else {})}


# -- the timeline (the dashboard's charts) ---------------------------------------------------------
TIMELINE_POINTS = 40  # time buckets between the experiment's creation and now
TAIL = 20  # the decision log's most recent rows the dashboard shows


def timeline_numbers(db, service, name: str, points: int = TIMELINE_POINTS, tail: int = TAIL) -> dict:
    """Per time bucket and arm: decisions, learned rewards and their sum (aggregated by the
    database, so the answer's size is points x arms whatever the log's length), and the log's tail."""
    runtime = _runtime(db, service, name)
    (created,), = db.query("SELECT created FROM experiments WHERE id = ?", (runtime.id,))
    end = max(time.time(), created + 1e-3)
    width = (end - created) / points
    # Bucket index: truncation of a non-negative number (PostgreSQL's CAST rounds, so it floors).
    index = "FLOOR((d.time - ?) / ?)" if db.dialect == "postgresql" else "CAST((d.time - ?) / ? AS INTEGER)"
    rows = db.query(f"SELECT {index} AS b, d.arm, COUNT(*), COUNT(r.value), COALESCE(SUM(r.value), 0) "
                    f"FROM decisions d LEFT JOIN rewards r ON r.decision_id = d.decision_id "
                    f"AND r.learn_seq IS NOT NULL WHERE d.experiment_id = ? GROUP BY b, d.arm",
                    (created, width, runtime.id))
    recent = db.query(
        "SELECT d.decision_id, d.time, d.arm, d.propensity, d.served, COALESCE(c.value, f.value) FROM decisions d "
        "LEFT JOIN rewards c ON c.decision_id = d.decision_id AND c.source = 'client' "
        "LEFT JOIN rewards f ON f.decision_id = d.decision_id AND f.source = 'default' "
        "WHERE d.experiment_id = ? ORDER BY d.time DESC, d.decision_id DESC LIMIT ?", (runtime.id, tail))
    return {"config": runtime.config, "start": created, "width": width, "points": points, "rows": rows,
            "tail": recent}


def timeline(numbers: dict) -> dict:
    """Served shares per time bucket and cumulative means per arm at each bucket's end, from
    `timeline_numbers`; pure, for a worker thread. A share or mean with nothing behind it is None."""
    config, points = numbers["config"], numbers["points"]
    decisions, rewards, sums = (np.zeros((points, config.n_arms)) for _ in range(3))
    for b, arm, count, rewarded, total in numbers["rows"]:
        b = min(max(int(b), 0), points - 1)
        decisions[b, arm] += count
        rewards[b, arm] += rewarded
        sums[b, arm] += total
    served = decisions.sum(1, keepdims=True)
    shares = np.divide(decisions, served, out=np.full_like(decisions, np.nan), where=served > 0)
    seen, total = rewards.cumsum(0), sums.cumsum(0)
    means = np.divide(total, seen, out=np.full_like(total, np.nan), where=seen > 0)
    ends = numbers["start"] + numbers["width"] * np.arange(1, points + 1)

    def column(matrix, a):
        return [None if np.isnan(v) else float(v) for v in matrix[:, a]]

    return {"name": config.name, "arms": list(config.arms), "time": ends.tolist(),
            "decisions": decisions.sum(1).astype(int).tolist(),
            "served_share": {arm: column(shares, a) for a, arm in enumerate(config.arms)},
            "cumulative_mean": {arm: column(means, a) for a, arm in enumerate(config.arms)},
            "tail": [{"decision_id": d, "time": t, "arm": config.arms[a], "propensity": p, "served_by": s, "reward": r}
                     for d, t, a, p, s, r in numbers["tail"]]}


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
