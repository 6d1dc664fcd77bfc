"""A throwaway PostgreSQL cluster in a temporary folder (for tests, benchmarks and rehearsals).

`initdb` and `pg_ctl` run as the `postgres` user when this process is root (the server refuses
to run as root). The cluster listens on 127.0.0.1 only and is stopped and deleted on exit.
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import socket
import subprocess
import tempfile
import uuid

from qlearn.errors import QlearnError


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def tool(name: str) -> str | None:
    """The newest installed PostgreSQL tool `name` (Debian keeps them out of PATH), or None."""
    found = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return found[-1] if found else shutil.which(name)


def _as_postgres(command: list[str]) -> list[str]:
    return ["runuser", "-u", "postgres", "--", *command] if os.geteuid() == 0 else command


class Cluster:
    """A throwaway cluster that tests can stop, start and restart (database outages)."""

    def __init__(self, folder: str, port: int, pg_ctl: str):
        self.folder, self.port, self.pg_ctl = folder, port, pg_ctl
        self.data = os.path.join(folder, "data")
        self.url = f"postgresql://postgres@127.0.0.1:{port}"

    def _ctl(self, *args: str, check: bool = True) -> None:
        subprocess.run(_as_postgres([self.pg_ctl, "-D", self.data, *args]), check=check, capture_output=True,
                       timeout=120)

    def start(self) -> None:
        options = f"-p {self.port} -k {self.folder} -c listen_addresses=127.0.0.1 -c max_connections=50"
        self._ctl("-o", options, "-l", os.path.join(self.folder, "log"), "-w", "start")

    def stop(self, mode: str = "fast") -> None:
        self._ctl("-m", mode, "-w", "stop", check=False)

    def restart(self) -> None:
        """As `pg_ctl restart -m fast`, in two steps: pg_ctl's own restart would give the new server
        its output pipe (no log file), and a captured run would then never end."""
        self.stop("fast")
        self.start()


@contextlib.contextmanager
def cluster():
    """Yields a fresh `Cluster`, started; stopped and deleted on exit."""
    initdb, pg_ctl = tool("initdb"), tool("pg_ctl")
    if initdb is None or pg_ctl is None:
        raise QlearnError("PostgreSQL's initdb and pg_ctl are not installed (Debian: apt-get install postgresql).")
    folder = tempfile.mkdtemp(prefix="qlearn-pg-")
    if os.geteuid() == 0:
        shutil.chown(folder, "postgres")
    made = Cluster(folder, free_port(), pg_ctl)
    try:
        subprocess.run(_as_postgres([initdb, "-D", made.data, "-A", "trust", "-U", "postgres", "-E", "UTF8",
                                     "--no-sync"]), check=True, capture_output=True, timeout=120)
        made.start()
        yield made
    finally:
        made.stop("immediate")
        shutil.rmtree(folder, ignore_errors=True)


@contextlib.contextmanager
def temporary_cluster():
    """Yields the base URL (postgresql://postgres@127.0.0.1:PORT) of a fresh cluster."""
    with cluster() as made:
        yield made.url


def new_database(base: str) -> str:
    """A new empty database in the cluster at `base`; its URL."""
    import psycopg

    name = "q" + uuid.uuid4().hex[:12]
    with psycopg.connect(f"{base}/postgres", autocommit=True) as connection:
        connection.execute(f"CREATE DATABASE {name}")
    return f"{base}/{name}"
