"""`qlearn serve`: run the live decision service, and `qlearn serve keys create` (a Typer app).

    qlearn serve [--db URL] [--host 127.0.0.1] [--port 8000] [--workers N] [--rate-limit R]
    qlearn serve keys create --db URL --role admin|writer|reader [--experiment NAME] [--json]

Nothing heavy is imported until a command runs (`qlearn --help` stays fast).
"""

from __future__ import annotations

import os
from typing import Optional

import typer

from qlearn.cli.common import JSON_HELP, console, emit_json, friendly
from qlearn.errors import QlearnError

DB_HELP = "SQLite file (default qlearn-serve.sqlite here) or a postgresql://user@host/dbname URL."
serve_app = typer.Typer(add_completion=False, invoke_without_command=True, rich_markup_mode="rich",
                        help="Serve bandit decisions live over HTTP, learning from rewards as they arrive.")
keys_app = typer.Typer(add_completion=False, no_args_is_help=True, help="API keys: create one (shown once).")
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
):
    """Run the decision service until SIGTERM or Ctrl-C (in-flight requests are answered first)."""
    if ctx.invoked_subcommand is not None:
        return
    if not 1 <= port <= 65535:
        raise QlearnError(f"--port must be 1 to 65535, got {port}.")
    if workers < 1:
        raise QlearnError(f"--workers must be at least 1, got {workers}.")
    if rate_limit < 0 or max_body < 1:
        raise QlearnError("--rate-limit must be >= 0 and --max-body >= 1.")
    try:
        import uvicorn
    except ImportError:
        raise QlearnError("qlearn serve needs uvicorn and fastapi; install them with pip install 'qlearn[serve]'.") \
            from None
    from qlearn.serve.database import parse_url

    parse_url(db)  # one sentence for a bad URL before any process starts
    os.environ.update({"QLEARN_SERVE_DB": db or "", "QLEARN_SERVE_RATE_LIMIT": str(rate_limit),
                       "QLEARN_SERVE_MAX_BODY": str(max_body)})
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
    uvicorn.run("qlearn.serve.app:app_from_env", factory=True, host=host, port=port, workers=workers,
                log_level=log_level, access_log=False, timeout_graceful_shutdown=30)


@keys_app.command("create")
@friendly
def create_key(
    db: Optional[str] = typer.Option(None, help=DB_HELP),
    role: str = typer.Option(..., help="admin (experiments and keys), writer (decide and reward) or reader."),
    experiment: Optional[str] = typer.Option(None, help="Bind the key to this one experiment."),
    rate_limit: Optional[float] = typer.Option(None, help="This key's requests a second (default: the server's)."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Create an API key; it is printed once and stored only as a hash."""
    from qlearn.serve import operations
    from qlearn.serve.database import Database
    from qlearn.serve.keys import check_role
    from qlearn.serve.schema import migrate

    check_role(role)
    database = Database(db)
    try:
        migrate(database)
        with database.transaction():
            created = operations.create_key(database, None, role, experiment, rate_limit)
    finally:
        database.close()
    if as_json:
        return emit_json(created)
    scope = f" for experiment {experiment}" if experiment else ""
    console.print(f"{role} key{scope} (shown once, keep it safe):\n{created['key']}", highlight=False)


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
