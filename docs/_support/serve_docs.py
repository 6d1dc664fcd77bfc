"""A real `qlearn serve` for the serve how-to, started and stopped by the docs build.

The page's blocks talk to it as a reader would. `start()` creates an admin and a writer key with
the function `qlearn serve keys create` calls (`qlearn.serve.key_store.create_key`, in this
process: no second Python for each key), starts `qlearn serve` on a free
127.0.0.1 port with an SQLite file in the build's scratch folder, waits for `/healthz`, and puts
the address and the keys in $URL, $ADMIN and $WRITER, so that the page's curl lines and its Python
read them from the environment. The build's hook calls `stop_all()` at its end (and on a failed
build), so no server outlives it; should the build itself be killed (a test's timeout sends
SIGKILL, which runs no hook), Linux sends each server SIGTERM as its parent dies
(`PR_SET_PDEATHSIG`).
"""

from __future__ import annotations

import atexit
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

READY_TIMEOUT_S = 180.0
_servers: list["Server"] = []


# Runs the command after asking Linux for SIGTERM when the build's process dies (1: PR_SET_PDEATHSIG,
# kept across exec); where there is no prctl (macOS) the hook's stop_all is the only stop. A small
# launcher rather than Popen's preexec_fn, which is unsafe in a process with threads (JAX's).
LAUNCHER = """import ctypes, os, signal, sys
try:
    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)
except (OSError, AttributeError):
    pass
os.execvp(sys.argv[1], sys.argv[1:])
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def create_key(db: str, role: str, experiment: str | None = None) -> str:
    """A new API key of `role` in the database `db`, as `qlearn serve keys create` makes it."""
    from qlearn.serve import key_store
    from qlearn.serve.database import Database
    from qlearn.serve.schema import migrate

    database = Database(db)
    try:
        migrate(database)
        with database.transaction():
            return key_store.create_key(database, None, role, experiment)["key"]
    finally:
        database.close()


class Server:
    """One `qlearn serve --db DB --port PORT` process on 127.0.0.1."""

    def __init__(self, db: str, port: int | None = None):
        self.db, self.port = db, port or _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        # No rate limit: the page's client sends thousands of requests as fast as it can.
        self.command = ["qlearn", "serve", "--db", db, "--port", str(self.port), "--rate-limit", "0",
                        "--log-level", "warning"]
        self.log = Path(f"serve-{self.port}.log")
        with open(self.log, "w") as log:
            self.process = subprocess.Popen([sys.executable, "-c", LAUNCHER, *self.command], stdout=log,
                                            stderr=subprocess.STDOUT)
        _servers.append(self)
        self._wait_ready()

    def _wait_ready(self) -> None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"qlearn serve exited with {self.process.returncode}: {self.log.read_text()}")
            try:
                with urllib.request.urlopen(f"{self.url}/healthz", timeout=1.0) as answer:
                    if answer.status == 200:
                        return
            except OSError:
                time.sleep(0.2)
        self.kill()
        raise RuntimeError(f"qlearn serve did not answer {self.url}/healthz within {READY_TIMEOUT_S:.0f} s")

    def kill(self) -> None:
        """SIGKILL: the process ends at once, with no chance to finish anything."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(timeout=30)

    def stop(self) -> None:
        """SIGTERM: in-flight requests are answered, then the process exits."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.kill()


def start(db: str = "serve.sqlite") -> Server:
    """Keys in $ADMIN and $WRITER, a running server at $URL; the server."""
    os.environ["ADMIN"] = create_key(db, "admin")
    os.environ["WRITER"] = create_key(db, "writer")
    server = Server(db)
    os.environ["URL"] = server.url
    return server


def restart(server: Server) -> Server:
    """A new process on the same database and port (after `server` was killed or stopped)."""
    return Server(server.db, server.port)


def stop_all() -> None:
    """Stop every server this build started (the build's end)."""
    while _servers:
        _servers.pop().stop()


atexit.register(stop_all)  # a build that ends without its hooks (an exception, Ctrl-C) stops them too


if __name__ == "__main__":  # a manual check: python docs/_support/serve_docs.py
    s = start(sys.argv[1] if len(sys.argv) > 1 else "serve.sqlite")
    print(s.url, os.environ["ADMIN"])
    stop_all()
