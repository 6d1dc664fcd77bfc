"""`qlearn tune`: hyperparameter search from the command line.

Its fixed settings are generated from `TrainConfig` and `DQNConfig`, like `qlearn train`'s options
(a deep agent gets `train`'s presets and defaults); a `--grid` axis searches a field instead of
fixing it. Without `--grid`, `--backend optuna` (or `--search random`) searches the algo's default
space (`qlearn.tune.space.DEFAULT_SPACES`).
"""

from __future__ import annotations

import dataclasses
import inspect
from pathlib import Path
from typing import Any, Optional

import typer
from rich.table import Table

import qlearn.cli._api as _api
from qlearn.cli.common import JSON_HELP, console, emit_json, errors, fmt, friendly
from qlearn.cli.deep import PANEL, deep_config
from qlearn.cli.env_args import canonical_env_id, parse_env_args
from qlearn.cli.options import ConfigOption, Spelling, config_options, typer_command
from qlearn.cli.timing import profile_parameter, stamp, timed
from qlearn.cli.train import NOT_TRAIN_OPTIONS, given_values, train_options
from qlearn.errors import QlearnError, RunInterrupted

TUNE_HELP = "Search hyperparameters over many seeds; rank configs by IQM with 95% intervals; save every trial."
FIXED_PANEL = "Fixed settings (a --grid axis searches one instead)"
# TrainConfig fields that are not tune options, and why (the same as train's).
NOT_TUNE_OPTIONS = dict(NOT_TRAIN_OPTIONS)
# qlearn.tune.tune's own defaults, which differ from TrainConfig's.
TUNE_DEFAULTS = {"seeds": 8, "episodes": 3000, "eval_episodes": 100}
TUNE_SPELLINGS = {"algo": Spelling(help=f"{', '.join(_api.TUNABLE_ALGOS[:-1])} or {_api.TUNABLE_ALGOS[-1]}.")}


def trials_table(data: dict[str, Any], limit: int = 20) -> Table:
    """The ranked trials: params, IQM with its 95% CI, mean, run folder."""
    trials = data["trials"]
    names = list(trials[0]["params"]) if trials else []
    unit = "exact return" if data["metric"] == "return" and trials and trials[0]["exact"] else data["metric"]
    table = Table(title=f"{data['env']} {data['algo']}: {len(trials)} trials x {data['seeds']} seeds, "
                        f"ranked by IQM of {unit} ({data['backend']})", title_justify="left")
    for column in ("rank", *names, "IQM", "95% CI", "mean", "run"):
        table.add_column(column, justify="left" if column == "run" else "right")
    for place, trial in enumerate(trials[:limit], 1):
        pruned = trial["state"] != "complete"
        ci = "pruned" if pruned else f"{fmt(trial['ci'][0], 2)} to {fmt(trial['ci'][1], 2)}"
        table.add_row("-" if pruned else str(place), *(param_text(trial["params"][n]) for n in names),
                      fmt(trial["iqm"], 2), ci, fmt(trial["mean"], 2),
                      Path(trial["run_dir"]).name if trial["run_dir"] else "-")
    return table


def param_text(value) -> str:
    """A tuned value as the table shows it: numbers with %g, layer sizes as 64x64, else as text."""
    if isinstance(value, (list, tuple)):
        return "x".join(str(v) for v in value)
    return f"{value:g}" if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)


def deep_settings(env: str, algo: str, given: dict[str, Any], given_deep: dict[str, Any], preset: Optional[str],
                  searched: set[str]) -> dict[str, Any]:
    """The fixed settings of a deep agent's tuning: `train`'s preset and deep defaults under the
    flags given, tune's seeds and evaluation episodes, less what the grid searches."""
    dqn_fields = _api.deep_field_names()
    train_given = {**{k: v for k, v in TUNE_DEFAULTS.items() if k != "episodes"}, **given,
                   **{k: v for k, v in given_deep.items() if k not in dqn_fields}}
    dqn_given = {k: v for k, v in given_deep.items() if k in dqn_fields}
    config_class = _api.train_config_class()
    config = deep_config(config_class(env=env, algo=algo), algo, dqn_given, train_given, preset)
    defaults = config_class()
    settings = {f.name: getattr(config, f.name) for f in dataclasses.fields(config_class)
                if f.name not in ("env", "algo") and getattr(config, f.name) != getattr(defaults, f.name)}
    return {k: v for k, v in settings.items() if k not in searched}


def preset_settings(env: str, algo: str, preset: Optional[str], left_alone: set[str]) -> dict[str, Any]:
    """The TrainConfig fields a tabular preset fills (none without one), less `left_alone` (the
    flags given and the fields searched)."""
    if preset is None:
        return {}
    presets = _api.presets()
    config = presets.apply_preset(_api.train_config_class()(env=env, algo=algo), preset, explicit=left_alone)
    return {name: getattr(config, name) for name in presets.PRESETS[preset]["train"] if name not in left_alone}


def search_parameters() -> list[inspect.Parameter]:
    """The options of the search itself (not config fields)."""
    def option(name, annotation, default):
        return inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=annotation)

    return [
        option("grid", list[str], typer.Option([], "--grid", help="NAME=VALUES, e.g. alpha=0.1,0.5,0.9 (a list) or "
                                                                 "alpha=0.05:1.0[:log] (a range, for random/optuna); "
                                                                 "dqn: learning_rate, gamma, target_update, tau, "
                                                                 "exploration_fraction, n_step (one program), "
                                                                 "hidden=64x64,32 (a program each). None with "
                                                                 "optuna: the algo's default space.")),
        option("metric", str, typer.Option("return", help="return (exact where possible), success or length "
                                                          "(lower wins).")),
        option("search", str, typer.Option("grid", help="grid (every combination) or random (--trials draws).")),
        option("backend", str, typer.Option("vmap", help="vmap (one program), optuna (TPE + median pruning) or ray.")),
        option("trials", Optional[int], typer.Option(None, "--trials", help="Trials for random search and Optuna "
                                                                            "(default 20).")),
        option("address", Optional[str], typer.Option(None, help="Ray cluster to join (e.g. auto or ray://head:10001).")),
        option("trials_per_task", Optional[int], typer.Option(None, help="Ray: configs vmapped together in one task.")),
        option("env_arg", list[str], typer.Option([], "--env-arg", help="The env's own option as KEY=VALUE (repeatable).")),
        option("out", Optional[Path], typer.Option(None, help="Tuning folder (default: a new folder under runs/).")),
        option("overwrite", bool, typer.Option(False, help="Reuse a non-empty --out folder.")),
        option("track", Optional[str], typer.Option(None, help="Log to 'tensorboard' or 'mlflow' "
                                                              "(pip install 'qlearn\\[track]').")),
        option("preset", Optional[str], typer.Option(None, help="A preset, as for train (default for dqn: the env's "
                                                               "tuned preset).", rich_help_panel=PANEL)),
        option("as_json", bool, typer.Option(False, "--json", help=JSON_HELP)),
    ]


def tune_command():
    """The `tune` command, its fixed settings generated from TrainConfig and DQNConfig."""
    shared, deep = train_options()
    general = {o.field for o in shared}
    fixed = config_options(_api.train_config_class(), skip={**NOT_TUNE_OPTIONS, **{o.field: "deep" for o in deep}},
                           spellings=TUNE_SPELLINGS, panel=FIXED_PANEL, defaults=TUNE_DEFAULTS)
    assert general == {o.field for o in fixed}  # the same general options as train
    env = inspect.Parameter("env", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=str,
                            default=typer.Argument(..., help="Environment id, e.g. Taxi-v4."))
    extra_grid = inspect.Parameter("extra_grid", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=list[str],
                                   default=typer.Argument(None, metavar="[NAME=VALUES]...",
                                                          help="More axes after the first --grid: gamma=0.6,0.9,0.99."))
    parameters = [env, extra_grid, *search_parameters(), *(o.parameter for o in fixed), *(o.parameter for o in deep),
                  profile_parameter()]

    def tune(env: str, extra_grid: Optional[list[str]], **values):
        return tune_job(env, list(values.pop("grid")) + list(extra_grid or []), fixed, deep, values)

    tune.__doc__ = TUNE_HELP
    return typer_command(friendly(timed(tune)), parameters, "tune")


def tune_job(env: str, grid: list[str], fixed: list[ConfigOption], deep: list[ConfigOption],
             values: dict[str, Any]) -> None:
    """Search, print the ranked trials and the best config."""
    env = canonical_env_id(env, say=not values["as_json"])
    given = given_values(fixed, values)
    given_deep = given_values(deep, values)
    _api.check_settings(given)
    _api.check_env_id(env)
    algo = given.pop("algo", "q-learning")
    tuning = _api.tune_module()
    space = tuning.parse_grid(grid)
    if algo in _api.DEEP_ALGOS:
        settings = deep_settings(env, algo, given, given_deep, values["preset"], set(space))
    elif given_deep:
        named = [o.flag for o in deep if o.field in given_deep]
        raise QlearnError(f"{', '.join(named)} apply to deep agents; add --algo dqn (or q-network), or drop them.")
    else:
        settings = {**TUNE_DEFAULTS, **preset_settings(env, algo, values["preset"], set(given) | set(space)), **given}
    try:
        result = tuning.tune(env, algo, space, metric=values["metric"], search=values["search"],
                             n_trials=values["trials"], backend=values["backend"], out=values["out"],
                             overwrite=values["overwrite"], address=values["address"],
                             trials_per_task=values["trials_per_task"], track=values["track"],
                             env_kwargs=parse_env_args(env, values["env_arg"]), **settings)
    except RunInterrupted as interrupted:  # its sentence says what the folder holds
        errors.print(str(interrupted))
        raise typer.Exit(130) from None
    data = stamp(result.to_dict())
    if values["as_json"]:
        return emit_json(data)
    console.print(trials_table(data))
    best = data["best"]
    params = ", ".join(f"{k} {param_text(v)}" for k, v in best["params"].items())
    console.print(f"Best: [bold]{params}[/]: IQM {fmt(best['iqm'], 3)} (95% CI {fmt(best['ci'][0], 3)} to "
                  f"{fmt(best['ci'][1], 3)}), saved in {best['run_dir']}")
    overlapping = [t for t in data["trials"][1:] if t["state"] == "complete" and t["ci"][1] >= best["ci"][0]]
    if overlapping:
        console.print(f"{len(overlapping)} other config(s) have intervals overlapping the best's; more seeds "
                      "would tell them apart.")
    console.print(f"{data['wall_seconds']:.1f} s in all; every trial is a run folder "
                  f"(qlearn eval {best['run_dir']}); the table is in {data['out']}/tune.json.")
