"""The `qlearn` command: a thin Typer layer over the public API.

Every command takes `--json` for a machine-readable summary on stdout. Bad input is one sentence
on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import signal
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np
import typer
from rich.table import Table

from qlearn.cli_common import JSON_HELP, console, emit_json, errors, friendly
from qlearn.cli_deep import PANEL
from qlearn.errors import QlearnError

app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode="rich",
                  help="Q-learning that is fast and honest: compiled multi-seed training, Gymnasium-exact "
                       "environments, the random baseline and the true optimum beside every result.")

QUICKSTART = {"env": "Taxi-v4", "algo": "q-learning", "episodes": 10_000, "seeds": 4,
              "alpha": 0.1, "gamma": 0.9, "epsilon": 0.1}


# -- env arguments -------------------------------------------------------------------------------
def _env_signature(env_id: str) -> inspect.Signature | None:
    """The keyword arguments an env id accepts (native constructor or Gymnasium entry point)."""
    from qlearn.envs import registry

    env_id = registry.ALIASES.get(env_id, env_id)
    if env_id in registry.NATIVE:
        return inspect.signature(registry.NATIVE[env_id].constructor)
    try:
        import gymnasium

        entry = gymnasium.spec(env_id).entry_point
        if isinstance(entry, str):
            module, name = entry.split(":")
            entry = getattr(__import__(module, fromlist=[name]), name)
        return inspect.signature(entry)
    except Exception:  # an unknown id is reported by make() with close matches
        return None


def _parse_value(text: str, default: Any, name: str) -> Any:
    """`text` as the type of the parameter's default (bool, int, float, list of rows, ...)."""
    lowered = text.strip().lower()
    if isinstance(default, bool) or lowered in ("true", "false"):
        if lowered in ("true", "1", "yes", "false", "0", "no"):
            return lowered in ("true", "1", "yes")
        raise QlearnError(f"--env-arg {name}={text} needs true or false.")
    if lowered in ("none", "null"):
        return None
    if isinstance(default, (list, tuple)) or name == "desc":
        return [part.strip() for part in text.split(",")] if "(" not in text else list(ast.literal_eval(text))
    for kind in (int, float):
        if isinstance(default, kind) or default is None:
            try:
                return kind(text)
            except ValueError:
                if isinstance(default, kind):
                    raise QlearnError(f"--env-arg {name}={text} needs a {kind.__name__}.") from None
    return text


def parse_env_args(env_id: str, pairs: list[str]) -> dict[str, Any]:
    """`KEY=VALUE` strings typed from the env's own signature."""
    signature = _env_signature(env_id)
    parameters = dict(signature.parameters) if signature else {}
    parsed = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise QlearnError(f"--env-arg {pair!r} is not KEY=VALUE; e.g. --env-arg is_slippery=false.")
        key, text = pair.split("=", 1)
        key = key.strip()
        if parameters and key not in parameters and key != "max_episode_steps":
            allowed = ", ".join(n for n in parameters if n not in ("self", "render_mode"))
            raise QlearnError(f"{env_id} has no option {key!r}; its options are {allowed}.")
        default = parameters[key].default if key in parameters else None
        parsed[key] = _parse_value(text, None if default is inspect.Parameter.empty else default, key)
    return parsed


# -- shared pieces -------------------------------------------------------------------------------
def _fmt(value, digits: int = 2) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:,.{digits}f}"
    return str(value)


def results_table(summary: dict[str, Any], title: str) -> Table:
    """Random baseline vs trained agent vs optimum, in one table."""
    evaluation = summary["eval"]
    optimum = evaluation.get("optimal") or {}
    random_ = evaluation.get("random") or {}
    table = Table(title=title, title_justify="left")
    for column in ("", "mean return", "success rate", "mean length"):
        table.add_column(column, justify="right" if column else "left")
    kind = "exact" if random_.get("exact") else "simulated"
    table.add_row(f"random policy ({kind})", _fmt(random_.get("mean_return")),
                  _fmt(random_.get("success_rate"), 3), _fmt(random_.get("mean_length"), 1))
    table.add_row(f"trained {summary['algo']} (greedy, {evaluation['episodes']} episodes x "
                  f"{len(evaluation.get('per_seed_mean_return') or [])} seeds)",
                  _fmt(evaluation.get("mean_return")), _fmt(evaluation.get("success_rate"), 3),
                  _fmt(evaluation.get("mean_length"), 1))
    if evaluation.get("exact_mean_return") is not None:
        table.add_row("trained, exact expected return", _fmt(evaluation["exact_mean_return"]), "", "")
    if optimum:
        table.add_row("optimum (value iteration)", _fmt(optimum["mean_return"]),
                      _fmt(optimum.get("success_rate"), 3), _fmt(optimum.get("mean_length"), 1))
        table.add_row("best possible within the time limit", _fmt(optimum["horizon_optimum"]), "", "")
    threshold = evaluation.get("reward_threshold")
    if threshold is not None:
        note = ""
        if optimum and threshold > optimum["horizon_optimum"] + 1e-9:
            note = " (above the true optimum: unreachable)"
        table.add_row(f"Gymnasium reward_threshold{note}", _fmt(float(threshold)), "", "")
    return table


def _progress_printer(config, enabled: bool):
    """A rich progress bar fed by the training loop's on_chunk callback: episodes, or env steps
    under a step budget (with the latest greedy evaluation of deep agents)."""
    if not enabled:
        return None, None
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    by_steps = config.steps is not None
    unit = "steps" if by_steps else "episodes"
    progress = Progress(TextColumn("[bold]training"), BarColumn(), TextColumn("{task.completed:,}/{task.total:,} " + unit),
                        TextColumn("{task.fields[note]}"), TimeElapsedColumn(), console=errors, transient=True)
    task = progress.add_task("train", total=config.steps if by_steps else config.episodes, note="")

    def update(result):
        last = result.chunk_log[-1]
        note = f"eps {last['epsilon']:.3f}" if "epsilon" in last else ""
        if "max_abs_dq" in last:
            note += f" |dQ| {last['max_abs_dq']:.3g}"
        if result.eval_log:
            returns = result.eval_log[-1]["mean_return"]
            note += f" greedy return {min(returns):.1f}..{max(returns):.1f}"
        done = int(np.min(np.asarray(result.lanes.agent.step))) if by_steps else int(last["episodes_done_min"])
        progress.update(task, completed=done, note=note)
    return progress, update


def run_training(config, out: Optional[Path], overwrite: bool, eval_episodes: int, as_json: bool,
                 resume: Optional[Path] = None, prefix: Optional[str] = None,
                 track: Optional[str] = None) -> dict[str, Any]:
    """Train (or resume), checkpointing into the run folder, evaluate, save; the summary dict."""
    from qlearn import runs
    from qlearn.training import prepare, train

    from qlearn.trackers import check as check_tracker

    started = time.perf_counter()
    check_tracker(track)
    env, points, agents = prepare(config)
    lanes, chunk_log = None, None
    if resume is not None:
        record = runs.read_record(resume)
        if record.get("status") == "finished":
            raise QlearnError(f"{resume} has already finished; train a new run instead of --resume.")
        if getattr(env, "is_host", False):
            raise QlearnError(f"{resume} trained on {config.env} through Gymnasium, whose env state qlearn cannot "
                              "checkpoint; only runs on native envs resume. Train it again.")
        if not (Path(resume) / "checkpoint.npz").is_file():
            raise QlearnError(f"{resume} has no checkpoint.npz to resume from; start the run again.")
        lanes = runs.load_checkpoint(resume, config, env, agents)
        chunk_log = record.get("chunks", [])
        run_dir = Path(resume)
    else:
        run_dir = runs.prepare_run_dir(out or runs.default_run_dir(config, prefix=prefix), overwrite)
    progress, update = _progress_printer(config, not as_json)
    checkpointer = runs.Checkpointer(run_dir, progress=update)
    holder = {}
    from qlearn.trackers import make_tracker

    tracker = make_tracker(track, run_dir, config.to_dict())

    def on_chunk(result):
        holder["result"] = result
        if holder.get("interrupted"):
            raise KeyboardInterrupt
        stop = checkpointer(result)
        return bool(tracker(result)) or stop if tracker is not None else stop

    def on_ctrl_c(signum, frame):
        # A KeyboardInterrupt raised at a random point can be swallowed (JAX's GC callbacks ignore
        # it), so the first Ctrl-C only asks to stop after the running chunk; a second one stops now.
        if holder.get("interrupted"):
            raise KeyboardInterrupt
        holder["interrupted"] = True

    try:  # Ctrl-C at any point, evaluation included, keeps every finished chunk
        previous = signal.signal(signal.SIGINT, on_ctrl_c)
        try:
            if progress:
                progress.start()
            result = train(config, env=env, resume=lanes, chunk_log=chunk_log, on_chunk=on_chunk)
        finally:
            signal.signal(signal.SIGINT, previous)
            if progress:
                progress.stop()
        if holder.get("interrupted"):
            raise KeyboardInterrupt
        summary = _summary(config, points, result, run_dir, eval_episodes, started)
        runs.save_result(result, run_dir, summary)
    except KeyboardInterrupt:
        if "result" in holder:
            runs.save_checkpoint(holder["result"], run_dir)
        errors.print(f"Interrupted; every finished chunk is saved. Carry on with: qlearn train {config.env} "
                     f"--resume {run_dir}")
        raise typer.Exit(130) from None
    if tracker is not None:
        tracker.log_summary(summary, step=int(result.episodes_done.min()))
        tracker.close()
    return summary


def _summary(config, points, result, run_dir: Path, eval_episodes: int, started: float) -> dict[str, Any]:
    """Evaluate a finished training and gather the summary `--json` prints and summary.json holds."""
    from qlearn import runs

    evaluation = runs.evaluate_run(result, episodes=eval_episodes, seed=config.seed + 1)
    optimum = evaluation["optimal"]
    return {
        "env": config.env, "algo": config.algo, "seeds": config.seeds, "episodes": config.episodes,
        "grid_points": len(points), "env_steps": result.env_steps,
        "compile_seconds": result.compile_seconds, "train_seconds": result.train_seconds,
        "steps_per_second": result.env_steps / max(result.train_seconds, 1e-9),
        "wall_seconds": time.perf_counter() - started, "stopped_early": result.stopped_early,
        "run_dir": str(run_dir), "eval": evaluation, **_deep_summary(config, result),
        "optimal": None if optimum is None else {name: optimum[name] for name in
                                                 ("mean_return", "mean_length", "horizon_optimum")},
        "random": evaluation["random"],
    }


def _deep_summary(config, result) -> dict[str, Any]:
    """A deep run's extras: its budget and preset, and what the evaluations during training found."""
    if not config.is_deep:
        return {}
    best = result.best_return
    return {
        "steps": config.steps, "preset": config.preset,
        "best_eval_return": None if best is None else best.astype(float).tolist(),
        "solved_step": None if result.solved_step is None else result.solved_step.astype(int).tolist(),
        "solved_seconds": None if result.solved_seconds is None else
        [None if np.isnan(x) else float(x) for x in result.solved_seconds],
    }


# -- commands ------------------------------------------------------------------------------------


@app.command()
@friendly
def quickstart(
    out: Optional[Path] = typer.Option(None, help="Run folder to write (default: a new folder under runs/)."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Train Q-learning on Taxi for 4 seeds and show it beside the random policy and the optimum."""
    from qlearn.training import TrainConfig

    config = TrainConfig(**QUICKSTART, eval_episodes=1000)
    if not as_json:
        console.print("[bold]qlearn quickstart[/]: Q-learning on Taxi-v4 (alpha 0.1, gamma 0.9, epsilon 0.1), "
                      "10,000 episodes x 4 seeds, compiled as one program.")
    summary = run_training(config, out, False, 1000, as_json, prefix="quickstart")
    if as_json:
        return emit_json(summary)
    console.print(results_table(summary, "Taxi-v4: random vs trained vs optimum"))
    _print_timing(summary)
    console.print(f"Saved to [bold]{summary['run_dir']}[/]\n\nTry next:\n"
                  f"  qlearn watch {summary['run_dir']}          play the learned policy\n"
                  f"  qlearn train Taxi-v4 --algo sarsa --seeds 8   another rule, more seeds\n"
                  f"  qlearn train FrozenLake-v1 --episodes 20000 --gamma 0.99\n"
                  f"  qlearn optimal FrozenLake8x8-v1          the true optimum by value iteration\n"
                  f"  qlearn train CartPole-v1 --algo dqn      a DQN, 4 seeds at once, until solved")


def _print_timing(summary: dict[str, Any]) -> None:
    console.print(f"{summary['env_steps']:,} env steps in {summary['train_seconds']:.2f} s "
                  f"({summary['steps_per_second']:,.0f} steps/s) after {summary['compile_seconds']:.2f} s compiling; "
                  f"{summary['wall_seconds']:.1f} s in all.")


def _hyper_list(text: Optional[str], name: str, kind=float):
    """A number, or a comma-separated list of numbers (a grid), from an option string."""
    if text is None:
        return None
    try:
        values = [kind(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise QlearnError(f"--{name} {text!r} is not a number or a comma-separated list of numbers.") from None
    if not values:
        raise QlearnError(f"--{name} is empty; give a number such as 0.1.")
    return values[0] if len(values) == 1 else values


@app.command("train")
@friendly
def train_command(
    env: str = typer.Argument(..., help="Environment id, e.g. Taxi-v4, FrozenLake-v1, CliffWalking-v1, CartPole-v1."),
    algo: str = typer.Option("q-learning", help="q-learning, sarsa, expected-sarsa, double-q, random, "
                                                "q-network or dqn."),
    episodes: Optional[int] = typer.Option(None, help="Episodes each seed trains for (default 10000; deep "
                                                      "agents: until --steps)."),
    seeds: int = typer.Option(4, help="Independent seeds, trained side by side."),
    seed: int = typer.Option(0, help="Root random seed."),
    alpha: str = typer.Option("0.1", help="Learning rate in [0, 1]; a comma list trains a grid."),
    gamma: Optional[str] = typer.Option(None, help="Discount in [0, 1]; a comma list trains a grid (default 0.9; "
                                                   "dqn 0.99)."),
    epsilon: Optional[str] = typer.Option(None, help="Exploration rate in [0, 1] (the start value with "
                                                     "--epsilon-decay) (default 0.1; dqn 1.0 falling linearly)."),
    epsilon_decay: Optional[str] = typer.Option(None, help="Multiply epsilon by this once per episode (e.g. 0.999)."),
    epsilon_min: Optional[float] = typer.Option(None, help="Floor for a decaying epsilon (default 0; dqn 0.05)."),
    exploration: str = typer.Option("epsilon-greedy", help="epsilon-greedy, boltzmann or greedy."),
    temperature: float = typer.Option(1.0, help="Boltzmann temperature."),
    initial_q: float = typer.Option(0.0, help="Initial Q-value (0 as in the book; higher is optimistic)."),
    tie_break: str = typer.Option("random", help="Break ties between equal Q-values at 'random' or take the 'first'."),
    env_arg: list[str] = typer.Option([], "--env-arg", help="The env's own option as KEY=VALUE (repeatable), "
                                                          "e.g. is_slippery=false, map_name=8x8, max_episode_steps=100."),
    target_return: Optional[float] = typer.Option(None, help="Stop once every seed's last-100-episode mean return reaches this."),
    eval_episodes: int = typer.Option(1000, help="Greedy evaluation episodes per seed after training."),
    out: Optional[Path] = typer.Option(None, help="Run folder (default: a new folder under runs/)."),
    overwrite: bool = typer.Option(False, help="Replace the run in an existing --out folder."),
    resume: Optional[Path] = typer.Option(None, help="Carry on an interrupted run folder from its last checkpoint."),
    track: Optional[str] = typer.Option(None, help="Log chunks and the summary to 'tensorboard' or 'mlflow' "
                                                   "(pip install 'qlearn[track]')."),
    discretize: Optional[str] = typer.Option(None, help="Bin each Box observation dimension (e.g. 6,6,12,12) so "
                                                        "a Q-table fits.", rich_help_panel="Environment wrappers"),
    discrete_actions: Optional[int] = typer.Option(None, help="Evenly spaced levels of a continuous action "
                                                              "(e.g. 5 for Pendulum).", rich_help_panel="Environment wrappers"),
    preset: Optional[str] = typer.Option(None, help="book-ch6, book-ch6-replay, cartpole, mountaincar, acrobot "
                                                    "(default for dqn: the env's tuned preset).", rich_help_panel=PANEL),
    steps: Optional[int] = typer.Option(None, help="Env steps each seed trains for.", rich_help_panel=PANEL),
    hidden: Optional[str] = typer.Option(None, help="Hidden layer sizes, e.g. 64,64.", rich_help_panel=PANEL),
    learning_rate: Optional[float] = typer.Option(None, help="Optimiser step size (> 0).", rich_help_panel=PANEL),
    double: Optional[bool] = typer.Option(None, "--double/--no-double", help="Double DQN targets.", rich_help_panel=PANEL),
    dueling: Optional[bool] = typer.Option(None, "--dueling/--no-dueling", help="Dueling head.", rich_help_panel=PANEL),
    per: Optional[bool] = typer.Option(None, "--per/--no-per", help="Prioritized replay.", rich_help_panel=PANEL),
    replay: Optional[bool] = typer.Option(None, "--replay/--no-replay", help="Experience replay (off: learn from "
                                                                           "each transition once).", rich_help_panel=PANEL),
    n_step: Optional[int] = typer.Option(None, help="n-step returns.", rich_help_panel=PANEL),
    target_update: Optional[int] = typer.Option(None, help="Env steps between target network updates (0: none).",
                                                rich_help_panel=PANEL),
    tau: Optional[float] = typer.Option(None, help="Target update weight (1: copy; < 1: Polyak).", rich_help_panel=PANEL),
    batch_size: Optional[int] = typer.Option(None, help="Transitions per gradient step.", rich_help_panel=PANEL),
    buffer_size: Optional[int] = typer.Option(None, help="Replay buffer capacity.", rich_help_panel=PANEL),
    learning_starts: Optional[int] = typer.Option(None, help="Env steps before learning.", rich_help_panel=PANEL),
    train_frequency: Optional[int] = typer.Option(None, help="Env steps between rounds of gradient steps.",
                                                  rich_help_panel=PANEL),
    gradient_steps: Optional[int] = typer.Option(None, help="Gradient steps per round.", rich_help_panel=PANEL),
    num_envs: Optional[int] = typer.Option(None, help="Parallel envs per seed.", rich_help_panel=PANEL),
    loss: Optional[str] = typer.Option(None, help="huber or mse.", rich_help_panel=PANEL),
    max_grad_norm: Optional[float] = typer.Option(None, help="Clip gradients to this global norm.", rich_help_panel=PANEL),
    exploration_fraction: Optional[float] = typer.Option(None, help="Share of --steps over which epsilon falls.",
                                                         rich_help_panel=PANEL),
    eval_every: Optional[int] = typer.Option(None, help="Env steps between greedy evaluations during training "
                                                        "(best checkpoint, stop when solved).", rich_help_panel=PANEL),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Train an agent on many seeds at once, then evaluate it beside the random policy and the optimum."""
    from qlearn.agents import DEEP_ALGOS
    from qlearn.cli_deep import TABULAR_DEFAULTS, deep_config, parse_bins, parse_hidden
    from qlearn.training import TrainConfig

    if resume is not None:
        from qlearn import runs

        config = TrainConfig.from_dict(runs.read_record(resume)["config"])
        from qlearn.envs.registry import ALIASES

        if ALIASES.get(env, env) != ALIASES.get(config.env, config.env):
            raise QlearnError(f"--resume {resume} is a run of {config.env}, not {env}.")
    else:
        wrappers = []
        if discretize is not None:
            wrappers.append({"kind": "discretize", "bins": parse_bins(discretize)})
        if discrete_actions is not None:
            wrappers.append({"kind": "discrete_actions", "n": discrete_actions})
        config = TrainConfig(
            env=env, env_kwargs=parse_env_args(env, env_arg), wrappers=wrappers, algo=algo, seeds=seeds,
            seed=seed, alpha=_hyper_list(alpha, "alpha"), epsilon_decay=_hyper_list(epsilon_decay, "epsilon-decay"),
            exploration=exploration, temperature=temperature, initial_q=initial_q,
            tie_break=tie_break, eval_episodes=eval_episodes, target_return=target_return)
        train_options = {"episodes": episodes, "gamma": _hyper_list(gamma, "gamma"), "steps": steps,
                         "epsilon": _hyper_list(epsilon, "epsilon"), "epsilon_min": epsilon_min,
                         "eval_every": eval_every}
        dqn_options = {"hidden": parse_hidden(hidden), "learning_rate": learning_rate, "double": double,
                       "dueling": dueling, "prioritized": per, "replay": replay, "n_step": n_step,
                       "target_update": target_update, "tau": tau, "batch_size": batch_size,
                       "buffer_size": buffer_size, "learning_starts": learning_starts,
                       "train_frequency": train_frequency, "gradient_steps": gradient_steps, "num_envs": num_envs,
                       "loss": loss, "max_grad_norm": max_grad_norm, "exploration_fraction": exploration_fraction}
        if algo in DEEP_ALGOS:
            config = deep_config(config, algo, dqn_options, train_options, preset)
        else:
            deep_flags = [{"prioritized": "per"}.get(name, name) for name, value in
                          {**dqn_options, "preset": preset, "steps": steps, "eval_every": eval_every}.items()
                          if value is not None]
            if deep_flags:
                flags = ", ".join("--" + name.replace("_", "-") for name in deep_flags)
                raise QlearnError(f"{flags} apply to deep agents; add --algo dqn (or q-network), or drop them.")
            given = {k: v for k, v in train_options.items() if v is not None}
            config = dataclasses.replace(config, **{**TABULAR_DEFAULTS, **given})
    summary = run_training(config, out, overwrite, eval_episodes if resume is None else config.eval_episodes,
                           as_json, resume=resume, track=track)
    if as_json:
        return emit_json(summary)
    console.print(results_table(summary, f"{config.env}: random vs trained vs optimum"))
    _print_timing(summary)
    console.print(f"Saved to [bold]{summary['run_dir']}[/]")


@app.command("eval")
@friendly
def eval_command(
    run: Path = typer.Argument(..., help="A run folder written by `qlearn train`."),
    episodes: int = typer.Option(1000, help="Greedy evaluation episodes per seed."),
    seed: int = typer.Option(1, help="Random seed of the evaluation episodes."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Evaluate a saved run's greedy policy again, per seed and overall."""
    from qlearn import runs

    if episodes < 1:
        raise QlearnError(f"--episodes must be at least 1, got {episodes}.")
    loaded = runs.load(run)
    evaluation = runs.evaluate_run(loaded, episodes=episodes, seed=seed)
    summary = {"run_dir": str(run), "env": loaded.config.env, "algo": loaded.config.algo, "eval": evaluation,
               "optimal": evaluation["optimal"], "random": evaluation["random"]}
    if as_json:
        return emit_json(summary)
    console.print(results_table(summary, f"{loaded.config.env}: {run}"))


@app.command()
@friendly
def optimal(
    env: str = typer.Argument(..., help="A tabular environment id, e.g. Taxi-v4 or FrozenLake8x8-v1."),
    gamma: float = typer.Option(0.99, help="Discount for value iteration, in (0, 1]."),
    env_arg: list[str] = typer.Option([], "--env-arg", help="The env's own option as KEY=VALUE (repeatable)."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """The true optimum of a tabular env by value iteration, and the random policy beside it."""
    from qlearn.mdp import optimal as solve_optimal

    solution = solve_optimal(env, gamma=gamma, **parse_env_args(env, env_arg))
    data = solution.to_dict()
    data["env"] = env
    if as_json:
        return emit_json(data)
    table = Table(title=f"{env}: value iteration at gamma {gamma}", title_justify="left")
    table.add_column("policy")
    for column in ("mean return", "mean length", "success rate"):
        table.add_column(column, justify="right")
    table.add_row("greedy optimal", _fmt(data["mean_return"], 3), _fmt(data["mean_length"], 2), _fmt(data["success_rate"], 3))
    table.add_row("best possible within the time limit", _fmt(data["horizon_optimum"], 3), "", "")
    table.add_row("uniformly random", _fmt(data["random_return"], 3), _fmt(data["random_length"], 2),
                  _fmt(data["random_success_rate"], 3))
    console.print(table)
    limit = data.get("max_steps")
    console.print(f"Exact expected values from the reset distribution, {'no time limit' if limit is None else f'time limit {limit} steps'}.")


@app.command("runs")
@friendly
def runs_command(
    root: Path = typer.Option(Path("runs"), help="Folder holding run folders."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """List the saved runs, newest first."""
    from qlearn import runs

    rows = runs.list_runs(root)
    if as_json:
        return emit_json([{k: v for k, v in row.items() if k != "modified"} for row in rows])
    if not rows:
        console.print(f"No runs under {root}/ yet; try `qlearn quickstart`.")
        return
    table = Table(title=f"Runs under {root}/", title_justify="left")
    for column in ("run", "env", "algo", "seeds", "episodes", "status", "mean return"):
        table.add_column(column)
    for row in rows:
        table.add_row(row["run_dir"], str(row["env"]), str(row["algo"]), str(row["seeds"]), str(row["episodes"]),
                      str(row["status"]), _fmt(row["mean_return"]))
    console.print(table)


@app.command()
@friendly
def watch(
    run: Path = typer.Argument(..., help="A run folder written by `qlearn train`."),
    episodes: int = typer.Option(1, help="Episodes to play."),
    lane: int = typer.Option(0, help="Which seed (lane) of the run plays."),
    seed: int = typer.Option(0, help="Random seed of the episodes."),
    delay: float = typer.Option(0.3, help="Seconds between frames in the terminal."),
    max_steps: Optional[int] = typer.Option(None, help="Stop an episode after this many steps (default: the "
                                                       "env's time limit)."),
    gif: Optional[Path] = typer.Option(None, help="Write the episodes as an animated GIF here instead."),
    mp4: Optional[Path] = typer.Option(None, help="Write the episodes as an MP4 video here instead "
                                                  "(pip install 'qlearn[video]')."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Play the learned greedy policy on Gymnasium's own env, step by step (or record it)."""
    from qlearn.watch import play

    quiet = as_json or gif is not None or mp4 is not None
    summary = play(run, episodes=episodes, lane=lane, seed=seed, delay=0.0 if quiet else delay,
                   max_steps=max_steps, gif=gif, mp4=mp4, show=None if as_json else console.print)
    if as_json:
        emit_json(summary)

from qlearn.cli_analysis import register as _register_analysis  # noqa: E402
_register_analysis(app)


from qlearn.cli_bandit import bandit_app  # noqa: E402  (its commands import their libraries lazily)

app.add_typer(bandit_app, name="bandit", help="Bandits for ad selection: simulate strategies, A/B tests, offline evaluation.")


from qlearn.serve.cli import serve_app  # noqa: E402

app.add_typer(serve_app, name="serve")

from qlearn.cli_tune import register as _register_tune  # noqa: E402
_register_tune(app)

from qlearn.cli_cache import cache_app  # noqa: E402  (imports no JAX)

app.add_typer(cache_app, name="cache")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
