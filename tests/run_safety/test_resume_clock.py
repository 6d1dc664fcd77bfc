"""A DQN's `solved_seconds` counts the seconds of training across a resume (issue 14, item 1): the
checkpoint carries the run's clock, so a resumed run goes on from it instead of from its own
process's start."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from qlearn.agents.dqn_config import DQNConfig
from qlearn.training import TrainConfig, train
from qlearn.training import checkpoints
from qlearn.training.build import prepare
from qlearn.training.lanes import initial_lanes
from qlearn.training.kinds import kind_of

PAUSE = 1.0  # seconds the first process spends after its first chunk, before the checkpoint


@pytest.mark.slow  # two DQN trainings (about 15 s)
def test_solved_seconds_go_on_from_the_checkpoints_clock(tmp_path):
    # Never solved before the interruption (no mean return reaches 10^9), solved at the first
    # evaluation after it (every CartPole episode returns more than 0).
    config = TrainConfig(env="CartPole-v1", algo="dqn", seeds=1, steps=1500, eval_every=500, solve_episodes=2,
                         target_return=1e9, dqn=DQNConfig(hidden=(16,), buffer_size=1500))

    def interrupt(result) -> bool:
        time.sleep(PAUSE)  # training time too: the clock runs from `train`'s start to the checkpoint
        checkpoints.write(result, tmp_path)
        return True

    first = train(config, on_chunk=interrupt)
    assert np.all(first.solved_step < 0) and len(first.chunk_log) == 1
    env, _, agents = prepare(config)
    kind = kind_of(config)
    template = initial_lanes(config, env, agents, kind)
    progress = checkpoints.read(tmp_path, template, template.agent.params)
    assert progress.seconds_spent >= PAUSE + first.compile_seconds

    started = time.perf_counter()
    resumed = train(dataclasses.replace(config, target_return=0.0), resume=progress)
    resumed_for = time.perf_counter() - started
    assert np.all(resumed.solved_step > first.solved_step.max()) and resumed.solved_step[0] > 500
    solved = float(resumed.solved_seconds[0])
    # The resumed process's own seconds to the solve, on top of the checkpoint's clock.
    assert progress.seconds_spent < solved <= progress.seconds_spent + resumed_for
    seconds = [entry["seconds"] for entry in resumed.eval_log]
    assert seconds == sorted(seconds) and seconds[0] == first.eval_log[0]["seconds"]
