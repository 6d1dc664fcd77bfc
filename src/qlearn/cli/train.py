"""`qlearn train` (its options generated from `TrainConfig` and `DQNConfig`) and `qlearn quickstart`.

`train_command()` builds the command when it runs or shows its own help, since reading the config
classes may import the library; `qlearn --help` lists it from `TRAIN_HELP` alone.
"""

from __future__ import annotations

import dataclasses
import inspect
from pathlib import Path
from typing import Any, Optional

import typer

import qlearn.cli._api as _api
from qlearn.cli.common import JSON_HELP, console, emit_json, friendly
from qlearn.cli.deep import (CONTINUOUS_PANEL, DEEP_DEFAULTS, PANEL, PQN_PANEL, TABULAR_DEFAULTS, WRAPPERS_PANEL,
                             deep_config, wrappers_from_flags)
from qlearn.cli.env_args import canonical_env_id, parse_env_args
from qlearn.cli.job import run_training
from qlearn.cli.options import ConfigOption, Spelling, config_options, typer_command
from qlearn.cli.results import print_timing, results_table
from qlearn.cli.timing import profile_parameter, timed
from qlearn.errors import QlearnError

TRAIN_HELP = "Train an agent on many seeds at once, then evaluate it beside the random policy and the optimum."
QUICKSTART = {"env": "Taxi-v4", "algo": "q-learning", "episodes": 10_000, "seeds": 4,
              "alpha": 0.1, "gamma": 0.9, "epsilon": 0.1}

# TrainConfig fields that are not options of their own, and why.
NOT_TRAIN_OPTIONS = {
    "env": "the ENV argument",
    "env_kwargs": "given as --env-arg KEY=VALUE (repeatable), typed from the env's own signature",
    "wrappers": "given as --discretize and --discrete-actions",
    "dqn": "each DQNConfig field is an option of its own",
    "continuous": "each ContinuousConfig field is an option of its own",
    "preset": "--preset names a preset that fills what the other flags leave out",
}
# TrainConfig fields only deep agents read: shown in the deep panel, refused without a deep algo.
DEEP_TRAIN_FIELDS = ("steps", "eval_every", "solve_episodes")
TRAIN_SPELLINGS = {"algo": Spelling(help="q-learning, sarsa, expected-sarsa, double-q, random, q-network, dqn, "
                                          "pqn, or td3 / sac for continuous (Box) actions.")}
DQN_SPELLINGS = {"prioritized": Spelling(flag="--per/--no-per", help="Prioritized replay (proportional).")}


def deep_notes() -> dict[str, str]:
    """"; dqn 0.99"-style notes where a deep agent's default differs from the dataclass's."""
    defaults = {f.name: f.default for f in dataclasses.fields(_api.train_config_class())}
    return {name: f"; dqn {value}" for name, value in DEEP_DEFAULTS.items() if defaults.get(name) != value}


def train_options() -> tuple[list[ConfigOption], list[ConfigOption]]:
    """(TrainConfig options, deep-only options: DQNConfig's and the deep TrainConfig fields)."""
    config_class, notes = _api.train_config_class(), deep_notes()
    skip = dict(NOT_TRAIN_OPTIONS)
    shared = config_options(config_class, skip={**skip, **dict.fromkeys(DEEP_TRAIN_FIELDS, "deep")},
                            spellings=TRAIN_SPELLINGS, grid_fields=_api.grid_params(), notes=notes)
    general = {option.field for option in shared}
    deep_train = config_options(config_class, skip={**skip, **dict.fromkeys(general, "general")},
                                panel=PANEL, notes=notes)
    dqn = config_options(_api.dqn_config_class(), skip={}, spellings=DQN_SPELLINGS, panel=PANEL)
    dqn_names = {f.name for f in dataclasses.fields(_api.dqn_config_class())}
    pqn = config_options(_api.pqn_config_class(), skip=dict.fromkeys(dqn_names, "a DQN option"), panel=PQN_PANEL)
    continuous = config_options(_api.continuous_config_class(), skip={}, panel=CONTINUOUS_PANEL)
    return shared, deep_train + dqn + pqn + continuous


def _option(name: str, option, annotation) -> inspect.Parameter:
    return inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=option, annotation=annotation)


def run_parameters() -> list[inspect.Parameter]:
    """The options of a training job that are not config fields: where it goes, how it runs."""
    return [
        _option("env_arg", typer.Option([], "--env-arg", help="The env's own option as KEY=VALUE (repeatable), "
                                        "e.g. is_slippery=false, map_name=8x8, max_episode_steps=100."), list[str]),
        _option("out", typer.Option(None, help="Run folder (default: a new folder under runs/)."), Optional[Path]),
        _option("overwrite", typer.Option(False, help="Replace the run in an existing --out folder."), bool),
        _option("resume", typer.Option(None, help="Carry on an interrupted run folder from its last checkpoint."),
                Optional[Path]),
        _option("track", typer.Option(None, help="Log chunks and the summary to 'tensorboard' or 'mlflow' "
                                      "(pip install 'qlearn\\[track]')."), Optional[str]),
        _option("discretize", typer.Option(None, help="Bin each Box observation dimension (e.g. 6,6,12,12) so "
                                           "a Q-table fits.", rich_help_panel=WRAPPERS_PANEL), Optional[str]),
        _option("discrete_actions", typer.Option(None, help="Evenly spaced levels of a continuous action "
                                                 "(e.g. 5 for Pendulum).", rich_help_panel=WRAPPERS_PANEL), Optional[int]),
        _option("preset", typer.Option(None, help=f"{', '.join(_api.presets().preset_names())}: the book's "
                                       "settings per chapter, or a tuned DQN (default for dqn: the env's tuned "
                                       "preset).", rich_help_panel=PANEL), Optional[str]),
    ]


def train_command():
    """The `train` command, its options generated from the config dataclasses."""
    shared, deep = train_options()
    env = inspect.Parameter("env", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=str, default=typer.Argument(
        ..., help="Environment id, e.g. Taxi-v4, FrozenLake-v1, CliffWalking-v1, CartPole-v1."))
    as_json = _option("as_json", typer.Option(False, "--json", help=JSON_HELP), bool)
    parameters = [env, *(o.parameter for o in shared), *run_parameters(), *(o.parameter for o in deep), as_json,
                  profile_parameter()]

    def train(env: str, **values):
        return train_job(env, shared, deep, values)

    train.__doc__ = TRAIN_HELP
    return typer_command(friendly(timed(train)), parameters, "train")


def given_values(options: list[ConfigOption], values: dict[str, Any]) -> dict[str, Any]:
    """{field: parsed value} of the options the user gave."""
    return {o.field: o.value(values[o.field]) for o in options if values.get(o.field) is not None}


def train_job(env: str, shared: list[ConfigOption], deep: list[ConfigOption], values: dict[str, Any]) -> None:
    """Build the config from the flags (or the run being resumed), train, report."""
    resume = values["resume"]
    env = canonical_env_id(env, say=not values["as_json"])
    config = config_from_run(env, resume) if resume is not None else config_from_flags(env, shared, deep, values)
    summary = run_training(config, values["out"], values["overwrite"], config.eval_episodes, values["as_json"],
                           resume=resume, track=values["track"])
    if values["as_json"]:
        return emit_json(summary)
    console.print(results_table(summary, config.env))
    print_timing(summary)
    console.print(f"Saved to [bold]{summary['run_dir']}[/]")


def config_from_run(env: str, resume: Path):
    """The config of the run folder being resumed, which must be a run of `env`."""
    config = _api.train_config_class().from_dict(_api.read_record(resume)["config"])
    aliases = _api.ENV_ALIASES
    if aliases.get(env, env) != aliases.get(config.env, config.env):
        raise QlearnError(f"--resume {resume} is a run of {config.env}, not {env}.")
    return config


def config_from_flags(env: str, shared: list[ConfigOption], deep: list[ConfigOption], values: dict[str, Any]):
    """A TrainConfig from the flags: the deep agents' presets and defaults under what was given."""
    given = given_values(shared, values)
    given_deep = given_values(deep, values)
    algo = given.get("algo", "q-learning")
    _api.check_settings(given)
    _api.check_env_id(env)
    is_deep = algo in _api.DEEP_ALGOS
    if not is_deep and given_deep:
        named = [o.flag for o in deep if o.field in given_deep]
        raise QlearnError(f"{', '.join(named)} apply to deep agents; add --algo dqn (or q-network), or drop them.")
    wrappers = wrappers_from_flags(values["discretize"], values["discrete_actions"])
    config_class = _api.train_config_class()
    config = config_class(env=env, env_kwargs=parse_env_args(env, values["env_arg"]), wrappers=wrappers, **given)
    if not is_deep:
        config = dataclasses.replace(config, **{**TABULAR_DEFAULTS, **given})
        if values["preset"] is None:
            return config
        return _api.presets().apply_preset(config, values["preset"], explicit=set(given))
    dqn_fields = _api.deep_field_names()
    train_given = {**given, **{k: v for k, v in given_deep.items() if k not in dqn_fields}}
    dqn_given = {k: v for k, v in given_deep.items() if k in dqn_fields}
    return deep_config(config, algo, dqn_given, train_given, values["preset"])


@friendly
@timed
def quickstart_command(
    out: Optional[Path] = typer.Option(None, help="Run folder to write (default: a new folder under runs/)."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Train Q-learning on Taxi for 4 seeds and show it beside the random policy and the optimum."""
    config = _api.train_config_class()(**QUICKSTART, eval_episodes=1000)
    if not as_json:
        console.print("[bold]qlearn quickstart[/]: Q-learning on Taxi-v4 (alpha 0.1, gamma 0.9, epsilon 0.1), "
                      "10,000 episodes x 4 seeds, compiled as one program.")
    summary = run_training(config, out, False, 1000, as_json, prefix="quickstart")
    if as_json:
        return emit_json(summary)
    console.print(results_table(summary, config.env))
    print_timing(summary)
    console.print(f"Saved to [bold]{summary['run_dir']}[/]", highlight=False)
    console.print(try_next([
        (f"qlearn watch {summary['run_dir']}", "play the learned policy"),
        ("qlearn train Taxi-v4 --algo sarsa --seeds 8", "another rule, more seeds"),
        ("qlearn train FrozenLake-v1 --episodes 20000 --gamma 0.99", "a slippery lake"),
        ("qlearn optimal FrozenLake8x8-v1", "the true optimum by value iteration"),
        ("qlearn train CartPole-v1 --algo dqn", "a DQN, 4 seeds at once, until solved"),
    ], console.width), highlight=False, markup=False, soft_wrap=True)


def try_next(suggestions: list[tuple[str, str]], width: int) -> str:
    """"Try next:" and each (command, what it does) on one line, the phrases in one column, when
    they all fit in `width`; else every phrase on a line of its own below its command. A command
    or a phrase is never broken across lines."""
    column = 2 + max(len(command) for command, _ in suggestions) + 3
    one_line = column + max(len(what) for _, what in suggestions) <= width
    lines = ["", "Try next:"]
    for command, what in suggestions:
        lines += [f"  {command}".ljust(column) + what] if one_line else [f"  {command}", f"      {what}"]
    return "\n".join(lines)
