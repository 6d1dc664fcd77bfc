"""Deep agents on host Gymnasium envs (`qlearn.training.host_deep_loop`): learning, transitions, budgets, evaluation."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

import qlearn
from qlearn.agents.dqn import DQNConfig
from qlearn.training.host_envs import host_rollouts

SHORT, LIMIT = 3, 4  # a short episode terminates after 3 steps; a long one is truncated at 4


class ThreeOrFourSteps(gymnasium.Env):
    """Box obs [t, long]: `t` steps taken this episode, `long` drawn at reset. A short episode
    terminates at t == 3; a long one would run to t == 6 but a TimeLimit truncates it at 4.
    Reward 1 per step. So a transition's next_obs is the final obs exactly when t jumps to 3 or 4,
    and a reset obs (t == 0) must never be a next_obs."""

    observation_space = spaces.Box(0.0, 10.0, (2,), np.float32)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.long = 0, float(self.np_random.random() < 0.5)
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        terminated = self.t >= (6 if self.long else SHORT)
        return self._obs(), 1.0, terminated, False, {}

    def _obs(self):
        return np.array([self.t, self.long], np.float32)


def tiny_env():
    return qlearn.make(gymnasium.wrappers.TimeLimit(ThreeOrFourSteps(), max_episode_steps=LIMIT))


TINY_DQN = DQNConfig(hidden=(8,), batch_size=8, buffer_size=512, learning_starts=16, train_frequency=4,
                     gradient_steps=1, target_update=8, num_envs=2)


def train_tiny(**overrides):
    options = dict(algo="dqn", seeds=2, steps=96, dqn=TINY_DQN, epsilon=0.5, solve_episodes=2, eval_every=48)
    return qlearn.train(env=tiny_env(), **{**options, **overrides})


@pytest.fixture(scope="module")
def tiny():
    return train_tiny()


def test_next_obs_is_the_final_obs_and_flags_are_the_envs(tiny):
    buffer = tiny.agent_states.buffer
    size = int(np.asarray(buffer.size)[0])
    assert size == 96 // TINY_DQN.num_envs  # no wrap-around: every transition is still there
    obs, next_obs = np.asarray(buffer.obs)[:, :size], np.asarray(buffer.next_obs)[:, :size]
    terminated, truncated = np.asarray(buffer.terminated)[:, :size], np.asarray(buffer.truncated)[:, :size]
    np.testing.assert_array_equal(next_obs[..., 0], obs[..., 0] + 1)  # never the reset obs (t == 0)
    np.testing.assert_array_equal(next_obs[..., 1], obs[..., 1])      # nor another episode's
    np.testing.assert_array_equal(terminated, (next_obs[..., 0] == SHORT) & (next_obs[..., 1] == 0))
    np.testing.assert_array_equal(truncated, (next_obs[..., 0] == LIMIT) & (next_obs[..., 1] == 1))
    assert terminated.any() and truncated.any() and not (terminated & truncated).any()


def test_step_budget_and_one_metrics_row_per_episode_played(tiny):
    steps = np.asarray(tiny.agent_states.step)
    np.testing.assert_array_equal(steps, 96)
    assert np.all(np.asarray(tiny.agent_states.updates) > 0)
    metrics, done = np.asarray(tiny.lanes.metrics), tiny.episodes_done
    for lane in range(tiny.n_lanes):
        rows = metrics[lane, :done[lane]]
        length, terminated, truncated = rows[:, 1], rows[:, 2] > 0, rows[:, 3] > 0
        np.testing.assert_array_equal(terminated, length == SHORT)
        np.testing.assert_array_equal(truncated, length == LIMIT)
        assert set(length.tolist()) <= {SHORT, LIMIT}
        np.testing.assert_array_equal(rows[:, 0], length)  # reward 1 per step
        # Every env step is in exactly one filed episode or in an env's episode still running.
        running = np.asarray(tiny.lanes.episode_totals)[lane, :, 1].sum()
        assert length.sum() + running == steps[lane]
        assert not metrics[lane, done[lane]:].any()  # no rows past the episodes played


def test_episode_budget_stops_each_lane():
    result = train_tiny(steps=None, episodes=5)
    np.testing.assert_array_equal(result.episodes_done >= 5, True)
    assert np.all(np.asarray(result.lanes.metrics)[:, :, 1] > 0)  # all 5 rows filed
    assert result.metrics_frame().shape[0] == 5 * result.n_lanes


def test_host_rollouts_take_box_observations(tiny):
    runs = host_rollouts(tiny.env, tiny.agent, tiny.agent_states, episodes=6, seed=3)
    assert runs["return"].shape == (2, 6)
    assert set(runs["length"].ravel().tolist()) <= {SHORT, LIMIT}
    np.testing.assert_array_equal(runs["terminated"], runs["length"] == SHORT)


CARTPOLE_DQN = DQNConfig(hidden=(64, 64), learning_rate=2.3e-3, train_frequency=16, gradient_steps=8,
                         target_update=160, learning_starts=1000, exploration_fraction=0.16, buffer_size=15_000)


@pytest.fixture(scope="module")
def cartpole():
    # Gymnasium's own CartPole object, so this stays on the host path when a native one exists.
    env = qlearn.make(gymnasium.make("CartPole-v1"))
    assert getattr(env, "is_host", False)
    return qlearn.train(env=env, algo="dqn", seeds=2, seed=0, steps=15_000, eval_every=5000, solve_episodes=20,
                        epsilon=1.0, epsilon_min=0.04, gamma=0.99, dqn=CARTPOLE_DQN)


def test_dqn_learns_gymnasium_cartpole_on_the_host_path(cartpole):
    report = qlearn.evaluate(cartpole, episodes=20)
    print(f"host DQN CartPole: {cartpole.env_steps / cartpole.train_seconds:.0f} env steps/s, "
          f"greedy {report['per_seed_mean_return']}, random {report['random']['mean_return']:.1f}")
    assert report["random"]["mean_return"] < 40
    assert report["mean_return"] > 100  # random play gets ~22
    assert len(cartpole.eval_log) >= 3 and cartpole.best_return.shape == (2,)
    np.testing.assert_array_equal(np.asarray(cartpole.agent_states.step), 15_000)


def test_every_lane_copy_keeps_the_time_limit_the_env_was_made_with():
    from qlearn.envs.wrappers import discrete_actions
    from qlearn.training.host_envs import lane_envs

    env = qlearn.make("MountainCarContinuous-v0", max_episode_steps=30)  # Gymnasium's default is 999
    copies = lane_envs(discrete_actions(env, n=3), 3)
    assert [copy.spec.max_episode_steps for copy in copies] == [30, 30, 30]
    for copy in copies:
        copy.reset(seed=0)
        steps = 0
        while not any(copy.step(0)[2:4]):
            steps += 1
        assert steps + 1 == 30
