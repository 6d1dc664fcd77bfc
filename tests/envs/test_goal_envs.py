"""Goal-based envs (Gymnasium-Robotics' Dict observations): one sentence naming FlattenObservation,
and, flattened, a Box env that TD3 and SAC train on through the host loop."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

import qlearn
from qlearn.errors import QlearnError


class Reach(gymnasium.Env):
    """Move a point to a goal in [-1, 1]^2: Dict observations (observation, achieved_goal,
    desired_goal) and a 2-D Box of actions, as Gymnasium-Robotics' Fetch tasks have."""

    def __init__(self):
        box = spaces.Box(-1, 1, (2,), np.float32)
        self.observation_space = spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
        self.action_space = spaces.Box(-1, 1, (2,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.position = np.zeros(2, np.float32)
        self.goal = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        self.t = 0
        return self._observation(), {}

    def _observation(self):
        return {"observation": self.position.copy(), "achieved_goal": self.position.copy(),
                "desired_goal": self.goal.copy()}

    def step(self, action):
        self.position = np.clip(self.position + 0.1 * np.asarray(action, np.float32), -1, 1)
        self.t += 1
        reached = bool(np.linalg.norm(self.position - self.goal) <= 0.05)
        return self._observation(), 0.0 if reached else -1.0, reached, self.t >= 20, {"is_success": reached}


def test_dict_observations_are_one_sentence_naming_flatten_observation():
    with pytest.raises(QlearnError, match=r"^Reach's observations are a Dict of achieved_goal, desired_goal, "
                                          r"observation; .*FlattenObservation\(env\)\)\.$"):
        qlearn.make(Reach())


def test_a_space_without_a_shape_is_one_sentence():
    env = Reach()
    env.observation_space = spaces.Sequence(spaces.Discrete(3))
    with pytest.raises(QlearnError, match=r"has no fixed shape; qlearn's agents take Discrete, Box"):
        qlearn.make(env)


def test_a_flattened_goal_env_trains_with_sac():
    env = qlearn.make(gymnasium.wrappers.FlattenObservation(Reach()))
    assert env.spec.obs_shape == (6,) and env.spec.action_shape == (2,)
    result = qlearn.train(env=env, algo="sac", seeds=1, steps=200, episodes=100,
                          dqn={"hidden": (16,), "buffer_size": 200, "batch_size": 16, "learning_starts": 50})
    returns = result.metrics_frame()["return"].to_numpy()
    assert len(returns) == 10 and np.all((returns <= 0) & (returns >= -20))
