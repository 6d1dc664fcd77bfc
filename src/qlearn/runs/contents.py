"""The run folder: what a training run leaves on disk, and how to read it back.

    run.json       config, grid points, seeds, env spec, versions, timings, status, chunk log
    metrics.csv    one row per lane and finished episode (seed, episode, return, length, ...)
    summary.json   the evaluation, the optimum and the random baseline
    qtable.npy     [L, S, A] Q-values each lane acts on, float32 (float64 for q_dtype float64);
                   Double Q also qtable_a/b.npy
    params_best.msgpack, params_final.msgpack
                   deep agents: the network parameters of every lane (leading axis L), at each
                   lane's best evaluation during training and at the end, in Flax's serialization
                   format (`flax.serialization.to_bytes`; read them with `from_bytes` and a
                   template, or `msgpack_restore` for the raw nested dict of arrays)
    network.json   deep agents: what rebuilds the network (kind, sizes, dueling, observation
                   encoding); `"network": null` for a network of the user's own
    checkpoint.npz the whole training state after the last finished chunk (for --resume)

Every file is written atomically (a temporary file in the same folder, then a rename), so a run
killed at any moment leaves the previous version of each file whole. No pickles: arrays are .npy /
.npz, everything else JSON or CSV, so pandas and numpy open a run without qlearn. Every file is
read back through `qlearn.runs.safe_files` (checked before it is allocated): a damaged one is one
sentence naming it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import json
import platform
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from qlearn.errors import QlearnError
from qlearn.runs.files import write_json, write_npy, write_npz  # noqa: F401  (their old home was here)
from qlearn.precision import q_precision
from qlearn.runs.listing import read_record  # noqa: F401  (the one reader of run.json)
from qlearn.runs.storage import atomic_write
from qlearn.training.config import TrainConfig, points_to_json

RUN_FORMAT = 1
DEFAULT_ROOT = Path("runs")
# metrics.csv's columns that every run has (grid hyperparameters that vary come after "seed").
METRICS_KEYS = ("point", "seed", "episode", "return", "length")
# Bytes a metrics.csv row may take: a dozen numbers (ids, the varying hyperparameters, the
# episode's numbers) of at most ~25 characters each are about 300; four times that is the bound.
METRICS_ROW_BYTES = 1 << 10


# -- the folder ------------------------------------------------------------------------------------
def default_run_dir(config: TrainConfig, root: Path = DEFAULT_ROOT, prefix: str | None = None) -> Path:
    """A fresh folder name under `root`: `<env>-<algo>-<YYYYmmdd-HHMMSS>` (suffixed if taken)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = root / f"{prefix or config.env.replace(':', '-')}-{config.algo}-{stamp}"  # `module:EnvId` ids too
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}-{n}")
    return path


def versions() -> dict[str, str]:
    """Versions of the libraries that decide a run's numbers."""
    import flax
    import gymnasium
    import jax
    import optax

    from qlearn.version import __version__

    return {"qlearn": __version__, "jax": jax.__version__, "flax": flax.__version__,
            "optax": optax.__version__, "gymnasium": gymnasium.__version__, "numpy": np.__version__,
            "python": platform.python_version(), "platform": platform.platform()}


def run_record(result, status: str) -> dict[str, Any]:
    """The contents of run.json."""
    config = result.config
    spec = result.env.spec
    return {
        "format": RUN_FORMAT,
        "kind": "qlearn-run",
        "status": status,
        "created": getattr(result, "created", None) or _dt.datetime.now().isoformat(timespec="seconds"),
        "config": config.to_dict(),
        "points": points_to_json(result.points),
        "seeds": list(range(config.seeds)),
        "n_lanes": result.n_lanes,
        "env_spec": {"id": spec.id, "n_states": spec.n_states, "n_actions": spec.n_actions,
                     "max_steps": spec.max_steps, "reward_threshold": spec.reward_threshold,
                     "kwargs": spec.kwargs},
        "versions": versions(),
        "timings": {"compile_seconds": result.compile_seconds, "train_seconds": result.train_seconds},
        "env_steps": result.env_steps,
        "episodes_done": result.episodes_done.astype(int).tolist(),
        "stopped_early": result.stopped_early,
        "chunks": result.chunk_log,
    }


def save_checkpoint(result, path: Path) -> None:
    """Write checkpoint.npz (everything the run's future depends on, `qlearn.training.checkpoints`),
    then run.json with status "running"."""
    import qlearn.training.checkpoints as checkpoints

    checkpoints.write(result, path)
    write_json(path / "run.json", run_record(result, "running"))


def save_result(result, path: Path, summary: dict[str, Any] | None, status: str = "finished",
                checkpoint: bool = True) -> None:
    """Write the finished run: the checkpoint first (`checkpoint=False`: it is on disk already),
    then metrics.csv, the agent's state (its kind's files) and summary.json, then run.json last
    (a run is never called finished with a file missing; `qlearn.runs.storage.write_checkpoint_first`)."""
    from qlearn.runs.storage import write_checkpoint_first
    import qlearn.training.checkpoints as checkpoints
    from qlearn.training.kinds import kind_of

    def write_metrics():
        frame = result.metrics_frame()
        for name, value in _lane_hyper_columns(result).items():
            frame.insert(2, name, np.asarray(value)[frame["point"] * result.config.seeds + frame["seed"]])
        atomic_write(path / "metrics.csv", lambda f: frame.to_csv(f, index=False))

    others = [write_metrics, lambda: kind_of(result.config).save_state(result, path)]
    if summary is not None:
        others.append(lambda: write_json(path / "summary.json", summary))
    write_checkpoint_first(path, (lambda: checkpoints.write(result, path)) if checkpoint else (lambda: None),
                           others, lambda: write_json(path / "run.json", run_record(result, status)))


def _lane_hyper_columns(result) -> dict[str, list]:
    """Grid hyperparameters that vary between points, one value per lane (for metrics.csv)."""
    varying = [name for name in result.points[0]
               if len({json.dumps(p[name], default=str) for p in result.points}) > 1]
    return {name: [result.points[lane // result.config.seeds][name] for lane in range(result.n_lanes)]
            for name in varying}


# -- reading back ---------------------------------------------------------------------------------
@dataclasses.dataclass
class LoadedRun:
    """A run read back from disk, ready to act on a plain Gymnasium env.

    Attributes:
        path: the run folder; record: its run.json; summary: its summary.json (or None).
        config, env, agent: rebuilt from the record; agent_states: batched [L], the saved Q-tables.
        qtable: [L, S, A] the Q-values each lane acts on (None for a network on Box observations).
        params_file: deep agents: the parameter file the states hold ("params_best.msgpack").
    """

    path: Path
    record: dict[str, Any]
    summary: dict[str, Any] | None
    config: TrainConfig
    env: Any
    points: list[dict[str, Any]]
    agents: list[Any]
    agent_states: Any
    qtable: np.ndarray | None
    params_file: str | None = None

    @property
    def agent(self):
        return self.agents[0]

    def agent_states_count(self) -> int:
        """Number of lanes (grid points x seeds) in the run."""
        return len(self.points) * self.config.seeds

    @property
    def chunk_log(self) -> list[dict[str, Any]]:
        return self.record.get("chunks", [])

    @property
    def evaluation_states(self):
        """Batched agent state [L] to evaluate: the saved states (a deep run's `params` choice)."""
        return self.agent_states

    def act(self, obs, lane: int = 0, seed: int | None = None):
        """The greedy action of lane `lane` for a plain Gymnasium observation (ties at random),
        as `gymnasium.make(env id)` takes it: through the run's wrappers both ways (a discretized
        CartPole's state index from the raw observation; Pendulum's torque for an action index)."""
        from qlearn.envs.wrappers import gymnasium_action, gymnasium_observation

        action = self._act(np.asarray(gymnasium_observation(self.env, obs)), lane, seed)
        return gymnasium_action(self.env, action)

    def _act(self, obs, lane: int, seed: int | None) -> int:
        if self.params_file is not None and self.qtable is None:
            return self._network_action(obs, lane, seed)
        if self.qtable is None:  # the random agent has no table
            return int(np.random.default_rng(seed).integers(self.env.spec.n_actions))
        row = self.qtable[lane, int(obs)]
        best = np.flatnonzero(row == row.max())
        return int(best[0] if self.agent.tie_break == "first" else np.random.default_rng(seed).choice(best))

    def _network_action(self, obs, lane: int, seed: int | None) -> int:
        """The deep agent's greedy action, by its network (compiled once per loaded run)."""
        import jax

        if not hasattr(self, "_greedy"):
            agent = self.agent
            self._greedy = jax.jit(lambda states, lane, obs, u: agent.act(
                jax.tree.map(lambda x: x[lane], states), obs, u, explore=False))
        u = np.random.default_rng(seed).random()
        obs = np.asarray(obs, np.int32 if self.env.spec.n_states is not None else np.float32)
        action = np.asarray(self._greedy(self.agent_states, lane, obs, u))
        return int(action) if action.ndim == 0 else action  # a Box's action (TD3, SAC) as an array

    def metrics(self):
        """metrics.csv as a pandas DataFrame (checked: `read_metrics`)."""
        return read_metrics(self.path, self.record, self.config.episodes)


def read_metrics(path: Path, record: dict[str, Any], episodes: int):
    """metrics.csv of the run folder `path` as a pandas DataFrame, checked: its columns there,
    numbers, one row per episode run.json (`record`) says was finished, at most `episodes` (the
    config's budget per lane) per lane; else one sentence naming the file."""
    from qlearn.runs.safe_files import CSV_MAX_BYTES, read_csv

    path = Path(path) / "metrics.csv"
    done = record.get("episodes_done")
    expected = None
    if isinstance(done, list) and all(isinstance(n, int) and not isinstance(n, bool) for n in done):
        expected = sum(min(max(n, 0), episodes) for n in done)
    # The episodes run.json counts bound what the file can hold, so a file padded far past
    # them is refused by its size, before pandas spends seconds parsing it.
    max_bytes = CSV_MAX_BYTES if expected is None else min(CSV_MAX_BYTES, (64 << 10) + METRICS_ROW_BYTES * expected)
    frame = read_csv(path, max_bytes=max_bytes, columns=METRICS_KEYS, numeric=METRICS_KEYS, what="metrics file")
    if expected is not None and len(frame) != expected:
        raise QlearnError(f"The metrics file {path} has {len(frame):,} rows, but the run finished "
                          f"{expected:,} episodes; it was probably cut short or edited.")
    return frame


@contextlib.contextmanager
def _config_errors(path: Path) -> Iterator[None]:
    """A config in run.json that TrainConfig or the builders choke on, as one sentence naming it."""
    try:
        yield
    except QlearnError:
        raise
    except (TypeError, KeyError, ValueError, AttributeError) as error:
        raise QlearnError(f"{path / 'run.json'} has a config qlearn cannot use ({type(error).__name__}: "
                          f"{str(error)[:200]}).") from None


def load(path, network=None, params: str = "best") -> LoadedRun:
    """Read the run folder `path` back (see the module docstring for its files).

    Args:
        network: a deep run's network when it was one of the user's own (network.json says
            null); the built-in networks are rebuilt from network.json.
        params: deep runs: "best" (each lane's best evaluation during training) or "final".
    """
    path = Path(path)
    record = read_record(path)
    if params not in ("best", "final"):
        raise QlearnError(f"params must be 'best' or 'final', got {params!r}.")
    from qlearn.training.build import make_env, prepare
    from qlearn.training.config import validate
    from qlearn.training.kinds import kind_of
    from qlearn.training.lanes import initial_agent_states

    with _config_errors(path):
        config = TrainConfig.from_dict(record["config"])
        kind = kind_of(config)
        validate(config)
        env = make_env(config)
    saved = kind.saved_network(path, env.spec) if network is None else None
    with _config_errors(path):
        try:
            env, points, agents = prepare(config, env=env, network=saved if network is None else network)
        except QlearnError as error:
            if saved is None:
                raise
            # The config was fine when it trained; the network rebuilt from the file may be too big.
            raise QlearnError(f"The network {path / 'network.json'} describes cannot be rebuilt: {error}") from None
    summary = read_summary(path)
    with q_precision(config):  # a float64 Q-table is read into float64 states
        template = initial_agent_states(config, env, agents, kind)
        states, qtable, params_file = kind.load_state(path, template, agents, env, params)
    return LoadedRun(path=path, record=record, summary=summary, config=config, env=env, points=points,
                     agents=agents, agent_states=states, qtable=qtable, params_file=params_file)


def read_summary(path: Path) -> dict[str, Any] | None:
    """summary.json of the run folder `path` (None when the run has none yet), checked."""
    from qlearn.runs.safe_files import read_json

    summary_path = Path(path) / "summary.json"
    if not summary_path.exists():
        return None
    return read_json(summary_path, what="run summary", expect=dict, hint="the run folder is damaged")


def load_checkpoint(path: Path, config: TrainConfig, env, agents, record: dict[str, Any] | None = None):
    """The `qlearn.training.checkpoints.Progress` saved in checkpoint.npz, checked against a fresh run
    of `config` (`record`: run.json, whose chunk log an older checkpoint lacks)."""
    import qlearn.training.checkpoints as checkpoints
    from qlearn.training.kinds import kind_of
    from qlearn.training.lanes import initial_lanes

    kind = kind_of(config)
    with q_precision(config):  # a float64 Q-table's checkpoint is checked against float64 lanes
        template = initial_lanes(config, env, agents, kind)
        params = kind.checked_parts(template.agent).get("parameters")
        return checkpoints.read(path, template, params, (record or {}).get("chunks"))


def evaluate_run(run, episodes: int | None = None, seed: int = 0):
    """`qlearn.evaluation.evaluate` of a TrainResult or a LoadedRun (both have env, agent,
    evaluation_states and chunk_log)."""
    from qlearn.evaluation import evaluate

    return evaluate(run, episodes=episodes, seed=seed)


def list_runs(root=DEFAULT_ROOT) -> list[dict[str, Any]]:
    """One dict per run folder under `root` (newest first); broken folders are left out
    (`qlearn.runs.listing.list_runs` names them)."""
    from qlearn.runs.listing import list_runs as listing

    return listing(Path(root)).rows


class Checkpointer:
    """An `on_chunk` callback that checkpoints at most every `every_seconds` (and reports progress)."""

    def __init__(self, path: Path, every_seconds: float = 5.0, progress: Callable | None = None):
        self.path, self.every_seconds, self.progress = Path(path), every_seconds, progress
        self.last = -float("inf")  # the first chunk is always saved

    def __call__(self, result) -> bool:
        if self.progress is not None:
            self.progress(result)
        if time.monotonic() - self.last >= self.every_seconds:
            save_checkpoint(result, self.path)
            self.last = time.monotonic()
        return False
