"""Ctrl-C in the first moments of `qlearn train` (issue 14, item 7): while the command imports,
parses and builds its config, before the run takes Ctrl-C over, a press gave a KeyboardInterrupt
traceback, a silent exit, or was swallowed by JAX's callbacks (the run went on, printing an
"Exception ignored" traceback). From the entry point on, every moment must end in one sentence
that matches what is on disk, or in the finished command."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from qlearn.interrupts import NOTHING_WRITTEN
from qlearn.runs.storage import CHECKPOINT

ROOT = Path(__file__).resolve().parents[2]


def start_train(out: Path) -> subprocess.Popen:
    """`qlearn train` through its entry point, after printing "entry" once `import qlearn` is done.

    Waiting for that line keeps the press after the entry point: before it, Python's start-up and
    the package's own import are not the command's (they run in any process that imports qlearn).
    `qlearn.cli` and `qlearn.interrupts` (which `main()` needs to take Ctrl-C over) are imported
    before the line too: a console script has imported `main` before it can call it, and a press
    while the child was still importing them, on a loaded machine, was the same Python start-up.
    """
    args = ["qlearn", "train", "Taxi-v4", "--seeds", "1", "--episodes", "100", "--eval-episodes", "10",
            "--out", str(out)]
    script = (f"import sys, qlearn, qlearn.interrupts\nfrom qlearn.cli import main\nsys.argv = {args!r}\n"
              "print('entry', flush=True)\nmain()\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT / "src"), os.environ.get("PYTHONPATH")]))}
    return subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, cwd=out.parent)


def saved(out: Path) -> bool:
    return (out / CHECKPOINT).is_file() or (out / "run.json").is_file()


@pytest.mark.parametrize("delay", [0.05, 0.3, 1.0])
def test_ctrl_c_at_any_early_moment_is_one_honest_sentence(tmp_path, delay):
    out = tmp_path / "run"
    child = start_train(out)
    assert child.stdout.readline().strip() == "entry"
    time.sleep(delay)
    child.send_signal(signal.SIGINT)
    stdout, stderr = child.communicate(timeout=120)
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    if child.returncode == 0:  # the press came after the run was saved: the command finished
        assert "Saved to" in stdout and (out / "run.json").is_file()
        return
    assert child.returncode == 130, (child.returncode, stderr)
    sentences = [line for line in stderr.splitlines() if line.strip()]
    if NOTHING_WRITTEN.strip() in stderr or "nothing was saved" in stderr:
        assert not saved(out) and not (out.exists() and any(out.iterdir())), stderr
    else:  # the run had taken Ctrl-C over and finished a chunk
        assert "every finished chunk is saved" in stderr and (out / CHECKPOINT).is_file(), stderr
    assert len(sentences) <= 3, stderr  # a note per press at most, then the one sentence


def test_the_quiet_exit_ends_once_files_may_be_written():
    """Library code that writes hands Ctrl-C back to Python; without the CLI it changes nothing."""
    from qlearn import interrupts

    before = signal.getsignal(signal.SIGINT)
    try:
        interrupts.files_may_be_written()
        assert signal.getsignal(signal.SIGINT) is before  # not the CLI: left alone
        interrupts.exit_quietly_until_writing()
        assert interrupts.quiet_until_writing()
        with interrupts.CtrlC(exiting=True):
            assert not interrupts.quiet_until_writing()
        # After a run (which may have written), presses no longer claim that nothing was written.
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        interrupts.exit_quietly_until_writing()
        interrupts.files_may_be_written()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, before)
