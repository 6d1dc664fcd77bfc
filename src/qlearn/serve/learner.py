"""The served state of one experiment, advanced by the bandit floor's own functions.

A `Learner` holds a strategy's state and answers two batched calls, each one compiled program:

- `decide(contexts, policy)`: n arms drawn by the strategy's `select` (`select_many` over n
  copies of one state without a context: Thompson's one [n, A] posterior draw; one key per
  context with one) and the [n, A] probabilities that policy gave every arm (the propensities
  offline evaluation needs).
- `learned(arms, rewards, contexts)`: the state after the strategy's `update` on each reward in
  order (a `lax.scan`), returned without being kept, so the caller keeps it only once the
  rewards are committed.

Without a context, decisions are drawn from a `Posterior`: a state, the rewards it learned and
the probabilities it gives every arm, which every decision drawn from it logs. A strategy whose
probabilities are exact (greedy, UCB, ...) makes its posterior from the latest state when it next
decides. One whose probabilities are a Monte Carlo estimate (the Thompson family: PROBS_SAMPLES
posterior draws of every arm, about 10^6 numbers at 1,000 arms) has them computed by `refresh` on
the service's propensity thread after rewards are kept: until that is done, decisions are still
drawn from the previous posterior and log its probabilities, so a logged propensity is always
the one of the posterior its draw came from, and a decision costs one draw per arm.

Batches are padded to a few fixed sizes (`BUCKETS`), compiled by `warm` on a worker thread: the
experiment takes traffic once the smallest is ready, and a batch uses only the sizes compiled so
far (in chunks), so no request ever waits for a compile; qlearn's compilation cache (`qlearn.cache`, configured when `qlearn`
is imported) keeps them on disk, so a restarted or second server loads them instead. One compiled call costs about 50-200 us of dispatch here; the service
shares it among every request of a micro-batch.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import secrets

import jax
import jax.numpy as jnp
import numpy as np

from qlearn.serve.experiments import ExperimentConfig

# Padded batch sizes. Under load a micro-batch holds tens of decisions or rewards: padded to 1024
# they cost 1,024 posterior draws (Thompson) or scan steps each, so the sizes step by 4x; a lone
# decision (the common case off peak) is its own size: padded to 16 it drew 16 x A numbers.
BUCKETS = (1, 16, 64, 256, 1024)
POLICIES = ("strategy", "uniform", "baseline")


def chunks(n: int, ready: tuple[int, ...]) -> list[tuple[int, int, int]]:
    """(start, count, padded size) of each compiled call that n items take, using only the
    padded sizes in `ready` (those compiled so far): chunks of the largest one, each padded to the
    smallest ready size that holds it. So a batch never waits for a size still compiling."""
    top = max(ready)
    plan = []
    for start in range(0, n, top):
        count = min(top, n - start)
        plan.append((start, count, min(size for size in ready if size >= count)))
    return plan


def settle_heap() -> None:
    """Move every object alive now (the imported libraries, the compiled programs) out of the
    garbage collector's sight (`gc.freeze`).

    A server's heap is mostly JAX, FastAPI and pydantic, hundreds of thousands of objects that live
    as long as the process; each full collection walked them all, a pause of about 0.25 s every
    few seconds under load that set the p99 latency. Frozen, they are never walked again; what
    requests allocate is still collected as before. Called after start-up and after an
    experiment's programs are compiled."""
    gc.collect()
    gc.freeze()


def with_min_weight(arms, probs, min_weight: float, uniforms, uniform_arms) -> tuple[np.ndarray, np.ndarray]:
    """The strategy's draws mixed with a uniform draw so that every arm gets at least `min_weight`.

    With A arms, each decision takes a uniformly drawn arm with probability A * min_weight (its
    uniform in [0, 1) below that), else the strategy's arm, so an arm the strategy gave p is served
    with (1 - A * min_weight) p + min_weight (GrowthBook's minimum weight per arm).

    Args: arms [n] the strategy's arms; probs [n, A] its probabilities; uniforms [n] in [0, 1);
        uniform_arms [n] arms drawn uniformly. Returns the served arms [n] and probabilities [n, A].
    """
    share = min_weight * probs.shape[-1]
    served = np.where(np.asarray(uniforms) < share, uniform_arms, arms)
    return served, (1.0 - share) * probs + min_weight


def strategy_of(spec: str, contextual: bool):
    """The floor's strategy object for a spec."""
    from qlearn.bandits import contextual as contextual_lib
    from qlearn.bandits import strategies

    return contextual_lib.parse(spec) if contextual else strategies.parse(spec)


@functools.lru_cache(maxsize=None)
def _programs(spec: str, contextual: bool):
    """(select, probs, learn) compiled for one strategy spec; jax caches each padded shape.

    select -> [n] arms, one key each; probs -> [n, A] for a contextual strategy, else [A] (the
    same for every decision drawn from one state at one step).
    """
    strategy = strategy_of(spec, contextual)

    def select(state, key, counter, t, contexts):
        key = jax.random.fold_in(key, counter)
        if contextual:
            keys = jax.random.split(key, contexts.shape[0])
            return jax.vmap(strategy.select, (None, 0, 0, None))(state, contexts, keys, t)
        # n decisions from one state, as n runs' states: Thompson draws them as one [n, A] block.
        states = jax.tree.map(lambda leaf: jnp.broadcast_to(leaf, (contexts.shape[0], *jnp.shape(leaf))), state)
        return strategy.select_many(states, key, t)

    def probs(state, key, counter, t, contexts):
        key = jax.random.fold_in(key, -counter)
        if contextual:
            keys = jax.random.split(key, contexts.shape[0])
            return jax.vmap(strategy.probs, (None, 0, None, 0))(state, contexts, t, keys)
        return strategy.probs(state, t, key)

    def learn(state, arms, rewards, contexts, mask):
        def one(state, item):
            arm, reward, x, keep = item
            new = strategy.update(state, x, arm, reward) if contextual else strategy.update(state, arm, reward)
            return jax.tree.map(lambda a, b: jnp.where(keep, a, b), new, state), None

        return jax.lax.scan(one, state, (arms, rewards, contexts, mask))[0]

    return jax.jit(select), jax.jit(probs), jax.jit(learn)


@functools.lru_cache(maxsize=None)
def _uniform_program():
    """decide of the floor's `random` strategy (the A/B split and the burn-in)."""
    from qlearn.bandits import strategies

    uniform = strategies.random()

    def decide(state, key, counter, contexts):
        keys = jax.random.split(jax.random.fold_in(key, counter), contexts.shape[0])
        arms = jax.vmap(uniform.select, (None, 0, None))(state, keys, 0)
        return arms, jnp.broadcast_to(uniform.probs(state, 0), (contexts.shape[0], state.counts.shape[-1]))

    return jax.jit(decide)


PRECOMPILE_TIMEOUT = 600.0  # seconds the compiling child process may take
_COMPILED: set = set()  # the program sets `warm` compiled in this process (`_program_set`)


def _program_set(config: ExperimentConfig, size: int) -> tuple:
    """What decides which programs an experiment's `warm` compiles at one padded size."""
    return (config.strategy, config.contextual, config.n_arms, len(config.features), config.mode,
            config.burn_in > 0, size)


def precompile_elsewhere(config: ExperimentConfig, sizes: tuple[int, ...]) -> bool:
    """Compile the experiment's programs at `sizes` in a child process, which leaves them in the
    persistent compilation cache; True if it did. The server's own `warm` then only traces them and
    loads them from the cache (Thompson sampling's 1,024-draw select: 0.4 s instead of 8 s).

    Why a process: XLA's compile releases the GIL, but on a busy machine its CPU time and the
    tracing around it still delayed answers by hundreds of milliseconds; a child process has its
    own GIL. Without a writable cache (QLEARN_NO_CACHE, a read-only home) it does nothing, and
    `warm` compiles here on its thread as before."""
    import os
    import subprocess
    import sys

    from jax._src import config as jax_config

    sizes = tuple(size for size in sizes if _program_set(config, size) not in _COMPILED)
    if not sizes:
        return True  # this process has them already (another experiment of the same shape)
    if jax_config.compilation_cache_dir.value is None:
        return False
    # The child runs at the lowest CPU priority: on a machine with few cores its compile must take
    # only what the serving process leaves, never the time its answers need.
    code = ("import os, sys\nos.nice(19)\nfrom qlearn.serve.experiments import ExperimentConfig\n"
            "from qlearn.serve.learner import Learner\n"
            f"Learner(ExperimentConfig.from_json(sys.stdin.read())).warm({tuple(sizes)!r})\n")
    try:
        done = subprocess.run([sys.executable, "-c", code], input=config.to_json(), text=True, capture_output=True,
                              timeout=PRECOMPILE_TIMEOUT, env=os.environ.copy())
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


@dataclasses.dataclass(frozen=True)
class Posterior:
    """What non-contextual decisions are drawn from: a state, the rewards folded into it (the t
    the strategy reads) and the probabilities [A] (float64) it gives each arm, which is what every
    decision drawn from it logs as its propensity."""

    state: object
    learned: int
    probs: np.ndarray


class Learner:
    """One experiment's strategy state; `learned` counts the rewards folded into it."""

    def __init__(self, config: ExperimentConfig, seed: int | None = None):
        self.config = config
        self.contextual = config.contextual
        self.strategy = strategy_of(config.strategy, self.contextual)
        # A contextual model reads the features and a constant 1 (its intercept), as offline evaluation does.
        self.width = len(config.features) + 1 if self.contextual else 0
        # The state and key are made on first use (`warm`, on the warming thread): a new shape's
        # init runs eager JAX operations, each compiled once, about a second the serving thread
        # must not spend.
        self._state, self._key = None, None  # _state: (state, learned), see `current`
        self._uniform_state = None  # the `random` strategy's state (it reads only the arm count)
        self.seed = secrets.randbits(63) if seed is None else seed
        self.rng = np.random.default_rng(self.seed)  # the host's draws (the minimum weight's mixing)
        self.calls = 0
        # The posterior non-contextual decisions are drawn from (None: made on first use). With
        # Monte Carlo probabilities only `warm` and `refresh` make it, off the answering thread.
        self.posterior: Posterior | None = None
        self.sampled = not self.contextual and getattr(self.strategy, "probs_sampled", False)
        self.ready: tuple[int, ...] = ()  # the padded sizes `warm` compiled (empty: compile on first use)

    @property
    def state(self):
        """The strategy's state (a pytree), made on first use."""
        return self.current()[0]

    def current(self) -> tuple:
        """(state, learned): the latest state and its count of rewards, one consistent pair (`keep`
        replaces both in one assignment, so another thread never reads a state with another's count)."""
        if self._state is None:
            state = (self.strategy.init(self.config.n_arms, self.width) if self.contextual
                     else self.strategy.init(self.config.n_arms))
            self._state = (state, 0)
        return self._state

    @property
    def learned(self) -> int:
        """The rewards folded into the latest state."""
        return 0 if self._state is None else self._state[1]

    @property
    def key(self):
        """The experiment's JAX key (decisions fold their call counter into it), made on first use."""
        if self._key is None:
            self._key = jax.random.key(self.seed)
        return self._key

    def policy(self) -> str:
        """Which policy serves now: the mode, then the burn-in."""
        if self.config.mode == "apprentice":
            return "baseline"
        if self.config.mode == "ab" or self.learned < self.config.burn_in:
            return "uniform"
        return "strategy"

    def _matrix(self, contexts, n: int, size: int) -> np.ndarray:
        """[size, width] float32 contexts (with the intercept column), zero-padded past n."""
        matrix = np.zeros((size, self.width), np.float32)
        if self.width and n:
            matrix[:n, :-1] = np.asarray(contexts, np.float32).reshape(n, -1)
            matrix[:n, -1] = 1.0
        return matrix

    def decide(self, contexts, n: int) -> tuple[np.ndarray, np.ndarray, str]:
        """n arms [n] int, the probabilities [n, A] the serving policy gave every arm, and the policy."""
        policy = self.policy()
        if policy == "baseline":
            probs = np.zeros((n, self.config.n_arms))
            probs[:, self.config.arm_index(self.config.baseline)] = 1.0
            return np.full(n, self.config.arm_index(self.config.baseline)), probs, policy
        arms, probs = [], []
        for start, count, size in chunks(n, self.ready or BUCKETS):
            matrix = self._matrix(contexts[start:start + count] if self.width else None, count, size)
            self.calls += 1
            if policy == "uniform":
                chosen, p = _uniform_program()(self._arm_counts(), self.key, self.calls, matrix)
            else:
                chosen, p = self._strategy_decide(matrix, count)
            arms.append(np.asarray(chosen)[:count])
            probs.append(np.asarray(p, np.float64)[:count])
        arms, probs = np.concatenate(arms), np.concatenate(probs)
        if policy == "strategy" and self.config.min_weight > 0:
            arms, probs = with_min_weight(arms, probs, self.config.min_weight, self.rng.random(n),
                                          self.rng.integers(0, self.config.n_arms, n))
        return arms, probs, policy

    def _strategy_decide(self, matrix, count):
        select, probs, _ = _programs(self.config.strategy, self.contextual)
        if self.contextual:
            state, learned = self.current()
            return (select(state, self.key, self.calls, learned, matrix),
                    probs(state, self.key, self.calls, learned, matrix))
        posterior = self.serving()
        chosen = select(posterior.state, self.key, self.calls, posterior.learned, matrix)
        return chosen, np.broadcast_to(posterior.probs, (count, self.config.n_arms))

    def serving(self) -> Posterior:
        """The posterior decisions are drawn from now: the latest state's for exact probabilities;
        with Monte Carlo ones the last `refresh` made (the latest state's only when none was made)."""
        posterior = self.posterior
        if posterior is None or (not self.sampled and posterior.learned != self.learned):
            posterior = self.posterior = self._posterior_of(*self.current())
        return posterior

    def refresh(self) -> bool:
        """Make the latest state the served posterior, computing its probabilities (on the
        service's propensity thread: Thompson's PROBS_SAMPLES x A posterior draws); True if it did."""
        state, learned = self.current()
        if self.posterior is not None and self.posterior.learned >= learned:
            return False
        self.posterior = self._posterior_of(state, learned)  # one assignment: the database thread reads it
        return True

    def _posterior_of(self, state, learned: int) -> Posterior:
        # The probabilities depend on the state and t only: one program, which ignores the
        # contexts (always given the smallest padded shape), keyed by the state's count.
        probs = _programs(self.config.strategy, self.contextual)[1]
        matrix = self._matrix(None, 0, BUCKETS[0])
        return Posterior(state, learned, np.asarray(probs(state, self.key, learned, learned, matrix), np.float64))

    def _arm_counts(self):
        if self._uniform_state is None:
            from qlearn.bandits import strategies

            self._uniform_state = strategies.random().init(self.config.n_arms)
        return self._uniform_state

    def learned_state(self, arms, rewards, contexts):
        """The state after updating on each (arm, reward[, context]) in order; not kept."""
        state = self.state
        learn = _programs(self.config.strategy, self.contextual)[2]
        for start, count, size in chunks(len(arms), self.ready or BUCKETS):
            padded_arms = np.zeros(size, np.int32)
            padded_arms[:count] = arms[start:start + count]
            padded_rewards = np.zeros(size, np.float32)
            padded_rewards[:count] = rewards[start:start + count]
            matrix = self._matrix(contexts[start:start + count] if self.width else None, count, size)
            state = learn(state, padded_arms, padded_rewards, matrix, np.arange(size) < count)
        return state

    def keep(self, state, count: int) -> None:
        """Adopt a state that has learned `count` more rewards (after they are committed)."""
        self._state = (state, self.learned + count)

    @property
    def warmed(self) -> bool:
        """Whether it may serve: its programs are compiled for at least the smallest padded size."""
        return bool(self.ready)

    def warm(self, sizes: tuple[int, ...] = BUCKETS) -> None:
        """Compile every program the experiment runs at each padded size in `sizes` (on a worker
        thread: `Service.warm_later`), and from then on use them. Reads the state, changes nothing
        else, so it may run while the database thread serves this and other experiments."""
        select, probs, learn = _programs(self.config.strategy, self.contextual)
        state, t = self.current()
        uniform = self.config.mode == "ab" or self.config.burn_in > 0
        for size in sizes:
            matrix = self._matrix(None, 0, size)
            jax.block_until_ready(learn(state, np.zeros(size, np.int32), np.zeros(size, np.float32), matrix,
                                        np.zeros(size, bool)))
            if uniform:
                jax.block_until_ready(_uniform_program()(self._arm_counts(), self.key, 0, matrix))
            if self.config.mode == "bandit":
                jax.block_until_ready(select(state, self.key, 0, t, matrix))
                if self.contextual:
                    jax.block_until_ready(probs(state, self.key, 0, t, matrix))
                elif size == BUCKETS[0]:
                    self.refresh()  # the first posterior, before the experiment takes traffic
            self.ready = tuple(sorted({*self.ready, size}))  # one assignment: the database thread reads it
            _COMPILED.add(_program_set(self.config, size))
        # The compiles' objects live as long as the process: out of the collector's sight, as at
        # start-up (`settle_heap`), but without its full collection, which would pause every thread.
        gc.freeze()

    def arm_counts(self) -> dict | None:
        """{counts, sums} per arm as the learned state holds them (strategies with per-arm counts
        only; None before the state is made, which is never done here)."""
        counts = getattr(self._state[0], "counts", None) if self._state is not None else None
        if counts is None or np.ndim(counts) != 1:
            return None
        return {"counts": np.asarray(counts, np.float64).tolist(), "sums": np.asarray(self.state.sums, np.float64).tolist()}
