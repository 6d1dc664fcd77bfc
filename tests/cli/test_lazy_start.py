"""Help, `--version`, `qlearn runs` and bad input found before work starts import no JAX, Flax,
Optax, matplotlib or pandas, and help not even numpy, scipy, Gymnasium, FastAPI or torch: each runs
in a fresh interpreter, which then lists its modules. The commands are read off the CLI itself, so
a new command's help is covered too."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import typer

from qlearn.cli import app
from qlearn.cli.lazy import LazyCommand

HEAVY = ("jax", "flax", "optax", "matplotlib", "pandas")
# Help is held to more: not even numpy, scipy, Gymnasium, FastAPI or torch (issue 18).
HELP_HEAVY = (*HEAVY, "numpy", "scipy", "gymnasium", "fastapi", "torch")
ROOT = Path(__file__).resolve().parents[2]


def modules_after(args: list[str], tmp_path: Path) -> tuple[subprocess.CompletedProcess, set[str]]:
    """Run `qlearn ARGS` in a fresh interpreter; (the process, the modules it had imported at exit)."""
    listing = tmp_path / "modules.json"
    script = (f"import atexit, json, sys\n"
              f"atexit.register(lambda: open({str(listing)!r}, 'w').write(json.dumps(sorted(sys.modules))))\n"
              f"sys.argv = ['qlearn', *{args!r}]\n"
              f"from qlearn.cli import main\n"
              f"main()\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT / "src"), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          env=env)
    return done, set(json.loads(listing.read_text()))


def heavy(modules: set[str], names: tuple[str, ...] = HEAVY) -> list[str]:
    return [name for name in names if name in modules]


def command_paths(group, prefix=()) -> list[tuple[tuple[str, ...], bool]]:
    """(path, is lazy) of every command and sub-command of the app, groups included."""
    paths = []
    for name, command in group.commands.items():
        path = (*prefix, name)
        paths.append((path, isinstance(command, LazyCommand)))
        if hasattr(command, "commands"):
            paths += command_paths(command, path)
    return paths


COMMANDS = command_paths(typer.main.get_command(app))


def test_every_command_is_covered():
    names = {" ".join(path) for path, _ in COMMANDS}
    assert {"train", "tune", "runs", "bandit simulate", "bandit abtest plan", "bandit offline", "compare"} <= names


@pytest.mark.parametrize("args", [["--help"], ["--version"], ["runs"], ["runs", "--json"]], ids=" ".join)
def test_top_level_help_version_and_runs(args, tmp_path):
    done, modules = modules_after(args, tmp_path)
    assert done.returncode == 0, done.stderr
    assert heavy(modules, HELP_HEAVY if "--help" in args else HEAVY) == []


@pytest.mark.parametrize("path", [p for p, lazy in COMMANDS if not lazy], ids=" ".join)
def test_command_help(path, tmp_path):
    done, modules = modules_after([*path, "--help"], tmp_path)
    assert done.returncode == 0, done.stderr
    assert "Usage" in done.stdout and heavy(modules, HELP_HEAVY) == []


@pytest.mark.parametrize("path", [p for p, lazy in COMMANDS if lazy], ids=" ".join)
def test_train_and_tune_help(path, tmp_path):
    done, modules = modules_after([*path, "--help"], tmp_path)
    assert done.returncode == 0, done.stderr
    assert heavy(modules, HELP_HEAVY) == []


def test_eval_of_a_missing_folder(tmp_path):
    done, modules = modules_after(["eval", str(tmp_path / "missing")], tmp_path)
    assert done.returncode == 2 and "is not a folder" in done.stderr
    assert heavy(modules) == []


BAD_TRAIN = {
    "unknown algo": (["train", "Taxi-v4", "--algo", "dqnn"], "Unknown algo 'dqnn'"),
    "alpha above 1": (["train", "Taxi-v4", "--alpha", "1.5"], "alpha must be between 0 and 1"),
    "alpha not a number": (["train", "Taxi-v4", "--alpha", "0.1,fast"], "is not a number"),
    "no seeds": (["train", "Taxi-v4", "--seeds", "0"], "seeds must be a whole number >= 1"),
    "unknown env id": (["train", "Taxy-v3", "--episodes", "10"], "did you mean 'Taxi-v3'"),
    "tune unknown algo": (["tune", "Taxi-v4", "--grid", "alpha=0.1", "--algo", "nope"], "Unknown algo 'nope'"),
}


@pytest.mark.parametrize("args, words", BAD_TRAIN.values(), ids=BAD_TRAIN)
def test_bad_train_input_is_refused_before_any_work(args, words, tmp_path):
    """Until the config classes import no JAX, they are all the refusal may import: no run
    folder, no evaluation, no env built, nothing plotted or tabulated."""
    done, modules = modules_after(args, tmp_path)
    assert done.returncode == 2 and words in done.stderr and "Traceback" not in done.stderr
    assert not {"qlearn.runs.contents", "qlearn.evaluation", "qlearn.host", "qlearn.mdp", "qlearn.tune", "pandas",
                "matplotlib"} & modules
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("args, words", BAD_TRAIN.values(), ids=BAD_TRAIN)
def test_bad_train_input_imports_no_jax(args, words, tmp_path):
    done, modules = modules_after(args, tmp_path)
    assert done.returncode == 2
    assert heavy(modules) == []


def cli_reference_markdown() -> str:
    """The page `docs/reference/cli.md` renders (`docs/_support/cli_reference.py`)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("cli_reference", ROOT / "docs" / "_support" / "cli_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.markdown()


@pytest.mark.parametrize("name", ["train", "tune"])
def test_the_cli_reference_lists_the_real_options_of_the_lazy_commands(name):
    # The issue: the reference walked the lazy stand-ins, and showed train and tune with no options.
    section = cli_reference_markdown().split(f"## `qlearn {name}`\n", 1)[1].split("\n## ", 1)[0]
    for flag in ("--episodes", "--seeds", "--algo", "--json"):
        assert f"* `{flag}" in section, flag


def test_the_root_help_builds_no_lazy_command():
    from click.testing import CliRunner

    group = typer.main.get_command(app)
    done = CliRunner().invoke(group, ["--help"])
    assert done.exit_code == 0 and "train" in done.output
    assert [name for name, command in group.commands.items()
            if isinstance(command, LazyCommand) and "command" in vars(command)] == []


def test_the_package_name_app_is_the_typer_app_whatever_was_imported_first():
    # main: after `import qlearn.cli.app` (the module then had that name), `from qlearn.cli import
    # app` gave the module, so a test that ran after it invoked a module.
    code = ("import qlearn.cli.commands, typer; from qlearn.cli import app; "
            "assert isinstance(app, typer.Typer), type(app)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "src")})
    assert done.returncode == 0, done.stderr
