"""One connection to the service's database, SQLite or PostgreSQL, behind one small interface.

Statements are written once with `?` placeholders; PostgreSQL's driver gets `%s`. Every write
runs in `transaction()`: on SQLite a `BEGIN IMMEDIATE` (the one writer lock, taken up front, so
two processes never deadlock upgrading a read lock), on PostgreSQL psycopg's transaction. A
request is answered only after its transaction commits, so a 2xx answer is on disk:

- SQLite runs in WAL mode with `synchronous=FULL`: every commit fsyncs the write-ahead log, so
  an acknowledged write survives a power cut, not only a killed process. The cost is one fsync
  per commit, which the service shares among every request of a batch (group commit).
- PostgreSQL commits with its defaults (`synchronous_commit=on`, the WAL flushed at commit).

A connection belongs to the thread that opened it (the service's one database thread).

`is_outage(error)` tells a database that cannot be used now (PostgreSQL gone or restarting, an
SQLite file read-only, the disk full, the lock held too long) from a bad statement: the service
answers the first with 503 and reconnects, and `storage_sentence` turns it into one sentence for
the CLI.
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
from pathlib import Path

from qlearn.errors import QlearnError

DEFAULT_SQLITE = "qlearn-serve.sqlite"
CONNECT_TIMEOUT = 3  # seconds; a reconnecting server retries rather than waits long on one try
# PostgreSQL's column types of the tables `insert_rows` fills (its arrays are cast to them).
COLUMN_TYPES = {
    "decisions": {"decision_id": "text", "experiment_id": "bigint", "time": "double precision", "arm": "integer",
                  "propensity": "double precision", "served": "text", "context": "text"},
    "rewards": {"decision_id": "text", "source": "text", "experiment_id": "bigint", "value": "double precision",
                "time": "double precision", "learn_seq": "bigint"},
}
# SQLite's operational errors that mean "not now" rather than "wrong statement".
SQLITE_OUTAGES = ("readonly", "read-only", "disk", "locked", "unable to open", "full", "i/o")


def parse_url(url: str | None) -> tuple[str, str]:
    """(dialect, target): ("sqlite", file path) or ("postgresql", the libpq URL)."""
    url = (url or DEFAULT_SQLITE).strip()
    if url.startswith(("postgresql://", "postgres://")):
        return "postgresql", url
    if url.startswith("sqlite:///"):
        return "sqlite", url[len("sqlite:///"):] or DEFAULT_SQLITE
    if "://" in url:
        raise QlearnError(f"--db {url!r} is neither an SQLite file nor a postgresql:// URL; "
                          f"give e.g. sqlite:///serve.sqlite or postgresql://user@host/dbname.")
    return "sqlite", url


class Database:
    """A connection with `execute`, `executemany`, `insert_rows`, `where_in`, `query`, `transaction`
    and `row_lock`."""

    def __init__(self, url: str | None = None):
        self.dialect, self.target = parse_url(url)
        self.url = url or DEFAULT_SQLITE
        self._depth = 0
        if self.dialect == "sqlite":
            self.connection = self._open_sqlite(self.target)
        else:
            self.connection = self._open_postgresql(self.target)

    @staticmethod
    def _open_sqlite(path: str):
        folder = Path(path).expanduser().resolve().parent
        if not folder.is_dir():
            raise QlearnError(f"the folder of the SQLite database {path!r} does not exist; create it or pick another.")
        # isolation_level=None: no implicit transactions; `transaction` says BEGIN IMMEDIATE itself.
        connection = sqlite3.connect(path, isolation_level=None, check_same_thread=False, timeout=30.0)
        connection.execute("PRAGMA journal_mode=WAL")
        connection.execute("PRAGMA synchronous=FULL")
        connection.execute("PRAGMA busy_timeout=30000")
        return connection

    @staticmethod
    def _open_postgresql(url: str):
        try:
            import psycopg
        except ImportError:
            raise QlearnError("PostgreSQL needs the psycopg driver; install it with pip install 'qlearn[serve]'.") \
                from None
        try:
            return psycopg.connect(url, autocommit=False, connect_timeout=CONNECT_TIMEOUT)
        except psycopg.OperationalError as error:
            raise QlearnError(f"cannot connect to PostgreSQL at {_redact(url)}: {first_line(error)}.") from None

    def _sql(self, statement: str) -> str:
        return statement.replace("?", "%s") if self.dialect == "postgresql" else statement

    def execute(self, statement: str, params=()):
        return self.connection.execute(self._sql(statement), tuple(params))

    def executemany(self, statement: str, rows) -> None:
        rows = list(rows)
        if not rows:
            return
        if self.dialect == "postgresql":
            with self.connection.cursor() as cursor:
                cursor.executemany(self._sql(statement), rows)
        else:
            self.connection.executemany(statement, rows)

    def insert_rows(self, table: str, columns: tuple[str, ...], rows, suffix: str = "") -> None:
        """INSERT `rows` (tuples in `columns` order) into `table`, then `suffix` (an ON CONFLICT
        clause). PostgreSQL gets one statement over one array per column (`unnest`): executemany
        cost its server one execution per row (under wrk's load, 156 us of its CPU per request
        against 93 with `unnest`)."""
        rows = list(rows)
        if not rows:
            return
        names = ", ".join(columns)
        if self.dialect == "sqlite":
            self.connection.executemany(f"INSERT INTO {table} ({names}) VALUES ({placeholders(len(columns))}) {suffix}",
                                        rows)
            return
        arrays = ", ".join(f"%s::{COLUMN_TYPES[table][column]}[]" for column in columns)
        self.connection.execute(f"INSERT INTO {table} ({names}) SELECT * FROM unnest({arrays}) {suffix}",
                                [list(values) for values in zip(*rows)])

    def where_in(self, column: str, values) -> tuple[str, tuple]:
        """(condition, params) for `column` in `values`: `IN (?, ...)` on SQLite; `= ANY(?)` with
        one array on PostgreSQL, one statement text for any count, so its prepared plan is reused."""
        values = list(values)
        if self.dialect == "postgresql":
            return f"{column} = ANY(?)", (values,)
        return f"{column} IN ({placeholders(len(values))})", tuple(values)

    def query(self, statement: str, params=()) -> list[tuple]:
        return list(self.execute(statement, params).fetchall())

    def has_table(self, name: str) -> bool:
        if self.dialect == "sqlite":
            return bool(self.query("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?", (name,)))
        return bool(self.query("SELECT 1 FROM information_schema.tables WHERE table_name = ?", (name,)))

    @contextlib.contextmanager
    def transaction(self, write: bool = True, lock_schema: bool = False):
        """One atomic unit of work: committed on success, rolled back on any error. `write=False`
        (a read) takes no writer lock on SQLite."""
        if self._depth:  # nested: part of the outer transaction
            self._depth += 1
            try:
                yield self
            finally:
                self._depth -= 1
            return
        self._depth = 1
        try:
            if self.dialect == "sqlite":
                self.connection.execute("BEGIN IMMEDIATE" if write else "BEGIN")
            elif lock_schema:  # one migrating server at a time, across machines
                self.connection.execute("SELECT pg_advisory_xact_lock(7240512)")
            yield self
            self.connection.commit() if self.dialect == "postgresql" else self.connection.execute("COMMIT")
        except BaseException:
            try:
                self.connection.rollback()
            except Exception:  # the connection itself failed; the error that got us here matters more
                pass
            raise
        finally:
            self._depth = 0

    def row_lock(self) -> str:
        """The clause that ends a SELECT of `id`-keyed rows to hold them until the transaction
        ends: `ORDER BY id FOR UPDATE` on PostgreSQL (id order, so two servers never deadlock);
        nothing on SQLite, whose `BEGIN IMMEDIATE` already holds the whole database."""
        return " ORDER BY id FOR UPDATE" if self.dialect == "postgresql" else ""

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.connection.close()


def first_line(error: BaseException) -> str:
    """An error's first line without its trailing full stop, or its type's name when it says nothing."""
    text = str(error).strip()
    return text.splitlines()[0].rstrip(".") if text else type(error).__name__


def is_outage(error: BaseException) -> bool:
    """Whether `error` says the database cannot be used now (unreachable, restarting, read-only,
    full, locked), as opposed to a bug in a statement."""
    if isinstance(error, QlearnError) and str(error).startswith("cannot connect to PostgreSQL"):
        return True
    if isinstance(error, sqlite3.OperationalError):
        text = str(error).lower()
        return any(word in text for word in SQLITE_OUTAGES)
    module = type(error).__module__ or ""
    if module.startswith("psycopg"):
        import psycopg

        return isinstance(error, (psycopg.OperationalError, psycopg.InterfaceError)) or \
            type(error).__name__ in ("ReadOnlySqlTransaction", "AdminShutdown", "CannotConnectNow")
    return False


def storage_sentence(error: BaseException, url: str | None) -> str:
    """One sentence for a database error met outside the server (the CLI's key commands)."""
    where = _redact(url or DEFAULT_SQLITE)
    if isinstance(error, QlearnError):
        return str(error)
    return (f"the database {where} cannot be used now ({first_line(error)}); check that it is running, "
            f"reachable and writable, with free disk space, then retry.")


def placeholders(count: int) -> str:
    """"?,?,?" for an IN list of `count` values."""
    return ",".join("?" * count)


def _redact(url: str) -> str:
    """The URL without its password, for error messages."""
    if "@" in url and "://" in url:
        scheme, rest = url.split("://", 1)
        credentials, host = rest.rsplit("@", 1)
        return f"{scheme}://{credentials.split(':', 1)[0]}@{host}"
    return url


def sqlite_files(path: str) -> list[str]:
    """The database file and its WAL companions (for tests and tidy-ups)."""
    return [p for p in (path, path + "-wal", path + "-shm") if os.path.exists(p)]
