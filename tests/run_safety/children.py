"""Child processes for the run-safety tests (run as `python children.py COMMAND ...`).

    hold FOLDER                         open FOLDER for writing, print "holding", wait for stdin to close
    job FOLDER COMPILE SAVE [overwrite] a fake training: a "compile" of COMPILE seconds, then chunks
                                        of 0.05 s, each checkpointed; on Ctrl-C a save of SAVE
                                        seconds, then the message, exit status 130
"""

from __future__ import annotations

import importlib.util
import json
import sys
import time
import types
from pathlib import Path

# The modules under test need nothing from `qlearn/__init__` (which starts JAX, seconds per child):
# give them the package without running it.
_spec = importlib.util.find_spec("qlearn")
_package = types.ModuleType("qlearn")
_package.__path__ = list(_spec.submodule_search_locations)
sys.modules["qlearn"] = _package

from qlearn.interrupts import CtrlC, settle_interrupted  # noqa: E402
from qlearn.runs.folder import open_for_writing  # noqa: E402
from qlearn.runs.storage import CHECKPOINT, atomic_write  # noqa: E402


def hold(folder: Path) -> None:
    with open_for_writing(folder, "Fake-v0"):
        print("holding", flush=True)
        sys.stdin.read()


def save(folder: Path, chunks_done: int) -> None:
    """A checkpoint of `chunks_done` chunks, then run.json (as the run code saves)."""
    atomic_write(folder / CHECKPOINT, lambda f: f.write(b"chunks %d" % chunks_done), mode="wb")
    record = {"kind": "qlearn-run", "status": "running", "config": {"env": "Fake-v0"},
              "env_steps": 100 * chunks_done, "chunks": [{"chunk": i} for i in range(chunks_done)]}
    atomic_write(folder / "run.json", lambda f: json.dump(record, f))


def job(folder: Path, compile_seconds: float, save_seconds: float, overwrite: bool) -> int:
    with open_for_writing(folder, "Fake-v0", overwrite=overwrite) as write, CtrlC(exiting=True) as ctrl_c:
        done = 0  # chunks finished in memory
        try:
            print("compiling", flush=True)
            time.sleep(compile_seconds)
            while True:
                time.sleep(0.05)
                done += 1
                save(write.path, done)
                print(f"chunk {done}", flush=True)
                ctrl_c.stop_if_requested()
        except KeyboardInterrupt:
            with ctrl_c.saving():
                time.sleep(save_seconds)
                if done:
                    save(write.path, done)
            message = settle_interrupted(write)
    print(message, file=sys.stderr, flush=True)
    return 130


if __name__ == "__main__":
    command, folder = sys.argv[1], Path(sys.argv[2])
    if command == "hold":
        hold(folder)
    else:
        sys.exit(job(folder, float(sys.argv[3]), float(sys.argv[4]), "overwrite" in sys.argv[5:]))
