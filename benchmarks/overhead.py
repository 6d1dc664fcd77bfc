"""Time to a result: where the wall clock of small `qlearn` jobs goes, cold and warm cache.

Each job runs as a user runs it, `qlearn ... --json` in a fresh process, first with an empty cache
folder (a new `QLEARN_CACHE_DIR`: cold), then again with the folder the first run filled (warm).
For each run it prints

- wall: the whole process, measured here (start-up and imports included);
- compile: seconds in XLA's compile step over every program of the process, from the process's own
  `qlearn.cache.compile_stats()` (written at exit through `QLEARN_COMPILE_STATS_FILE`), and the
  cache hits; the command's own `timings.compile` (or `compile_seconds`) when it reports one;
- train: the command's `timings.train` (or `train_seconds`; for `bandit simulate` the simulation);
- overhead share: (wall - train) / wall.

and the ratios the targets of issue 11 ask for: warm compile / cold compile per job (target at
most 0.10), the overhead share cold and warm (targets 1/2 and 1/3 for quickstart and the DQN), and
`qlearn --help` against `python -c "import jax"` (target at most 0.2).

Beside the dqn and bandit jobs it times their peers (`overhead_peers.py`, `--peers sb3,mabwiser`,
`--skip-peers`): SB3's DQN with rl-baselines3-zoo's hyperparameters on one seed as a whole fresh
process against the dqn job's wall (targets 10x cold, 15x warm), and MABWiser's batched Thompson
sampling on the bandit job's work against its `wall_seconds` (targets 5x cold, 8x warm; a
`--mabwiser-fraction` of the runs is timed and scaled linearly). Each side's greedy evaluation
return is printed too: a fast agent that did not learn is no win. The load average is printed,
since on a shared machine it moves every number.

The command's `timings` (import, compile, train, evaluate, save, total, cache_warm) are preferred
where present; commands that predate it give `compile_seconds` / `train_seconds` /
`wall_seconds`, which are used instead.

    python benchmarks/overhead.py [--jobs quickstart,dqn,bandit,tune] [--repeats 3] [--quick] [--json]
                                  [--peers sb3,mabwiser | --skip-peers] [--sb3-seeds 1] [--mabwiser-fraction 0.2]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

from overhead_peers import PEER_OF_JOB, mabwiser_peer, missing_peer, peer_ratios, sb3_seeds, timed_run

ROOT = Path(__file__).resolve().parents[1]
QLEARN = [sys.executable, "-c", "from qlearn.cli import main; main()"]
BANDIT_RATES = ",".join(f"{0.05 + 0.01 * i:.2f}" for i in range(10))  # 10 arms, 0.05 .. 0.14


def bandit_sizes(quick: bool) -> tuple[int, int]:
    """(horizon, runs) of the bandit job."""
    return (200, 20) if quick else (10_000, 1_000)


def jobs(quick: bool) -> dict[str, list[str]]:
    """The issue's jobs as `qlearn` arguments; `quick` shrinks what can be shrunk (smoke test)."""
    horizon, runs = bandit_sizes(quick)
    tune_episodes = 200 if quick else 3000
    dqn_steps = ["--steps", "2000"] if quick else []
    return {
        "quickstart": ["quickstart", "--json", "--out", "{out}"],
        "dqn": ["train", "CartPole-v1", "--algo", "dqn", "--seeds", "1", *dqn_steps, "--json", "--out", "{out}"],
        "bandit": ["bandit", "simulate", "--arms", BANDIT_RATES, "--strategies", "thompson",
                   "--horizon", str(horizon), "--runs", str(runs), "--json"],
        "tune": ["tune", "Taxi-v4", "--grid", "alpha=0.1,0.5,0.9", "gamma=0.6,0.9,0.99", "--seeds", "2",
                 "--episodes", str(tune_episodes), "--json", "--out", "{out}"],
    }


def process_env(cache_dir: Path, stats_file: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    env.pop("XLA_FLAGS", None)  # qlearn picks its own, as in a user's shell
    env.pop("QLEARN_NO_CACHE", None)
    env["QLEARN_CACHE_DIR"] = str(cache_dir)
    env["QLEARN_COMPILE_STATS_FILE"] = str(stats_file)
    return env


def last_json(stdout: str):
    """The JSON document a `--json` command printed (the last one, should anything precede it)."""
    start = stdout.find("{")
    return json.loads(stdout[start:]) if start >= 0 else None


def reported(data, name: str) -> float | None:
    """`timings[name]` when the command reports timings, else the older `<name>_seconds` field."""
    if not isinstance(data, dict):
        return None
    timings = data.get("timings")
    if isinstance(timings, dict) and timings.get(name) is not None:
        return float(timings[name])
    legacy = data.get(f"{name}_seconds")
    return None if legacy is None else float(legacy)


def train_seconds(job: str, data) -> float | None:
    """The job's own work: training, or for `bandit simulate` (no `train`) the simulation."""
    seconds = reported(data, "train")
    if seconds is not None or not isinstance(data, dict):
        return seconds
    if job == "bandit":
        # Each strategy's decisions/s is runs * horizon over its simulating seconds (compile apart).
        decisions = data["runs"] * data["horizon"]
        return sum(decisions / s["decisions_per_second"] for s in data["strategies"].values())
    if job == "tune":
        # Without `timings`, each trial's run folder has its program's train_seconds (a vmapped grid
        # is one program, so its trials share one value).
        summaries = [Path(t["run_dir"], "summary.json") for t in data.get("trials", []) if t.get("run_dir")]
        found = [json.loads(p.read_text())["train_seconds"] for p in summaries if p.exists()]
        return max(found) if found else None
    return None


def run_job(job: str, args: list[str], cache_dir: Path, work: Path, label: str) -> dict:
    """One fresh `qlearn` process: wall, the command's timings and the process's compile stats."""
    stats_file = work / f"{job}-{label}-stats.json"
    out = work / f"{job}-{label}-run"
    command = [*QLEARN, *(a.replace("{out}", str(out)) for a in args)]
    done, wall = timed_run(command, cwd=work, env=process_env(cache_dir, stats_file), capture_output=True,
                           text=True, timeout=1800)
    if done.returncode != 0:
        raise SystemExit(f"{job} ({label}) failed with status {done.returncode}:\n{done.stderr[-3000:]}")
    data = last_json(done.stdout)
    stats = json.loads(stats_file.read_text()) if stats_file.exists() else {}
    train = train_seconds(job, data)
    evaluation = data.get("eval") if isinstance(data, dict) else None
    return {
        "wall": wall,
        "wall_seconds": data.get("wall_seconds") if isinstance(data, dict) else None,
        "command_total": reported(data, "total") or reported(data, "wall"),
        "command_compile": reported(data, "compile"),
        "compile": stats.get("compile_seconds"),
        "trace_and_lower": (stats["trace_seconds"] + stats["lower_seconds"]) if stats else None,
        "cache_hits": stats.get("cache_hits"),
        "cache_misses": stats.get("cache_misses"),
        "train": train,
        "overhead_share": None if train is None else (wall - train) / wall,
        # The trained agent's greedy evaluation (mean return over seeds x episodes), where there is one.
        "greedy_return": evaluation.get("mean_return") if isinstance(evaluation, dict) else None,
        "greedy_episodes": evaluation.get("episodes") if isinstance(evaluation, dict) else None,
    }


def median_of(runs: list[dict]) -> dict:
    """Per field, the median over repeats (None where any repeat lacks it)."""
    return {key: (None if any(r[key] is None for r in runs) else statistics.median(r[key] for r in runs))
            for key in runs[0]}


def ratio(a, b):
    return None if a is None or not b else a / b


def measure_jobs(names: list[str], repeats: int, quick: bool, work: Path) -> dict:
    table = jobs(quick)
    results = {}
    for name in names:
        cold, warm = [], []
        for repeat in range(repeats):
            cache_dir = work / f"cache-{name}-{repeat}"  # empty: a cold cache
            cold.append(run_job(name, table[name], cache_dir, work, f"cold{repeat}"))
            warm.append(run_job(name, table[name], cache_dir, work, f"warm{repeat}"))
        cold_m, warm_m = median_of(cold), median_of(warm)
        results[name] = {"cold": cold_m, "warm": warm_m,
                         "warm_over_cold_compile": ratio(warm_m["compile"], cold_m["compile"])}
    return results


def wall_of(command: list[str], env: dict[str, str], repeats: int) -> float:
    return statistics.median(timed_run(command, env=env, capture_output=True, check=True, timeout=300)[1]
                             for _ in range(repeats))


def measure_peers(peers: list[str], job_results: dict, args, work: Path) -> dict:
    """Each asked peer whose qlearn job ran: its seconds and its ratios to the job's cold and warm runs.

    SB3 is compared with the dqn job's whole-process wall, MABWiser with the bandit job's own
    `wall_seconds`; a peer missing from this interpreter gets `skipped` and one line on stderr.
    """
    results = {}
    for job, peer in PEER_OF_JOB.items():
        if peer not in peers or job not in job_results:
            continue
        missing = missing_peer(peer)
        if missing is not None:
            print(f"{missing}: skipping the {peer} comparison of the {job} job.", file=sys.stderr)
            results[peer] = {"skipped": missing}
            continue
        cold, warm = job_results[job]["cold"], job_results[job]["warm"]
        if peer == "sb3":
            measured = sb3_seeds(args.quick, work, args.sb3_seeds)
            ratios = peer_ratios(peer, measured["wall"], cold["wall"], warm["wall"])
        else:
            horizon, runs = bandit_sizes(args.quick)
            measured = mabwiser_peer([float(r) for r in BANDIT_RATES.split(",")], horizon, runs,
                                     args.mabwiser_fraction)
            ratios = peer_ratios(peer, measured["seconds"], cold["wall_seconds"], warm["wall_seconds"])
            # For reference only (no target): against the bandit job's whole process.
            measured["over_process_wall"] = {state: measured["seconds"] / job_results[job][state]["wall"]
                                             for state in ("cold", "warm")}
        results[peer] = {**measured, "ratios": ratios}
    return results


def measure_help(repeats: int, work: Path) -> dict:
    env = process_env(work / "cache-help", work / "help-stats.json")
    help_seconds = wall_of([*QLEARN, "--help"], env, repeats)
    jax_seconds = wall_of([sys.executable, "-c", "import jax"], env, repeats)
    return {"help_seconds": help_seconds, "import_jax_seconds": jax_seconds,
            "help_over_import_jax": help_seconds / jax_seconds, "target": 0.2}


def fmt(value, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def ratio_text(ratios: dict, state: str) -> str:
    r = ratios[state]
    verdict = "" if r["pass"] is None else (" PASS" if r["pass"] else " FAIL")
    return f"{fmt(r['ratio'])}x (target >= {r['target']:g}x{verdict})"


def report_peers(results: dict) -> None:
    """The peer lines: seconds, ratios to qlearn cold and warm, and each side's greedy return."""
    jobs_run, peers = results["jobs"], results.get("peers", {})
    for peer, name in (("sb3", "SB3 DQN, zoo hyperparameters, 1 seed, torch 1 thread, own process"),
                       ("mabwiser", "MABWiser batched Thompson sampling")):
        if peer not in peers:
            continue
        p = peers[peer]
        if "skipped" in p:
            print(f"{name}: skipped ({p['skipped']})")
            continue
        if peer == "sb3":
            cold, warm = jobs_run["dqn"]["cold"], jobs_run["dqn"]["warm"]
            median = "" if p["seeds"] == 1 else f" (median of {p['seeds']} one-seed processes, {p['solved']} solved)"
            print(f"dqn vs {name}: SB3 wall {fmt(p['wall'])} s{median}; qlearn wall cold {fmt(cold['wall'])} s -> "
                  f"{ratio_text(p['ratios'], 'cold')}, warm {fmt(warm['wall'])} s -> {ratio_text(p['ratios'], 'warm')}")
            print(f"  greedy return: qlearn cold {fmt(cold['greedy_return'], 1)}, warm {fmt(warm['greedy_return'], 1)}"
                  f" ({cold['greedy_episodes']} episodes)")
            for run in p["runs"]:
                print(f"  SB3 seed {run['seed']}: wall {fmt(run['wall'])} s, {run['env_steps']:,} env steps, solved at "
                      f"step {run['solve_step']}, greedy return of its best model {fmt(run['greedy_return'], 1)} "
                      f"({run['greedy_episodes']} fresh episodes; best evaluation {fmt(run['best_return'], 1)})")
        else:
            cold, warm = jobs_run["bandit"]["cold"], jobs_run["bandit"]["warm"]
            measured = ", ".join(f"{runs} runs {fmt(s)} s" for runs, s in p["measured_seconds"].items())
            how = (f"timed on a fraction of the runs and scaled linearly ({measured}; per-run seconds, most over "
                   f"fewest runs: {fmt(p['linearity'])})" if p["scaled"] else f"all runs timed ({measured})")
            print(f"bandit vs {name} ({p['arms']} arms x {p['horizon']:,} steps x {p['runs']:,} runs, batches of "
                  f"{p['batch']:,}): MABWiser {fmt(p['seconds'])} s, {how}")
            print(f"  qlearn wall_seconds cold {fmt(cold['wall_seconds'])} s -> {ratio_text(p['ratios'], 'cold')}, "
                  f"warm {fmt(warm['wall_seconds'])} s -> {ratio_text(p['ratios'], 'warm')}; against the whole "
                  f"process: {fmt(p['over_process_wall']['cold'])}x cold, {fmt(p['over_process_wall']['warm'])}x warm")


def report(results: dict) -> None:
    start, end = results["load_average_start"], results["load_average_end"]
    print(f"load average (1, 5, 15 min) {', '.join(f'{x:.2f}' for x in start)} at start, "
          f"{', '.join(f'{x:.2f}' for x in end)} at end; {results['cpu_count']} CPU cores")
    if "help" in results:
        h = results["help"]
        print(f"qlearn --help {h['help_seconds']:.2f} s, import jax {h['import_jax_seconds']:.2f} s: "
              f"ratio {h['help_over_import_jax']:.2f} (target <= {h['target']})")
    print(f"{'job':<11}{'cache':<6}{'wall s':>8}{'compile s':>11}{'hits/miss':>11}{'trace+lower':>12}"
          f"{'train s':>9}{'overhead':>10}")
    for name, job in results["jobs"].items():
        for state in ("cold", "warm"):
            r = job[state]
            hits = "-" if r["cache_hits"] is None else f"{r['cache_hits']:.0f}/{r['cache_misses']:.0f}"
            print(f"{name:<11}{state:<6}{fmt(r['wall']):>8}{fmt(r['compile']):>11}{hits:>11}"
                  f"{fmt(r['trace_and_lower']):>12}{fmt(r['train']):>9}{fmt(r['overhead_share']):>10}")
        print(f"{'':<11}warm compile / cold compile: {fmt(job['warm_over_cold_compile'])} (target <= 0.10)")
    report_peers(results)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", default="help,quickstart,dqn,bandit,tune",
                        help="comma-separated: help, quickstart, dqn, bandit, tune")
    parser.add_argument("--repeats", type=int, default=1, help="runs of each (cold, warm) pair; medians")
    parser.add_argument("--quick", action="store_true", help="the smallest sizes (a smoke test)")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--peers", default="sb3,mabwiser",
                        help="comma-separated peers to time beside their jobs: sb3 (dqn), mabwiser (bandit)")
    parser.add_argument("--skip-peers", action="store_true", help="time no peer")
    parser.add_argument("--sb3-seeds", type=int, default=1,
                        help="one-seed SB3 processes (seeds 0, 1, ...) whose median wall is compared")
    parser.add_argument("--mabwiser-fraction", type=float, default=0.2,
                        help="fraction of the bandit runs MABWiser is timed on, then scaled linearly (1: all)")
    args = parser.parse_args(argv)
    names = [n.strip() for n in args.jobs.split(",") if n.strip()]
    unknown = sorted(set(names) - {"help", *jobs(args.quick)})
    if unknown or args.repeats < 1:
        print(f"unknown jobs {unknown} or --repeats {args.repeats} < 1; jobs are help, quickstart, dqn, bandit, "
              "tune.", file=sys.stderr)
        return 2
    peers = [] if args.skip_peers else [p.strip() for p in args.peers.split(",") if p.strip()]
    unknown_peers = sorted(set(peers) - set(PEER_OF_JOB.values()))
    if unknown_peers or not 0 < args.mabwiser_fraction <= 1 or args.sb3_seeds < 1:
        print(f"unknown peers {unknown_peers}, --mabwiser-fraction {args.mabwiser_fraction} outside (0, 1] or "
              f"--sb3-seeds {args.sb3_seeds} < 1; peers are sb3, mabwiser.", file=sys.stderr)
        return 2
    results = {"quick": args.quick, "repeats": args.repeats, "cpu_count": os.cpu_count(),
               "load_average_start": list(os.getloadavg())}
    with tempfile.TemporaryDirectory(prefix="qlearn-overhead-") as work:
        results["jobs"] = measure_jobs([n for n in names if n != "help"], args.repeats, args.quick, Path(work))
        if "help" in names:
            results["help"] = measure_help(max(args.repeats, 3), Path(work))
        results["peers"] = measure_peers(peers, results["jobs"], args, Path(work))
    results["load_average_end"] = list(os.getloadavg())
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        report(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
