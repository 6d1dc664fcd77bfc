"""The service's core: one database thread that answers decisions and rewards in micro-batches.

Requests put work on a queue and wait; the thread takes everything queued (up to `MAX_BATCH`),
handles it in ONE transaction, commits, and only then answers every request of the batch. So one
fsync and one compiled call serve the whole batch (group commit), and nothing is answered that
is not on disk.

The learned state of every experiment is a function of the database: the rewards learned, in the
order of their `learn_seq`, folded through the strategy's `update`. Each experiment row counts its
learned rewards (`learned`); a transaction that learns locks the row (PostgreSQL; SQLite has one
writer anyway), numbers its rewards after the count and raises it, so the committed sequence has
no gaps and every process replays the same one. Before deciding, a process catches up with the
rewards other processes learned; on start it replays them all.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import dataclasses
import json
import logging
import math
import queue
import threading
import time
import uuid

import numpy as np

from qlearn.serve import key_store
from qlearn.serve.database import Database, first_line, is_outage
from qlearn.serve.experiments import ExperimentConfig, check_reward, context_vector
from qlearn.serve.keys import KeyInfo, Refused, Warming, authorize
from qlearn.serve.learner import BUCKETS, Learner, precompile_elsewhere, settle_heap
from qlearn.serve.schema import migrate

MAX_BATCH = 2048
LARGE_BATCH = 64  # decisions in one request that a micro-batch handles after the rest of its work
KEY_CACHE_SECONDS = 0.5  # a key revoked by another process is refused within this (by this one at once)
KEY_CACHE_SIZE = 4096  # known keys remembered, least recently used dropped first; unknown ones never
DECISION_COLUMNS = ("decision_id", "experiment_id", "time", "arm", "propensity", "served", "context")
REWARD_COLUMNS = ("decision_id", "source", "experiment_id", "value", "time", "learn_seq")
MIN_PROPENSITY = 5e-4  # a Monte Carlo probability of 0 for an arm that was drawn (half of 1 in 1,000 draws)
log = logging.getLogger("qlearn.serve")


def large_batch(kind: str, payload: tuple) -> bool:
    """Whether work is a request of over LARGE_BATCH decisions: a micro-batch handles it after its
    small work, and it waits for its experiment's every padded size (`Service.submit_when_warm`)."""
    return kind == "decide" and len(payload[1]) > LARGE_BATCH


@dataclasses.dataclass
class Runtime:
    """One experiment as this process serves it."""

    id: int
    config: ExperimentConfig
    status: str
    learner: Learner


@dataclasses.dataclass
class Work:
    kind: str  # "decide", "reward" or "call"
    payload: tuple
    future: asyncio.Future | None = None
    result: object = None


class Service:
    """Owns the database thread. `start()` migrates and replays; `stop()` drains and closes.

    Losing the database (PostgreSQL restarted or stopped, an SQLite file made read-only, a full
    disk) never ends the thread: the work of that moment is answered 503 with Retry-After, the
    connection is dropped, and the next work reconnects, no sooner than a backoff that doubles
    from `RETRY_FIRST` to `RETRY_MOST` seconds; meanwhile work is refused at once. Nothing is
    kept in memory that was not committed, and a commit whose answer was lost is found again on
    the database (the learned count, the idempotent decision ids), so nothing acknowledged is lost
    or learned twice.
    """

    RETRY_FIRST, RETRY_MOST = 0.1, 1.6  # seconds between reconnection tries

    def __init__(self, url: str | None, sweep_seconds: float = 1.0, key_cache_seconds: float = KEY_CACHE_SECONDS):
        self.url = url
        self.sweep_seconds = sweep_seconds
        self.key_cache_seconds = key_cache_seconds
        self.queue: queue.Queue = queue.Queue()
        self.runtimes: dict[int, Runtime] = {}
        self.by_name: dict[str, int] = {}
        # hash -> (info, valid until): known keys only, the most recently used KEY_CACHE_SIZE of them
        self.keys: collections.OrderedDict[str, tuple[KeyInfo, float]] = collections.OrderedDict()
        self.counts = {"decisions": {}, "rewards": {}}  # (experiment, arm) -> answered this process
        self.loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._failure: BaseException | None = None
        self.db: Database | None = None
        self.outage: str | None = None  # why the database is unusable now, None while it is connected
        self._started = False  # past start-up: new experiments warm on the worker, not here
        # Two warming threads: one compiles each experiment's smallest size (what its creation and
        # its first requests wait for), the other the larger sizes after it. On one thread a new
        # experiment would wait behind every larger size of the experiments made before it.
        self._warmer = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="qlearn-serve-warm")
        self._filler = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="qlearn-serve-warm-more")
        self._warming: dict[int, concurrent.futures.Future] = {}  # done: the smallest size is ready
        self._filling: dict[int, concurrent.futures.Future] = {}  # done: every size is ready
        # Statistics (posterior draws, intervals) of GET /v1/experiments/{name}, off the database thread.
        self.stats_pool = concurrent.futures.ThreadPoolExecutor(2, thread_name_prefix="qlearn-serve-stats")
        # Monte Carlo propensities of a new posterior (Thompson's), off the database thread.
        self._propensities = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="qlearn-serve-propensities")
        self._refreshing: set[int] = set()  # experiments with a refresh queued and not started
        self._retry_at, self._retry_wait = 0.0, self.RETRY_FIRST

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self, loop: asyncio.AbstractEventLoop | None = None) -> None:
        self.loop = loop
        self._thread = threading.Thread(target=self._run, name="qlearn-serve-db", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._failure is not None:
            raise self._failure

    def stop(self) -> None:
        if self._thread is not None and self._thread.is_alive():
            self.queue.put(None)
            self._thread.join(timeout=30)
        for pool in (self._warmer, self._filler, self.stats_pool, self._propensities):
            pool.shutdown(wait=False, cancel_futures=True)

    # -- warming (a worker thread) ----------------------------------------------------------------
    def warm_later(self, runtime: Runtime) -> concurrent.futures.Future:
        """Compile the runtime's programs on the warming threads (once): the future is done when the
        smallest padded size is ready and it can serve; the larger sizes follow on the second thread,
        so no experiment's first size waits for another's larger ones."""
        future = self._warming.get(runtime.id)
        if future is None:
            future = self._warming[runtime.id] = self._warmer.submit(self._warm, runtime, BUCKETS[:1])
            filled = self._filling[runtime.id] = concurrent.futures.Future()
            future.add_done_callback(lambda _: self._warm_more(runtime, filled))
        return future

    def _warm_more(self, runtime: Runtime, filled: concurrent.futures.Future) -> None:
        try:
            job = self._filler.submit(self._warm, runtime, BUCKETS[1:])
        except RuntimeError:  # shut down meanwhile: the server is stopping, nobody should wait
            filled.set_result(None)
            return
        job.add_done_callback(lambda _: filled.set_result(None))  # `_warm` never raises; cancelled is done too

    @staticmethod
    def _warm(runtime: Runtime, sizes: tuple[int, ...]) -> None:
        try:
            precompile_elsewhere(runtime.config, sizes)  # the compiles themselves, in another process
            runtime.learner.warm(sizes)  # here: tracing, and the programs loaded from the cache
        except Exception:  # it still serves, compiling on first use, rather than never
            log.exception("qlearn serve: warming experiment %s failed; it compiles on first use", runtime.config.name)
            runtime.learner.ready = runtime.learner.ready or BUCKETS

    # -- propensities (a worker thread) -----------------------------------------------------------
    def _keep(self, runtime: Runtime, state, count: int) -> None:
        """Adopt a state that learned `count` more committed rewards; a strategy with Monte Carlo
        propensities serves it once the propensity thread has computed them (`Learner.refresh`)."""
        runtime.learner.keep(state, count)
        if runtime.learner.sampled and runtime.id not in self._refreshing:
            self._refreshing.add(runtime.id)  # at most one queued per experiment: it reads the latest state
            self._propensities.submit(self._refresh_posterior, runtime)

    def _refresh_posterior(self, runtime: Runtime) -> None:
        self._refreshing.discard(runtime.id)  # first: a state kept from now on queues the next refresh
        try:
            runtime.learner.refresh()
        except Exception:  # decisions go on from the previous posterior
            log.exception("qlearn serve: the propensities of experiment %s failed", runtime.config.name)

    async def until_warm(self, name: str, every_size: bool = False) -> None:
        """Wait (without blocking the event loop) until experiment `name` has its programs: for its
        smallest padded size, or with `every_size` for all of them."""
        experiment_id = self.by_name.get(name)
        futures = self._filling if every_size else self._warming
        future = futures.get(experiment_id) if experiment_id is not None else None
        if future is not None:
            await asyncio.wrap_future(future)

    def _refuse_cold(self, runtime: Runtime) -> None:
        """`Warming` for work on an experiment still warming (created by another process a moment ago)."""
        if not runtime.learner.warmed:
            self.warm_later(runtime)
            raise Warming(runtime.config.name)

    def _run(self) -> None:
        try:
            self.db = Database(self.url)
            migrate(self.db)
            preload()
            with self.db.transaction(write=False):
                for runtime in self._refresh(None):
                    runtime.learner.warm()  # every status: paused and stopped ones still learn rewards
            settle_heap()
            self._started = True
        except BaseException as error:  # reported to start()
            self._failure = error
            self._ready.set()
            return
        self._ready.set()
        last_sweep = time.time()
        while True:
            try:
                first = self.queue.get(timeout=self.sweep_seconds)
            except queue.Empty:
                first = ()
            if first is None:
                break
            items = [first] if first != () else []
            while len(items) < MAX_BATCH:
                try:
                    item = self.queue.get_nowait()
                except queue.Empty:
                    break
                if item is None:
                    self.queue.put(None)  # stop after this batch
                    break
                items.append(item)
            if items:
                self._handle(items)
            if time.time() - last_sweep >= self.sweep_seconds:
                last_sweep = time.time()
                if self._connected():
                    self._guard(self._sweep)
        if self.db is not None:
            self.db.close()

    def _guard(self, action, *args):
        try:
            return action(*args)
        except Exception as error:  # the next sweep retries; nothing was committed
            if is_outage(error):
                self._lost(error)
            else:
                log.exception("qlearn serve: %s failed", getattr(action, "__name__", "work"))

    # -- the connection (database thread) ---------------------------------------------------------
    def _connected(self) -> bool:
        """Whether there is a connection now, reconnecting if the backoff allows a try."""
        if self.db is not None:
            return True
        if time.monotonic() < self._retry_at:
            return False
        try:
            self.db = Database(self.url)
        except Exception as error:
            self._lost(error)
            return False
        log.warning("qlearn serve: reconnected to the database (the outage's last error: %s)", self.outage)
        self.outage, self._retry_wait = None, self.RETRY_FIRST
        return True

    def _lost(self, error: BaseException) -> None:
        """Drop the connection after an outage and wait the backoff before the next try."""
        if self.db is not None:
            self.db.close()
            self.db = None
        reason = first_line(error)
        if self.outage is None:  # one line per outage, not one per failed try
            log.warning("qlearn serve: the database is unavailable (%s); reconnecting with backoff", reason)
        self.outage = reason
        self._retry_at = time.monotonic() + self._retry_wait
        self._retry_wait = min(self._retry_wait * 2, self.RETRY_MOST)

    def unavailable(self) -> Refused:
        """The 503 of work met during an outage."""
        wait = max(1, math.ceil(max(self._retry_at - time.monotonic(), 0.0)))
        return Refused(503, f"the database is unavailable now ({self.outage or 'no connection'}); the server "
                            f"reconnects by itself, retry in {wait} s.", {"Retry-After": str(wait)})

    # -- submitting (event loop side) -------------------------------------------------------------
    async def submit(self, kind: str, *payload):
        future = asyncio.get_running_loop().create_future()
        self.queue.put(Work(kind, payload, future))
        return await future

    async def submit_when_warm(self, kind: str, *payload):
        """`submit`, but work that met an experiment still warming here (one another process just
        created) waits for its programs, then goes again: the request waits, no thread does.

        A batch of over LARGE_BATCH decisions first waits for its experiment's larger sizes (a new
        experiment's compile on the second warming thread): drawn at the smallest size, its 1,000
        one-decision calls took 160 ms of the database thread, and every other request waited."""
        large = large_batch(kind, payload)
        if large:
            await self.until_warm(payload[0], every_size=True)
        try:
            return await self.submit(kind, *payload)
        except Warming as cold:
            await self.until_warm(cold.experiment, every_size=large)
            return await self.submit(kind, *payload)

    async def key_info(self, key_hash: str) -> KeyInfo | None:
        """The key's row, cached for `key_cache_seconds` (known keys only, a bounded LRU), so a key
        revoked by another process is refused within that window and one revoked here at once."""
        cached = self.keys.get(key_hash)
        if cached is not None and cached[1] > time.monotonic():
            self.keys.move_to_end(key_hash)
            return cached[0]
        info = await self.submit("call", key_store.find_key, key_hash)
        if info is None:
            self.keys.pop(key_hash, None)
        else:
            self.keys[key_hash] = (info, time.monotonic() + self.key_cache_seconds)
            self.keys.move_to_end(key_hash)
            while len(self.keys) > KEY_CACHE_SIZE:
                self.keys.popitem(last=False)
        return info

    def warming(self) -> list[str]:
        """The active experiments whose programs are not compiled yet."""
        return sorted(r.config.name for r in list(self.runtimes.values())
                      if r.status == "active" and not r.learner.warmed)

    def forget_key(self, key_hash: str) -> None:
        """Drop a revoked key from the cache (called on the database thread; a dict pop is atomic)."""
        self.keys.pop(key_hash, None)

    # -- the batch (database thread) --------------------------------------------------------------
    def _handle(self, items: list[Work]) -> None:
        """Handle a micro-batch: its small work first, committed and answered, then any large
        batch of decisions (over LARGE_BATCH), so a lone decision queued beside another client's
        1,000 waits for one commit, not for their draws and rows too."""
        large = {id(w) for w in items if large_batch(w.kind, w.payload)}
        if large and len(large) < len(items):
            self._handle_group([w for w in items if id(w) not in large])
            items = [w for w in items if id(w) in large]
        self._handle_group(items)

    def _handle_group(self, items: list[Work]) -> None:
        batch = [w for w in items if w.kind in ("decide", "reward")]
        calls = [w for w in items if w.kind == "call"]
        if batch:
            if not self._connected():
                for work in batch:
                    work.result = self.unavailable()
            else:
                try:
                    kept = self._batch([w for w in batch if w.kind == "reward"],
                                       [w for w in batch if w.kind == "decide"])
                    for runtime, state, count in kept:
                        self._keep(runtime, state, count)
                except Exception as error:
                    if is_outage(error):
                        self._lost(error)
                        error = self.unavailable()
                    for work in batch:  # anything else is the request's 500, logged with its request id
                        work.result = error
        for work in calls:
            if not self._connected():
                work.result = self.unavailable()
                continue
            try:
                function, *args = work.payload
                with self.db.transaction():
                    work.result = function(self.db, self, *args)
            except Exception as error:
                if is_outage(error):
                    self._lost(error)
                    error = self.unavailable()
                work.result = error
        self._answer(items)

    def _answer(self, items: list[Work]) -> None:
        def resolve():
            for work in items:
                if work.future is None or work.future.done():
                    continue
                if isinstance(work.result, BaseException):
                    work.future.set_exception(work.result)
                else:
                    work.future.set_result(work.result)
        if self.loop is not None:
            self.loop.call_soon_threadsafe(resolve)

    def _batch(self, rewards: list[Work], decisions: list[Work]):
        """Rewards, then decisions, in one transaction; returns the states to keep after commit."""
        kept = []
        with self.db.transaction():
            if rewards:
                kept += self._rewards(rewards)
            if decisions:
                # The rewards above are not kept yet: the experiment rows already count them, so
                # catching up on those experiments now would learn them twice.
                self._decisions(decisions, learning={runtime.id for runtime, _, _ in kept})
        return kept

    # -- experiments and catching up --------------------------------------------------------------
    def _experiment_rows(self, column: str, values, lock: bool = False) -> list[tuple]:
        if not values:
            return []
        condition, params = self.db.where_in(column, values)
        return self.db.query(f"SELECT id, name, config, status, learned FROM experiments WHERE {condition}"
                             f"{self.db.row_lock() if lock else ''}", params)

    def _refresh(self, ids=None, names=None, skip=frozenset(), lock: bool = False) -> list[Runtime]:
        """Load new experiments, their status and any rewards other processes learned; with `lock`,
        the rows of `ids` are held until the transaction ends (read and locked in one statement)."""
        if ids is None and names is None:
            rows = self.db.query("SELECT id, name, config, status, learned FROM experiments")
        elif ids is not None:
            ids = sorted(set(ids))
            rows = self._experiment_rows("id", ids, lock)
        else:
            names = sorted(set(names))
            rows = self._experiment_rows("name", names)
        found = []
        for experiment_id, name, config, status, learned in rows:
            runtime = self.runtimes.get(experiment_id)
            if runtime is None:
                runtime = Runtime(experiment_id, ExperimentConfig.from_json(config), status,
                                  Learner(ExperimentConfig.from_json(config)))
                self.runtimes[experiment_id] = runtime
                self.by_name[name] = experiment_id
            runtime.status = status
            if self._started and not runtime.learner.warmed:
                self.warm_later(runtime)  # caught up once warm: learning here would compile here
            elif learned > runtime.learner.learned and experiment_id not in skip:
                self._catch_up(runtime, learned)
            found.append(runtime)
        return found

    def _catch_up(self, runtime: Runtime, learned: int) -> None:
        rows = self.db.query(
            "SELECT d.arm, r.value, d.context FROM rewards r JOIN decisions d ON d.decision_id = r.decision_id "
            "WHERE r.experiment_id = ? AND r.learn_seq > ? AND r.learn_seq <= ? ORDER BY r.learn_seq",
            (runtime.id, runtime.learner.learned, learned))
        if len(rows) != learned - runtime.learner.learned:
            raise RuntimeError(f"experiment {runtime.config.name}: {len(rows)} rewards found for "
                               f"{learned - runtime.learner.learned} learned")
        arms = np.array([r[0] for r in rows], np.int32)
        values = np.array([r[1] for r in rows], np.float32)
        contexts = _contexts(runtime, [r[2] for r in rows])
        self._keep(runtime, runtime.learner.learned_state(arms, values, contexts), len(rows))

    # -- rewards ----------------------------------------------------------------------------------
    def _rewards(self, works: list[Work]):
        now = time.time()
        ids = sorted({w.payload[1] for w in works})
        condition, params = self.db.where_in("decision_id", ids)
        decided = {row[0]: row for row in self.db.query(
            f"SELECT decision_id, experiment_id, arm, time, context FROM decisions WHERE {condition}", params)}
        experiment_ids = sorted({row[1] for row in decided.values()})
        runtimes = {r.id: r for r in self._refresh(experiment_ids, lock=True)}
        existing = {}
        for decision_id, source, value, seq in self.db.query(
                f"SELECT decision_id, source, value, learn_seq FROM rewards WHERE {condition}", params):
            existing[(decision_id, source)] = (value, seq)
        learning = {i: [] for i in experiment_ids}  # experiment -> [(decision row, value)]
        inserts = []
        for work in works:
            key_info, decision_id, value = work.payload
            try:
                work.result = self._one_reward(key_info, decision_id, value, decided, runtimes, existing, learning,
                                               inserts, now)
            except Refused as refusal:
                work.result = refusal
        kept = []
        for experiment_id, rows in learning.items():
            if not rows:
                continue
            runtime = runtimes[experiment_id]
            start = runtime.learner.learned
            for offset, (row, _value, insert) in enumerate(rows):
                insert[5] = start + offset + 1  # learn_seq, in the order the state learns them
            self.db.execute("UPDATE experiments SET learned = ? WHERE id = ?", (start + len(rows), experiment_id))
            arms = np.array([row[2] for row, _, _ in rows], np.int32)
            values = np.array([v for _, v, _ in rows], np.float32)
            contexts = _contexts(runtime, [row[4] for row, _, _ in rows])
            kept.append((runtime, runtime.learner.learned_state(arms, values, contexts), len(rows)))
        self.db.insert_rows("rewards", REWARD_COLUMNS, [tuple(i) for i in inserts])
        for work in works:
            if isinstance(work.result, dict):
                arm = work.result.pop("_arm")
                if not work.result["duplicate"]:
                    key = (work.result["experiment"], arm)
                    self.counts["rewards"][key] = self.counts["rewards"].get(key, 0) + 1
        return kept

    def _one_reward(self, key_info, decision_id, value, decided, runtimes, existing, learning, inserts, now):
        row = decided.get(decision_id)
        if row is None:
            raise Refused(404, f"there is no decision {decision_id!r}; reward the decision_id a decision returned.")
        runtime = runtimes[row[1]]
        config = runtime.config
        authorize(key_info, "writer", config.name)
        self._refuse_cold(runtime)
        value = check_reward(value, config.reward_kind, config.reward_range)
        answer = {"decision_id": decision_id, "experiment": config.name, "value": value,
                  "arm": config.arms[row[2]], "_arm": config.arms[row[2]]}
        previous = existing.get((decision_id, "client"))
        if previous is not None:
            if previous[0] != value:
                raise Refused(409, f"decision {decision_id!r} was already rewarded {previous[0]:g}; a different "
                                   f"value ({value:g}) is refused.")
            return {**answer, "learned": previous[1] is not None, "duplicate": True,
                    "note": "this reward was already reported; it counts once."}
        late_by = now - row[3] - config.reward_wait_seconds
        defaulted = (decision_id, "default") in existing
        insert = [decision_id, "client", row[1], value, now, None]
        inserts.append(insert)
        existing[(decision_id, "client")] = (value, None if (late_by > 0 or defaulted) else -1)
        if late_by > 0 or defaulted:
            note = (f"this reward came {now - row[3]:.1f} s after its decision, past the wait of "
                    f"{config.reward_wait_seconds:g} s: stored, not learned from")
            if defaulted:
                note += f" (the default reward {config.default_reward:g} was learned instead)"
            return {**answer, "learned": False, "duplicate": False, "note": note + "."}
        learning[row[1]].append((row, value, insert))
        return {**answer, "learned": True, "duplicate": False, "note": "learned."}

    # -- decisions --------------------------------------------------------------------------------
    def _decisions(self, works: list[Work], learning=frozenset()) -> None:
        now = time.time()
        names = {w.payload[0] for w in works}
        runtimes = {r.config.name: r for r in self._refresh(names=names, skip=learning)}
        given = sorted({d for w in works for d, _ in w.payload[1] if d is not None})
        stored = self._stored_decisions(given)
        fresh: dict[int, list] = {}  # experiment id -> [(work, slot, decision_id, vector, twins)]
        seen: dict[str, tuple[int, list]] = {}  # a client id new in this batch -> (experiment, its twins)
        for work in works:
            name, requests = work.payload
            runtime = runtimes.get(name)
            try:
                if runtime is None:
                    raise Refused(404, f"there is no experiment named {name!r}; create it first (POST /v1/experiments).")
                if runtime.status != "active":
                    raise Refused(409, not_deciding(name, runtime.status))
                self._refuse_cold(runtime)
                vectors = []
                for index, (decision_id, context) in enumerate(requests):
                    try:
                        vectors.append(context_vector(runtime.config, context))
                    except Refused as refusal:
                        where = f"decision {index}: " if len(requests) > 1 else ""
                        raise Refused(refusal.status, where + str(refusal)) from None
                    owner = stored[decision_id][1] if decision_id in stored else seen.get(decision_id, (runtime.id,))[0]
                    if owner != runtime.id:
                        raise Refused(409, f"decision_id {decision_id!r} already belongs to another experiment; "
                                           f"choose a new one.")
            except Refused as refusal:
                work.result = refusal
                continue
            work.result = [None] * len(requests)
            for slot, ((decision_id, _), vector) in enumerate(zip(requests, vectors)):
                if decision_id in stored:
                    work.result[slot] = _decision_answer(runtime, stored[decision_id])
                elif decision_id is not None and decision_id in seen:  # the same id twice in one batch
                    seen[decision_id][1].append((work, slot))
                else:
                    twins = []
                    if decision_id is not None:
                        seen[decision_id] = (runtime.id, twins)
                    fresh.setdefault(runtime.id, []).append([work, slot, decision_id, vector, twins])
        for experiment_id, pending in fresh.items():
            self._draw(self.runtimes[experiment_id], pending, now)

    def _stored_decisions(self, ids) -> dict:
        if not ids:
            return {}
        condition, params = self.db.where_in("decision_id", ids)
        rows = self.db.query(f"SELECT decision_id, experiment_id, time, arm, propensity, served FROM decisions "
                             f"WHERE {condition}", params)
        return {row[0]: row for row in rows}

    def _draw(self, runtime: Runtime, pending: list, now: float) -> None:
        """Draw arms for the new decisions of one experiment, store them and fill in the answers."""
        n = len(pending)
        vectors = np.array([p[3] for p in pending], np.float64).reshape(n, len(runtime.config.features))
        arms, probs, policy = runtime.learner.decide(vectors, n)
        rows = []
        for (work, slot, decision_id, vector, _), arm, p in zip(pending, arms, probs):
            decision_id = decision_id if decision_id is not None else uuid.uuid4().hex
            context = json.dumps(vector) if runtime.config.features else None
            rows.append((decision_id, runtime.id, now, int(arm), max(float(p[arm]), MIN_PROPENSITY), policy, context))
        self.db.insert_rows("decisions", DECISION_COLUMNS, rows, "ON CONFLICT (decision_id) DO NOTHING")
        # Another server may have stored a client's id first: the database's row is the answer.
        truth = self._stored_decisions([row[0] for row, p in zip(rows, pending) if p[2] is not None])
        mine = {row[0] for row in rows if row[0] not in truth or tuple(truth[row[0]][1:6]) == row[1:6]}
        totals = np.zeros(runtime.config.n_arms)
        intended = np.zeros(runtime.config.n_arms)
        for row, p in zip(rows, probs):
            if row[0] in mine:
                totals[row[3]] += 1
                intended += p
        self.db.executemany("UPDATE arm_totals SET decisions = decisions + ?, intended = intended + ? "
                            "WHERE experiment_id = ? AND arm = ?",
                            [(int(totals[a]), float(intended[a]), runtime.id, a)
                             for a in range(runtime.config.n_arms) if totals[a] or intended[a]])
        for (work, slot, decision_id, _, twins), row in zip(pending, rows):
            final = truth.get(row[0], row[:6]) if decision_id is not None else row[:6]
            if final[1] != runtime.id:
                work.result = Refused(409, f"decision_id {decision_id!r} already belongs to another experiment.")
                continue
            answer = _decision_answer(runtime, final)
            if not isinstance(work.result, Refused):
                work.result[slot] = answer
            for twin_work, twin_slot in twins:
                if not isinstance(twin_work.result, Refused):
                    twin_work.result[twin_slot] = answer
            if row[0] in mine:
                key = (runtime.config.name, answer["arm"])
                self.counts["decisions"][key] = self.counts["decisions"].get(key, 0) + 1

    # -- default rewards --------------------------------------------------------------------------
    def _sweep(self) -> None:
        """Learn the default reward of every decision still unrewarded at the end of its wait."""
        due = [r for r in self.runtimes.values() if r.config.default_reward is not None and r.learner.warmed]
        if not due:
            with self.db.transaction(write=False):
                self._refresh(None)  # notice experiments other processes created
            return
        kept = []
        now = time.time()
        with self.db.transaction():
            runtimes = self._refresh([r.id for r in due], lock=True)
            for runtime in runtimes:
                if runtime.config.default_reward is None:
                    continue
                (since,), = self.db.query("SELECT swept_until FROM experiments WHERE id = ?", (runtime.id,))
                cutoff = now - runtime.config.reward_wait_seconds
                if cutoff <= since:
                    continue
                rows = self.db.query(
                    "SELECT d.decision_id, d.experiment_id, d.arm, d.time, d.context FROM decisions d "
                    "WHERE d.experiment_id = ? AND d.time >= ? AND d.time < ? AND NOT EXISTS "
                    "(SELECT 1 FROM rewards r WHERE r.decision_id = d.decision_id) ORDER BY d.time, d.decision_id",
                    (runtime.id, since, cutoff))
                start, value = runtime.learner.learned, runtime.config.default_reward
                defaults = [(row[0], "default", runtime.id, value, now, start + i + 1) for i, row in enumerate(rows)]
                self.db.insert_rows("rewards", REWARD_COLUMNS, defaults)
                self.db.execute("UPDATE experiments SET swept_until = ?, learned = ? WHERE id = ?",
                                (cutoff, start + len(rows), runtime.id))
                if rows:
                    arms = np.array([row[2] for row in rows], np.int32)
                    contexts = _contexts(runtime, [row[4] for row in rows])
                    kept.append((runtime, runtime.learner.learned_state(arms, np.full(len(rows), value, np.float32),
                                                                         contexts), len(rows)))
        for runtime, state, count in kept:
            self._keep(runtime, state, count)


def not_deciding(name: str, status: str) -> str:
    """The refusal of a decision on a paused or stopped experiment (only a paused one resumes)."""
    if status == "paused":
        return f"experiment {name!r} is paused; resume it (POST /v1/experiments/{name}/resume) to decide again."
    return (f"experiment {name!r} is stopped for good (a stopped experiment cannot be resumed); its log and "
            f"report stay readable: create a new experiment to decide again.")


def preload() -> None:
    """Import, before the server listens, what answering imports on first use (the statistics'
    scipy, the A/B module's Wilson interval, the strategies a new experiment names): a first
    request must not wait seconds for an import."""
    import scipy.stats  # noqa: F401

    import qlearn.bandits.abtest  # noqa: F401
    import qlearn.bandits.contextual  # noqa: F401  (creating an experiment parses its strategy)
    import qlearn.bandits.strategies  # noqa: F401


def _contexts(runtime: Runtime, texts) -> np.ndarray | None:
    if not runtime.learner.width:
        return None
    return np.array([json.loads(t) for t in texts], np.float64).reshape(len(texts), len(runtime.config.features))


def _decision_answer(runtime: Runtime, row) -> dict:
    decision_id, _experiment_id, when, arm, propensity, served = row[:6]
    return {"decision_id": decision_id, "experiment": runtime.config.name, "arm": runtime.config.arms[arm],
            "arm_index": int(arm), "propensity": float(propensity), "time": float(when), "served_by": served}
