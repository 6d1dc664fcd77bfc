"""The service's database schema, versioned and upgraded in place.

`MIGRATIONS[k]` takes a database from version k to k + 1. `migrate` applies the missing ones in
one transaction, under a lock, so that two servers starting at once on one PostgreSQL never both
upgrade, and a server never runs on a schema newer than it knows. `{id}` is the dialect's
auto-numbered primary key.
"""

from __future__ import annotations

from qlearn.errors import QlearnError

MIGRATIONS: list[tuple[str, list[str]]] = [
    ("experiments, decisions, rewards, per-arm totals and API keys", [
        "CREATE TABLE experiments (id {id}, name TEXT NOT NULL UNIQUE, config TEXT NOT NULL, status TEXT NOT NULL, "
        "created DOUBLE PRECISION NOT NULL, learned BIGINT NOT NULL DEFAULT 0, "
        "swept_until DOUBLE PRECISION NOT NULL DEFAULT 0, report TEXT)",
        # intended: the sum over decisions of the probability the policy gave this arm (the sample-ratio check).
        "CREATE TABLE arm_totals (experiment_id BIGINT NOT NULL, arm INTEGER NOT NULL, "
        "decisions BIGINT NOT NULL DEFAULT 0, intended DOUBLE PRECISION NOT NULL DEFAULT 0, "
        "PRIMARY KEY (experiment_id, arm))",
        "CREATE TABLE decisions (decision_id TEXT PRIMARY KEY, experiment_id BIGINT NOT NULL, "
        "time DOUBLE PRECISION NOT NULL, arm INTEGER NOT NULL, propensity DOUBLE PRECISION NOT NULL, "
        "served TEXT NOT NULL, context TEXT)",
        "CREATE INDEX decisions_by_time ON decisions (experiment_id, time)",
        # source: client (reported) or default (given at the end of the wait); learn_seq: the order the
        # learned state took it in (NULL: stored, not learned from).
        "CREATE TABLE rewards (decision_id TEXT NOT NULL, source TEXT NOT NULL, experiment_id BIGINT NOT NULL, "
        "value DOUBLE PRECISION NOT NULL, time DOUBLE PRECISION NOT NULL, learn_seq BIGINT, "
        "PRIMARY KEY (decision_id, source))",
        "CREATE INDEX rewards_by_seq ON rewards (experiment_id, learn_seq)",
        "CREATE TABLE api_keys (hash TEXT PRIMARY KEY, role TEXT NOT NULL, experiment TEXT, "
        "created DOUBLE PRECISION NOT NULL)",
    ]),
    ("a per-key rate limit (requests per second; NULL: the server's default)", [
        "ALTER TABLE api_keys ADD COLUMN rate_limit DOUBLE PRECISION",
    ]),
    ("keys get a public id (the first 16 hex digits of their hash), an optional expiry and a revocation time", [
        "ALTER TABLE api_keys ADD COLUMN id TEXT",
        "ALTER TABLE api_keys ADD COLUMN expires DOUBLE PRECISION",
        "ALTER TABLE api_keys ADD COLUMN revoked DOUBLE PRECISION",
        "UPDATE api_keys SET id = substr(hash, 1, 16)",
        "CREATE UNIQUE INDEX api_keys_by_id ON api_keys (id)",
    ]),
]
VERSION = len(MIGRATIONS)
ID_COLUMN = {"sqlite": "INTEGER PRIMARY KEY", "postgresql": "BIGSERIAL PRIMARY KEY"}


def current_version(db) -> int:
    """The schema version of an open database (0: empty), read inside the caller's transaction."""
    if not db.has_table("schema_version"):
        return 0
    row = db.query("SELECT version FROM schema_version")
    return int(row[0][0]) if row else 0


def migrate(db, target: int = VERSION) -> int:
    """Upgrade `db` in place to version `target`; returns the version it had before."""
    with db.transaction(lock_schema=True):
        found = current_version(db)
        if found > VERSION:
            raise QlearnError(f"the database's schema is version {found}, newer than this qlearn knows ({VERSION}); "
                              f"upgrade qlearn before serving from it.")
        if found == 0:
            db.execute("CREATE TABLE schema_version (version INTEGER NOT NULL)")
            db.execute("INSERT INTO schema_version (version) VALUES (0)")
        for _description, statements in MIGRATIONS[found:target]:
            for statement in statements:
                db.execute(statement.replace("{id}", ID_COLUMN[db.dialect]))
        if target > found:
            db.execute("UPDATE schema_version SET version = ?", (target,))
    return found
