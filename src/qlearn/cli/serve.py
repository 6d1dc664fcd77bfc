"""`qlearn serve`: run the live decision service, and `qlearn serve keys create` (a Typer app).

    qlearn serve [--db URL] [--host 127.0.0.1] [--port 8000] [--workers N] [--rate-limit R]
    qlearn serve keys create --db URL --role admin|writer|reader [--experiment NAME] [--expires-in 90d] [--json]
    qlearn serve keys list|revoke ID|rotate ID --db URL

Nothing heavy is imported until a command runs (`qlearn --help` stays fast).
"""

from __future__ import annotations

import os
from typing import Optional

import typer

from qlearn.cli.common import JSON_HELP, console, emit_json, friendly
from qlearn.errors import QlearnError

DB_HELP = "SQLite file (default qlearn-serve.sqlite here) or a postgresql://user@host/dbname URL."
# The key commands' shared parameters (Typer reads these defaults afresh for each command).
DB_OPTION = typer.Option(None, help=DB_HELP)
JSON_OPTION = typer.Option(False, "--json", help=JSON_HELP)
KEY_ID = typer.Argument(..., help="The key's public id (qlearn serve keys list).")
serve_app = typer.Typer(add_completion=False, invoke_without_command=True, rich_markup_mode="rich",
                        help="Serve bandit decisions live over HTTP, learning from rewards as they arrive.")
keys_app = typer.Typer(add_completion=False, no_args_is_help=True,
                       help="API keys: create (shown once), list, revoke, rotate.")
serve_app.add_typer(keys_app, name="keys")


@serve_app.callback()
@friendly
def serve(
    ctx: typer.Context,
    db: Optional[str] = typer.Option(None, help=DB_HELP),
    host: str = typer.Option("127.0.0.1", help="Address to listen on (0.0.0.0 for every interface)."),
    port: int = typer.Option(8000, help="TCP port."),
    workers: int = typer.Option(1, help="Server processes; they share the database (PostgreSQL for several hosts)."),
    rate_limit: float = typer.Option(1000.0, help="Requests a second per key and process (0: no limit)."),
    max_body: int = typer.Option(1 << 20, help="Largest request body in bytes (413 above it)."),
    log_level: str = typer.Option("info", help="uvicorn's log level; debug logs one line per request."),
    head_timeout: float = typer.Option(10.0, help="Seconds a connection has to send a request's headers "
                                                  "(idle and slowloris connections are closed after it)."),
):
    """Run the decision service until SIGTERM or Ctrl-C (in-flight requests are answered first)."""
    if ctx.invoked_subcommand is not None:
        return
    if not 1 <= port <= 65535:
        raise QlearnError(f"--port must be 1 to 65535, got {port}.")
    if workers < 1:
        raise QlearnError(f"--workers must be at least 1, got {workers}.")
    import math

    if not math.isfinite(rate_limit) or rate_limit < 0 or max_body < 1:
        raise QlearnError(f"--rate-limit must be a finite number >= 0 (0: no limit), got {rate_limit:g}, and "
                          f"--max-body at least 1, got {max_body}.")
    if not (math.isfinite(head_timeout) and 0 < head_timeout <= 3600):
        raise QlearnError(f"--head-timeout must be above 0 and at most 3600 seconds, got {head_timeout:g}.")
    try:
        import uvicorn
    except ImportError:
        raise QlearnError("qlearn serve needs uvicorn and fastapi; install them with pip install 'qlearn[serve]'.") \
            from None
    from qlearn.serve.database import parse_url

    parse_url(db)  # one sentence for a bad URL before any process starts
    from qlearn.serve.connections import HEAD_TIMEOUT_VARIABLE

    os.environ.update({"QLEARN_SERVE_DB": db or "", "QLEARN_SERVE_RATE_LIMIT": str(rate_limit),
                       "QLEARN_SERVE_MAX_BODY": str(max_body), HEAD_TIMEOUT_VARIABLE: str(head_timeout)})
    os.environ.setdefault("QLEARN_CPU_DEVICES", "1")  # one XLA device: a server runs small programs
    if not db:
        os.environ.pop("QLEARN_SERVE_DB")
    import logging
    import signal
    import sys

    logging.getLogger("qlearn.serve").setLevel(log_level.upper())
    # uvicorn drains on SIGTERM, then raises the signal again to exit; with this handler behind
    # its own, that exit is status 0 (a clean stop), not "killed by SIGTERM".
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    from qlearn.serve.connections import KEEP_ALIVE_TIMEOUT

    # The protocol closes connections that do not finish a request's head in time (slowloris).
    uvicorn.run("qlearn.serve.app:app_from_env", factory=True, host=host, port=port, workers=workers,
                log_level=log_level, access_log=False, timeout_graceful_shutdown=30,
                timeout_keep_alive=KEEP_ALIVE_TIMEOUT, http="qlearn.serve.connections:TimedProtocol")


def _key_work(db: str | None, function, *args):
    """Run one key_store function in a transaction on `db` (migrated first); a storage error is one sentence."""
    import contextlib
    import sqlite3

    from qlearn.serve.database import Database, is_outage, storage_sentence
    from qlearn.serve.schema import migrate

    try:
        database = Database(db)
        with contextlib.closing(database):
            migrate(database)
            with database.transaction():
                return function(database, None, *args)
    except QlearnError:
        raise
    except (sqlite3.Error, OSError) as error:
        raise QlearnError(storage_sentence(error, db)) from None
    except Exception as error:  # psycopg's errors, without importing psycopg for SQLite
        if is_outage(error) or type(error).__module__.startswith("psycopg"):
            raise QlearnError(storage_sentence(error, db)) from None
        raise


def parse_duration(text: str | None) -> float | None:
    """Seconds in "90d", "12h", "30m", "45s" or a bare number of seconds (None stays None)."""
    if text is None:
        return None
    units = {"d": 86400.0, "h": 3600.0, "m": 60.0, "s": 1.0}
    number, unit = (text[:-1], units[text[-1]]) if text and text[-1] in units else (text, 1.0)
    try:
        return float(number) * unit
    except ValueError:
        raise QlearnError(f"--expires-in {text!r} is not a duration; give e.g. 90d, 12h, 30m or 3600.") from None


def _print_key(created: dict, verb: str) -> None:
    scope = f" for experiment {created['experiment']}" if created["experiment"] else ""
    expiry = f", expires {_when(created['expires'])}" if created["expires"] else ""
    console.print(f"{verb} {created['role']} key {created['id']}{scope}{expiry} (shown once, keep it safe):\n"
                  f"{created['key']}", highlight=False)


def _when(seconds: float | None) -> str:
    import time

    return "-" if seconds is None else time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(seconds))


@keys_app.command("create")
@friendly
def create_key(
    db: Optional[str] = DB_OPTION,
    role: str = typer.Option(..., help="admin (experiments and keys), writer (decide and reward) or reader."),
    experiment: Optional[str] = typer.Option(None, help="Bind the key to this one (existing) experiment."),
    rate_limit: Optional[float] = typer.Option(None, help="This key's requests a second (default: the server's)."),
    expires_in: Optional[str] = typer.Option(None, help="The key stops working after this long: 90d, 12h, 30m, 3600."),
    as_json: bool = JSON_OPTION,
):
    """Create an API key; it is printed once and stored only as a hash."""
    from qlearn.serve import key_store

    created = _key_work(db, key_store.create_key, role, experiment, rate_limit, parse_duration(expires_in))
    if as_json:
        return emit_json(created)
    _print_key(created, "created")


@keys_app.command("list")
@friendly
def list_keys(db: Optional[str] = DB_OPTION, revoked: bool = typer.Option(False, "--revoked", help="Show revoked keys too."),
              as_json: bool = JSON_OPTION):
    """List the keys by their public ids (the secrets are never shown again)."""
    from qlearn.serve import key_store

    keys = _key_work(db, key_store.list_keys, None, revoked)
    if as_json:
        return emit_json({"keys": keys})
    from rich.table import Table

    table = Table(title=f"{len(keys)} key{'s' if len(keys) != 1 else ''}", title_justify="left")
    for column in ("id", "role", "experiment", "rate limit", "expires", "revoked"):
        table.add_column(column, no_wrap=column == "id")
    for key in keys:
        table.add_row(key["id"], key["role"], key["experiment"] or "(all)",
                      "server's" if key["rate_limit"] is None else f"{key['rate_limit']:g}/s",
                      _when(key["expires"]), _when(key["revoked"]))
    console.print(table)


@keys_app.command("revoke")
@friendly
def revoke_key(key_id: str = KEY_ID, db: Optional[str] = DB_OPTION, as_json: bool = JSON_OPTION):
    """Revoke a key: every server refuses it within half a second."""
    from qlearn.serve import key_store

    revoked = _key_work(db, key_store.revoke_key, key_id)
    if as_json:
        return emit_json(revoked)
    console.print(f"revoked key {revoked['id']} ({revoked['role']}) at {_when(revoked['revoked'])}.", highlight=False)


@keys_app.command("rotate")
@friendly
def rotate_key(key_id: str = KEY_ID, db: Optional[str] = DB_OPTION, as_json: bool = JSON_OPTION):
    """Replace a key by a new one with the same role, experiment, rate limit and expiry; the old one is revoked."""
    from qlearn.serve import key_store

    created = _key_work(db, key_store.rotate_key, key_id)
    if as_json:
        return emit_json(created)
    _print_key(created, f"revoked {key_id}; created")


def rehearse_command(url: str, arms: str | None, strategies_text: str, horizon: int, runs: int, seed: int,
                     as_json: bool) -> None:
    """The `--against` branch of `qlearn bandit simulate`: run, then print a table or JSON."""
    from rich.table import Table

    from qlearn.bandits.rates import check_rates
    from qlearn.serve.rehearsal import rehearse

    if arms is None:
        raise QlearnError("--against needs --arms with the click rates to simulate, e.g. --arms 0.10,0.12,0.20.")
    key = os.environ.get("QLEARN_SERVE_KEY")
    if not key:
        raise QlearnError("--against needs an admin API key in $QLEARN_SERVE_KEY "
                          "(create one with qlearn serve keys create --role admin).")
    specs = [s.strip() for s in strategies_text.split(",") if s.strip()]
    try:
        numbers = [float(part) for part in arms.split(",") if part.strip()]
    except ValueError:
        raise QlearnError(f"--arms {arms!r} is not a comma-separated list of click rates such as 0.10,0.12.") from None
    rates = check_rates(numbers)
    summary = rehearse(url, key, rates, specs, horizon, runs, seed)
    if as_json:
        return emit_json(summary)
    table = Table(title=f"served at {url} beside in-process ({runs:,} runs) x {horizon:,} impressions",
                  title_justify="left")
    for column in ("strategy", "served regret", "simulated regret (95% CI)", "best-arm share", "impressions/s"):
        table.add_column(column, justify="left" if column == "strategy" else "right")
    for spec, row in summary["strategies"].items():
        low, high = row["simulated_regret_ci"]
        table.add_row(spec, f"{row['served']['regret']:,.1f}", f"{row['simulated_regret']:,.1f} ({low:,.1f}-{high:,.1f})",
                      f"{row['served']['best_arm_share']:.1%}", f"{row['served']['impressions_per_second']:,.0f}")
    console.print(table)
