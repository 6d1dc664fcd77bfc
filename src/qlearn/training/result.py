"""What `train` returns: `TrainResult`."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from qlearn.training.config import METRIC_COLUMNS, TrainConfig
from qlearn.training.lanes import Lane


@dataclasses.dataclass
class TrainResult:
    """What `train` returns: the final lanes, the per-chunk log and the timings.

    Lanes are ordered grid point major: lane `p * seeds + i` is grid point `p`, seed `i`.

    Attributes:
        config: the run's config; points: the hyperparameters of each grid point.
        env: the env trained on; agents: the agent of each grid point.
        lanes: batched `Lane` [L] (agent states, metrics) after the last chunk.
        chunk_log: one dict per chunk (episodes done, epsilon, max |dQ|, seconds).
        compile_seconds: compiling the chunk program; train_seconds: running it.
        stopped_early: the target return was reached before the episode budget.
        eval_log: deep agents' greedy evaluations during training, one dict per evaluation
            (`step` [L], `seconds` since training began, `mean_return` [L]).
        best_params: deep agents: each lane's network parameters [L] at its best evaluation.
        best_return: [L] the best evaluation mean return of each lane (deep agents).
        solved_seconds: [L] seconds of training (`clock_seconds`, compile included) to the
            evaluation at which each lane was first solved; nan if never.
        solved_step: [L] env steps of the lane at that evaluation (-1 if never).
        eval_key: uint32 key data the next greedy evaluation draws its episodes from (deep
            agents on native envs; None before the first evaluation).
        plan_before: [L] episodes done before the last chunk; plan_blocks: the blocks it ran
            (what the next chunk's length is chosen from, `chunks.blocks_for_next_chunk`).
        began: `time.perf_counter()` when this process's `train` began (not saved).
        seconds_before: seconds the run spent in the processes before it was resumed (their
            `clock_seconds` at the checkpoint; 0 for a run that was not resumed).
        evaluation_in_background: the final evaluation's program compiling since training began
            (`qlearn.evaluation.EvaluationInBackground`; `train(evaluate_episodes=...)`), or None.
    """

    config: TrainConfig
    points: list[dict[str, Any]]
    env: Any
    agents: list[Any]
    lanes: Lane
    chunk_log: list[dict[str, Any]]
    compile_seconds: float
    train_seconds: float
    stopped_early: bool = False
    eval_log: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    best_params: Any = None
    best_return: np.ndarray | None = None
    solved_seconds: np.ndarray | None = None
    solved_step: np.ndarray | None = None
    eval_key: np.ndarray | None = None
    plan_before: np.ndarray | None = None
    plan_blocks: int = 0
    began: float | None = None
    seconds_before: float = 0.0
    evaluation_in_background: Any = dataclasses.field(default=None, repr=False, compare=False)

    def clock_seconds(self) -> float:
        """Seconds of training so far, over every process it ran in (compile included)."""
        return self.seconds_before + (0.0 if self.began is None else time.perf_counter() - self.began)

    @property
    def n_lanes(self) -> int:
        return len(self.points) * self.config.seeds

    def lane_point(self, lane: int) -> int:
        return lane // self.config.seeds

    def lane_seed(self, lane: int) -> int:
        return lane % self.config.seeds

    @property
    def agent(self):
        """The agent of the first grid point (all share the same rule and exploration)."""
        return self.agents[0]

    @property
    def agent_states(self):
        """Batched agent state [L]."""
        return self.lanes.agent

    @property
    def evaluation_states(self):
        """Batched agent state [L] to evaluate: a deep agent's best parameters of the evaluations
        during training where there were some (`best_params`), else the final states."""
        states = self.lanes.agent
        return states if self.best_params is None else states.replace(params=self.best_params)

    @property
    def env_steps(self) -> int:
        """Env steps taken by all lanes together (idle steps not counted)."""
        return int(np.asarray(self.lanes.agent.step, np.int64).sum())

    @property
    def episodes_done(self) -> np.ndarray:
        return np.asarray(self.lanes.episodes_done)

    def metrics_frame(self):
        """A pandas DataFrame, one row per lane and finished episode: point, seed, episode, ..."""
        import pandas as pd

        metrics = np.asarray(self.lanes.metrics)
        frames = []
        for lane in range(self.n_lanes):
            # A lane of several envs can finish episodes past its budget in its last step; the
            # metrics hold the budget's rows only.
            n = min(int(self.episodes_done[lane]), metrics.shape[1])
            rows = metrics[lane, :n]
            frame = pd.DataFrame(rows, columns=list(METRIC_COLUMNS))
            frame.insert(0, "episode", np.arange(n))
            frame.insert(0, "seed", self.lane_seed(lane))
            frame.insert(0, "point", self.lane_point(lane))
            frames.append(frame)
        frame = pd.concat(frames, ignore_index=True)
        for column in ("length", "penalties"):
            frame[column] = frame[column].astype(np.int64)
        for column in ("terminated", "truncated", "success"):
            frame[column] = frame[column].astype(bool)
        return frame
