"""Load on `qlearn serve` over loopback: wrk, concurrency 64, half decisions and half rewards.

    python benchmarks/serve_load.py [--seconds 10] [--connections 64] [--repeats 3] [--quick] [--json]
    python benchmarks/serve_load.py --unknown-keys 50000   # the server's memory under random unknown keys
    python benchmarks/serve_load.py --restart-postgresql    # PostgreSQL restarted under the load

Three servers, all started first, on the same stack (FastAPI on uvicorn, one process each):
(a) a bare endpoint answering both routes with a constant JSON (the HTTP stack's ceiling here),
(b) `qlearn serve` on SQLite, (c) on a throwaway PostgreSQL cluster. The load is Debian's `wrk`
with a Lua script: every other request decides (a fresh client decision_id) and the others reward
decisions made before the run (each once), so no reward waits for a decision in flight; every
run has its own decision ids, so none is an idempotent replay. The servers are measured in
interleaved rounds (`--repeats`, bare then SQLite then PostgreSQL each round), so a machine whose
load drifts affects them alike; each figure is the median over rounds, and each ratio the median
of the rounds' ratios. Prints requests/s, p50 and p99 latency, errors, the ratios of (b) and (c)
to (a), and decisions/s per server core beside BanditDB's 2,500 (its 10,000 predictions/s on 4
cores).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
BANDITDB_PER_CORE = 2500.0
LUA = r"""
local threads_made = 0
function setup(thread) thread:set("tid", threads_made); threads_made = threads_made + 1 end
local counter = 0
local headers = {["Authorization"] = "Bearer %(key)s", ["Content-Type"] = "application/json"}
request = function()
  counter = counter + 1
  if counter %% 2 == 1 then
    local body = '{"decision_id":"r%(run)d-w' .. tid .. '-' .. counter .. '"}'
    return wrk.format("POST", "/v1/experiments/%(experiment)s/decisions", headers, body)
  end
  local slot = %(offset)d + tid * %(pool)d + (counter / 2) %% %(pool)d
  return wrk.format("POST", "/v1/decisions/pre-" .. slot .. "/reward", headers, '{"value":' .. (slot %% 3 == 0 and 1 or 0) .. '}')
end
"""
# Appended for --restart-postgresql: every answer counted by status (and the rewards learned),
# printed by done() as one line of JSON that the benchmark reads.
STATUS_LUA = r"""
local all_threads = {}
local base_setup = setup
function setup(thread) base_setup(thread); table.insert(all_threads, thread) end
statuses = {}
response = function(status, headers, body)
  local key = tostring(status)
  if status == 200 and string.find(body, '"learned":true', 1, true) then key = "200 reward learned" end
  statuses[key] = (statuses[key] or 0) + 1
end
function done(summary, latency, requests)
  local total = {}
  for _, thread in ipairs(all_threads) do
    for key, count in pairs(thread:get("statuses")) do total[key] = (total[key] or 0) + count end
  end
  local parts = {}
  for key, count in pairs(total) do table.insert(parts, string.format('"%s": %d', key, count)) end
  io.write("STATUSES {" .. table.concat(parts, ", ") .. "}\n")
end
"""
# Every request a fresh random key that no server knows: each is refused 401 and must leave nothing behind.
UNKNOWN_KEYS_LUA = r"""
local threads_made = 0
function setup(thread) thread:set("tid", threads_made); threads_made = threads_made + 1 end
function init(args) math.randomseed(os.time() * 100 + tid) end
request = function()
  local key = string.format("qlk_%08x%08x%08x%08x", math.random(0, 0x7fffffff), math.random(0, 0x7fffffff),
                            math.random(0, 0x7fffffff), math.random(0, 0x7fffffff))
  return wrk.format("POST", "/v1/experiments/bench/decisions", {["Authorization"] = "Bearer " .. key}, "{}")
end
"""
BARE_APP = '''
from fastapi import FastAPI
app = FastAPI()
ANSWER = {"decision_id": "x", "experiment": "bench", "arm": "a", "arm_index": 0, "propensity": 0.5}
@app.post("/v1/experiments/{name}/decisions")
async def decide(name: str):
    return ANSWER
@app.post("/v1/decisions/{decision_id}/reward")
async def reward(decision_id: str):
    return ANSWER
@app.get("/healthz")
async def healthz():
    return {"status": "ok"}
'''


def wait_ready(url: str, process, timeout: float = 300.0) -> None:
    import httpx

    deadline = time.time() + timeout
    while time.time() < deadline:
        if process.poll() is not None:
            raise SystemExit(f"the server at {url} exited with {process.returncode}")
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"{url}/healthz", timeout=1).status_code == 200:
                return
        time.sleep(0.3)
    raise SystemExit(f"the server at {url} did not start")


@contextlib.contextmanager
def server(command, env, url):
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_ready(url, process)
        yield process
    finally:
        process.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(timeout=60)
        if process.poll() is None:
            process.kill()


def parse_wrk(text: str) -> dict:
    """Requests/s, p50/p99 (ms) and errors from wrk's --latency report."""
    def ms(value: str) -> float:
        number, unit = re.match(r"([\d.]+)(\w+)", value).groups()
        return float(number) * {"us": 1e-3, "ms": 1.0, "s": 1e3, "m": 6e4}[unit]

    rps = float(re.search(r"Requests/sec:\s+([\d.]+)", text).group(1))
    p50 = ms(re.search(r"^\s+50%\s+(\S+)", text, re.M).group(1))
    p99 = ms(re.search(r"^\s+99%\s+(\S+)", text, re.M).group(1))
    non2xx = re.search(r"Non-2xx or 3xx responses:\s+(\d+)", text)
    sockets = re.search(r"Socket errors: connect (\d+), read (\d+), write (\d+), timeout (\d+)", text)
    errors = (int(non2xx.group(1)) if non2xx else 0) + (sum(map(int, sockets.groups())) if sockets else 0)
    return {"requests_per_second": rps, "p50_ms": p50, "p99_ms": p99, "errors": errors}


def run_wrk(url, key, experiment, pool, seconds, connections, threads, run: int = 0, statuses: bool = False) -> dict:
    """One wrk run; run k rewards the k-th share of the pre-made decisions and decides fresh ids;
    with `statuses`, the answers counted by status too."""
    script = LUA % {"key": key, "experiment": experiment, "pool": pool, "run": run, "offset": run * pool * threads}
    script += STATUS_LUA if statuses else ""
    with tempfile.NamedTemporaryFile("w", suffix=".lua", delete=False) as handle:
        handle.write(script)
    done = subprocess.run(["wrk", f"-t{threads}", f"-c{connections}", f"-d{seconds}s", "--latency", "-s", handle.name,
                           url], capture_output=True, text=True, timeout=seconds + 120)
    os.unlink(handle.name)
    if done.returncode != 0:
        raise SystemExit(f"wrk failed: {done.stderr}")
    try:
        found = re.search(r"^STATUSES (\{.*\})$", done.stdout, re.M)
        return {**parse_wrk(done.stdout), **({"statuses": json.loads(found.group(1))} if found else {})}
    except AttributeError:
        raise SystemExit(f"cannot read wrk's report:\n{done.stdout}\n{done.stderr}") from None


def prepare(url, admin, pool_size):
    """An experiment and `pool_size` decisions made before the run (the rewards' targets)."""
    import httpx

    headers = {"Authorization": f"Bearer {admin}"}
    answer = httpx.post(f"{url}/v1/experiments", headers=headers, timeout=300,
                        json={"name": "bench", "arms": ["a", "b", "c", "d", "e"], "strategy": "thompson",
                              "reward_wait_seconds": 86400})
    assert answer.status_code == 201, answer.text
    for start in range(0, pool_size, 1000):
        batch = [{"decision_id": f"pre-{i}"} for i in range(start, min(start + 1000, pool_size))]
        answer = httpx.post(f"{url}/v1/experiments/bench/decisions/batch", headers=headers, json={"decisions": batch},
                            timeout=300)
        assert answer.status_code == 200, answer.text


@contextlib.contextmanager
def service(db, args, env, pool):
    """A `qlearn serve` on `db` with an experiment and its pre-made decisions; yields (url, admin key)."""
    from qlearn.serve import key_store
    from qlearn.serve.database import Database
    from qlearn.serve.pgtemp import free_port
    from qlearn.serve.schema import migrate

    database = Database(db)
    migrate(database)
    with database.transaction():
        admin = key_store.create_key(database, None, "admin")["key"]
    database.close()
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    command = [sys.executable, "-m", "qlearn.cli", "serve", "--db", db, "--port", str(port), "--rate-limit", "0",
               "--log-level", "warning"]
    with server(command, env, url) as process:
        prepare(url, admin, pool * args.threads * (args.repeats + 1))
        yield url, admin, process.pid


def summarize(runs: list[dict], bare_runs: list[dict]) -> dict:
    """Medians over the rounds of one server's runs, and of its per-round ratios to the bare runs."""
    row = {name: statistics.median(run[name] for run in runs) for name in ("requests_per_second", "p50_ms", "p99_ms")}
    row["errors"] = sum(run["errors"] for run in runs)
    row["ratio_rps_to_bare"] = statistics.median(r["requests_per_second"] / b["requests_per_second"]
                                                 for r, b in zip(runs, bare_runs))
    row["ratio_p99_to_bare"] = statistics.median(r["p99_ms"] / b["p99_ms"] for r, b in zip(runs, bare_runs))
    row["decisions_per_second_per_core"] = row["requests_per_second"] / 2  # one server process: one core
    row["runs"] = runs
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=10)
    parser.add_argument("--connections", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2, help="wrk threads")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds; medians are reported")
    parser.add_argument("--quick", action="store_true", help="3-second runs")
    parser.add_argument("--skip-postgresql", action="store_true")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--unknown-keys", type=int, default=0, metavar="N",
                        help="instead: N requests with random unknown keys on SQLite; the server's memory before and after")
    parser.add_argument("--restart-postgresql", action="store_true",
                        help="instead: restart PostgreSQL (pg_ctl restart -m fast) in the middle of a run")
    args = parser.parse_args()
    if args.quick:
        args.seconds = 3
    if shutil.which("wrk") is None:
        raise SystemExit("benchmarks/serve_load.py needs wrk, which is not installed; install it with "
                         "apt-get install -y wrk (Debian's package).")
    from qlearn.serve import pgtemp

    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "QLEARN_CPU_DEVICES": "1"}
    env.pop("XLA_FLAGS", None)
    if args.unknown_keys:
        return unknown_keys(args, env)
    if args.restart_postgresql:
        return restart_postgresql(args, env)
    # Rewards use each pre-made decision once: enough of them for a run at 8,000 requests/s.
    pool = max(2000, (args.seconds + 1) * 4000 // args.threads)
    load_before = os.getloadavg()[0]
    runs: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory() as folder, contextlib.ExitStack() as stack:
        bare = Path(folder) / "bare_app.py"
        bare.write_text(BARE_APP)
        port = pgtemp.free_port()
        targets = {"bare": (f"http://127.0.0.1:{port}", "none")}
        stack.enter_context(server([sys.executable, "-m", "uvicorn", "bare_app:app", "--port", str(port),
                                    "--log-level", "warning", "--no-access-log", "--app-dir", folder],
                                   env, targets["bare"][0]))
        targets["sqlite"] = stack.enter_context(service(str(Path(folder) / "bench.sqlite"), args, env, pool))[:2]
        if not args.skip_postgresql:
            base = stack.enter_context(pgtemp.temporary_cluster())
            targets["postgresql"] = stack.enter_context(service(pgtemp.new_database(base), args, env, pool))[:2]
        for name, (url, key) in targets.items():  # warm: compile every batch size
            run_wrk(url, key, "bench", pool, 2, args.connections, args.threads, run=0)
        for repeat in range(1, args.repeats + 1):
            for name, (url, key) in targets.items():
                runs.setdefault(name, []).append(
                    run_wrk(url, key, "bench", pool, args.seconds, args.connections, args.threads, run=repeat))
    results = {name: summarize(server_runs, runs["bare"]) for name, server_runs in runs.items()}
    summary = {"seconds": args.seconds, "connections": args.connections, "repeats": args.repeats,
               "cpu_count": os.cpu_count(), "load_average_before": load_before, "load_average_after": os.getloadavg()[0],
               "banditdb_decisions_per_second_per_core": BANDITDB_PER_CORE, "results": results}
    if args.json:
        print(json.dumps(summary, indent=2))
        return
    print(f"wrk, {args.connections} connections, {args.seconds} s x {args.repeats} interleaved rounds (medians), "
          f"half decisions, half rewards; one server process; load average {load_before:.1f} -> "
          f"{summary['load_average_after']:.1f} on {os.cpu_count()} cores")
    print(f"{'server':<12}{'req/s':>10}{'p50 ms':>9}{'p99 ms':>9}{'errors':>8}{'x bare':>8}{'p99 x bare':>12}"
          f"{'decisions/s/core':>18}")
    for name, row in results.items():
        print(f"{name:<12}{row['requests_per_second']:>10,.0f}{row['p50_ms']:>9.2f}{row['p99_ms']:>9.2f}"
              f"{row['errors']:>8}{row['ratio_rps_to_bare']:>8.2f}{row['ratio_p99_to_bare']:>12.2f}"
              f"{row['decisions_per_second_per_core']:>18,.0f}")
    print(f"BanditDB: {BANDITDB_PER_CORE:,.0f} decisions/s per core (10,000/s on 4 cores, its own figure).")


def restart_postgresql(args, env) -> None:
    """A wrk run of `args.seconds` (at least 12) on PostgreSQL, restarted after a third of it:
    the answers by status (2xx or 503, never 500), how long after PostgreSQL was back the server
    answered a decision again, and whether every reward it acknowledged as learned is in the log."""
    import threading

    import httpx

    from qlearn.serve import pgtemp

    seconds = max(args.seconds, 12)
    pool = (seconds + 1) * 4000 // args.threads
    with pgtemp.cluster() as cluster, service(pgtemp.new_database(cluster.url), args, env, pool) as (url, admin, _):
        result = {}
        load = threading.Thread(target=lambda: result.update(
            run_wrk(url, admin, "bench", pool, seconds, args.connections, args.threads, run=1, statuses=True)))
        load.start()
        time.sleep(seconds / 3)
        cluster.restart()  # returns once PostgreSQL accepts connections again
        back = time.monotonic()
        headers = {"Authorization": f"Bearer {admin}"}
        while httpx.post(f"{url}/v1/experiments/bench/decisions", headers=headers, json={}, timeout=30).status_code != 200:
            time.sleep(0.05)
        recovered = time.monotonic() - back
        load.join()
        shown = httpx.get(f"{url}/v1/experiments/bench", headers=headers, timeout=60).json()
    statuses = result.get("statuses", {})
    learned = statuses.get("200 reward learned", 0)
    print(f"wrk {seconds} s, {args.connections} connections, PostgreSQL restarted at {seconds / 3:.0f} s: answers by "
          f"status {statuses} (any 500: {'yes' if '500' in statuses else 'no'}); a decision answered 200 again "
          f"{recovered:.2f} s after PostgreSQL was back; rewards acknowledged as learned {learned:,}, learned "
          f"in the log {shown['rewards_learned']:,} (each acknowledged one is there: "
          f"{'yes' if shown['rewards_learned'] >= learned else 'NO'})")


def rss_mib(pid: int) -> float:
    """The resident memory of process `pid` in MiB (Linux's /proc)."""
    text = Path(f"/proc/{pid}/status").read_text()
    return int(re.search(r"VmRSS:\s+(\d+) kB", text).group(1)) / 1024


def unknown_keys(args, env) -> None:
    """`args.unknown_keys` requests, each with a fresh random key, at 64 connections: the server's
    RSS before (after 2,000 such requests, so allocator pools and caches are warm) and after.
    wrk runs for a fixed time, so the time is sized from a first short run's rate."""
    with tempfile.TemporaryDirectory() as folder:
        script = Path(folder) / "unknown.lua"
        script.write_text(UNKNOWN_KEYS_LUA)

        def run(seconds: float) -> dict:
            done = subprocess.run(["wrk", f"-t{args.threads}", f"-c{args.connections}", f"-d{max(1, round(seconds))}s",
                                   "--latency", "-s", str(script), url], capture_output=True, text=True,
                                  timeout=seconds + 120)
            requests = int(re.search(r"(\d+) requests in", done.stdout).group(1))
            return {**parse_wrk(done.stdout), "requests": requests}

        with service(str(Path(folder) / "bench.sqlite"), args, env, 10) as (url, _admin, pid):
            first = run(2)
            before = rss_mib(pid)
            sent = 0
            while sent < args.unknown_keys:
                rate = max(first["requests_per_second"], 100.0)
                sent += run((args.unknown_keys - sent) / rate)["requests"]
            after = rss_mib(pid)
    print(f"{sent:,} requests with random unknown keys ({first['requests_per_second']:,.0f}/s, all refused: "
          f"non-2xx {first['errors']:,} of the first {first['requests']:,}): server RSS {before:.1f} -> {after:.1f} MiB "
          f"({after - before:+.1f} MiB)")


if __name__ == "__main__":
    main()
