"""Hyperparameter tuning: a grid or random search as one vmapped program; Optuna and Ray backends.

    result = qlearn.tune.tune("Taxi-v4", "q-learning", {"alpha": [0.1, 0.5, 0.9], "gamma": [0.6, 0.9, 0.99]},
                              seeds=8, episodes=3000)
    result.best.params, result.best.iqm, result.best.ci

The `vmap` backend trains every config on every seed in ONE `qlearn.training.train` call (lanes
config major). Each config is scored on its seeds: the per-seed score is the greedy policy's exact
expected return where the env has an exact table (else the mean return of greedy evaluation
episodes), or its success rate or episode length; configs are ranked by the interquartile mean
(IQM) over seeds, with a 95% percentile bootstrap interval over seeds.

On disk, `out/` holds `tune.json` (every trial and the winner) and one ordinary run folder per
trial (`trial-000/`, ...): the lanes of that config sliced out of the grid's result, so
`qlearn eval out/trial-003` and `qlearn.load` work on it like on any run. A trial's timings and
chunk log are those of the whole program it was trained in (`summary.json` says how many trials
shared it).

Trials of one shape lower to the same program (their hyperparameters are inputs, not constants),
so Optuna's and Ray's trials after the first load it from qlearn's compilation cache
(`qlearn.cache`, on by default; `QLEARN_NO_CACHE=1` turns it off) instead of compiling it again.

A search space maps GRID_PARAMS names to a list of values (a grid axis, or categorical choices
for random/Optuna search) or a `Range` (`"0.05:1.0"`, `"0.01:1.0:log"`), sampled by random search
and Optuna.

The package's modules, in the order a search runs: `space` (what is searched), `vmap` (configs x
seeds as one program, trials saved as run folders), `backends` (Optuna and Ray), `trials` (IQM
scores and ranking), `search` (`tune` itself).
"""

from qlearn.tune.search import BACKENDS, tune
from qlearn.tune.space import LIMITS, Range, grid_points, parse_grid, parse_space_value, random_points, validate_space
from qlearn.tune.trials import METRICS, Trial, TuneResult, iqm_with_ci, rank, score_trial, seed_scores
from qlearn.tune.vmap import (evaluate_points, recent_return, run_points, save_trial, train_points, trial_result,
                              trial_summary)

__all__ = ["BACKENDS", "LIMITS", "METRICS", "Range", "Trial", "TuneResult", "evaluate_points",
           "grid_points", "iqm_with_ci", "parse_grid", "parse_space_value", "random_points", "rank", "recent_return",
           "run_points", "save_trial", "score_trial", "seed_scores", "train_points", "trial_result", "trial_summary",
           "tune", "validate_space"]
