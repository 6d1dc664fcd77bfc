"""The Atari preprocessing against Gymnasium's own AtariPreprocessing and FrameStackObservation.

qlearn's stack is Gymnasium's FrameStackObservation moved to channels-last, except after a lost
life, where qlearn's starts again (the agent's transitions end there); rewards and episodes are
the game's own, and the learning signals (the reward's sign, lost lives) ride in `info`.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.wrappers import AtariPreprocessing, FrameStackObservation

from qlearn.envs.atari import FrameStack, LearningSignals, atari_kwargs, is_image_space
from qlearn.errors import QlearnError
from qlearn.training.host_envs import learning_signals


class RecordedFrames(gymnasium.Env):
    """Plays back recorded [H, W] frames, rewards and lives (one episode of len(frames) - 1 steps)."""

    def __init__(self, frames, rewards, lives):
        self.frames, self.rewards, self.lives = frames, rewards, lives
        self.observation_space = spaces.Box(0, 255, frames.shape[1:], np.uint8)
        self.action_space = spaces.Discrete(2)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.frames[0], {"lives": int(self.lives[0])}

    def step(self, action):
        self.t += 1
        over = self.t == len(self.frames) - 1
        return self.frames[self.t], float(self.rewards[self.t]), over, False, {"lives": int(self.lives[self.t])}


def recorded(n: int = 12, life_lost_at: int | None = None, seed: int = 0) -> RecordedFrames:
    rng = np.random.default_rng(seed)
    lives = np.full(n, 3)
    if life_lost_at is not None:
        lives[life_lost_at:] = 2
    return RecordedFrames(rng.integers(0, 256, (n, 5, 4), np.uint8), rng.choice([-3.0, 0.0, 2.0, 7.0], n), lives)


def play(env, steps: int):
    obs, _ = env.reset(seed=0)
    out = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(0)
        out.append(obs)
    return out


def test_the_stack_is_gymnasiums_frame_stack_channels_last_on_recorded_frames():
    ours = play(FrameStack(LearningSignals(recorded())), 11)
    reference = play(FrameStackObservation(recorded(), 4), 11)
    for mine, theirs in zip(ours, reference):
        np.testing.assert_array_equal(mine, np.moveaxis(theirs, 0, -1))
    np.testing.assert_array_equal(ours[0], np.repeat(recorded().frames[0][..., None], 4, axis=-1))


def test_after_a_lost_life_the_stack_starts_again_and_the_episode_goes_on():
    env = FrameStack(LearningSignals(recorded(life_lost_at=6)))
    frames = recorded().frames
    env.reset(seed=0)
    for t in range(1, 12):
        obs, reward, terminated, truncated, info = env.step(0)
        assert info["life_lost"] == (t == 6)
        assert terminated == (t == 11)
        if t == 6:
            np.testing.assert_array_equal(obs, np.repeat(frames[6][..., None], 4, axis=-1))
        if t == 8:  # two frames after the restart: the restart frame repeated, then 7 and 8
            np.testing.assert_array_equal(np.moveaxis(obs, -1, 0), frames[[6, 6, 7, 8]])


def test_the_learning_reward_is_the_sign_and_the_reported_reward_the_games():
    env = LearningSignals(recorded())
    env.reset(seed=0)
    for t in range(1, 12):
        _, reward, _, _, info = env.step(0)
        assert reward == recorded().rewards[t]
        assert info["learning_reward"] == np.sign(reward)


def test_the_host_loop_learns_from_the_info_signals_of_a_vector_step():
    # Sub-env 0 lost a life (the episode goes on), sub-env 1's episode ended (its step's info is in
    # final_info), sub-env 2's env gives no learning signals.
    infos = {"learning_reward": np.array([1.0, 0.0, 0.0]), "_learning_reward": np.array([True, False, False]),
             "life_lost": np.array([True, False, False]), "_life_lost": np.array([True, False, False]),
             "final_info": {"learning_reward": np.array([0.0, -1.0, 0.0]),
                            "_learning_reward": np.array([False, True, False]),
                            "life_lost": np.array([False, False, False]), "_life_lost": np.array([False, True, False])}}
    reward = np.array([4.0, -30.0, 2.5], np.float32)
    terminated = np.array([False, True, False])
    learned_reward, learned_terminal = learning_signals(infos, reward, terminated, np.zeros(3, bool))
    np.testing.assert_array_equal(learned_reward, [1.0, -1.0, 2.5])
    np.testing.assert_array_equal(learned_terminal, [True, True, False])


def test_frameskip_other_than_one_is_one_sentence():
    with pytest.raises(QlearnError, match="frameskip=1"):
        atari_kwargs("ALE/Pong-v5", {"frameskip": 4})
    assert atari_kwargs("ALE/Pong-v5", {"repeat_action_probability": 0.0}) == {
        "repeat_action_probability": 0.0, "frameskip": 1}


def test_only_screens_are_images():
    assert is_image_space(spaces.Box(0, 255, (210, 160, 3), np.uint8))
    assert not is_image_space(spaces.Box(0, 255, (128,), np.uint8))  # ALE's RAM
    assert not is_image_space(spaces.Box(0.0, 1.0, (10, 10, 4), np.float32))


# -- the real game -----------------------------------------------------------------------------
def test_breakout_steps_as_gymnasiums_preprocessing_and_frame_stack():
    pytest.importorskip("ale_py", reason="ale-py is not installed (pip install 'qlearn[atari]')")
    pytest.importorskip("cv2", reason="OpenCV is not installed (pip install 'qlearn[atari]')")
    import qlearn

    ours = qlearn.make("ALE/Breakout-v5").env
    reference = FrameStackObservation(AtariPreprocessing(gymnasium.make("ALE/Breakout-v5", frameskip=1), noop_max=30,
                                                         frame_skip=4, screen_size=84, grayscale_obs=True), 4)
    assert ours.observation_space.shape == (84, 84, 4) and ours.observation_space.dtype == np.uint8
    mine, _ = ours.reset(seed=3)
    theirs, info = reference.reset(seed=3)
    lives, actions = info["lives"], np.random.default_rng(0).integers(0, 4, 2000)
    for step, action in enumerate(actions):
        np.testing.assert_array_equal(mine, np.moveaxis(theirs, 0, -1), err_msg=f"step {step}")
        mine, my_reward, my_end, _, my_info = ours.step(action)
        theirs, reward, end, _, info = reference.step(action)
        assert my_reward == reward and my_end == end
        assert my_info["learning_reward"] == np.sign(reward)
        assert my_info["life_lost"] == (info["lives"] < lives)
        if my_info["life_lost"]:
            break
        lives = info["lives"]
    assert my_info["life_lost"] and not my_end, "a random Breakout player loses a life within 2,000 steps"
    assert step > 10


@pytest.mark.slow
def test_a_breakout_dqn_trains_end_to_end_with_the_conv_network_and_the_frame_replay():
    pytest.importorskip("ale_py", reason="ale-py is not installed (pip install 'qlearn[atari]')")
    pytest.importorskip("cv2", reason="OpenCV is not installed (pip install 'qlearn[atari]')")
    import qlearn
    from qlearn.agents.conv_networks import NatureCNN

    result = qlearn.train(env="ALE/Breakout-v5", algo="dqn", seeds=1, steps=1400, episodes=10**6, buffer_size=2000,
                          learning_starts=1000, batch_size=32, train_frequency=4, target_update=200, epsilon=1.0,
                          epsilon_min=0.1, eval_every=1400, solve_episodes=1)
    agent = result.lanes.agent
    assert isinstance(result.agent.network, NatureCNN)
    # Learn rounds after the iterations ending at steps 1000, 1004, ..., 1400.
    assert int(agent.step[0]) == 1400 and int(agent.updates[0]) == 101
    assert agent.buffer.frames.shape == (1, 2000, 1, 84, 84) and int(agent.buffer.size[0]) == 1400
    assert set(np.unique(np.asarray(agent.buffer.reward[0, :1400]))) <= {-1.0, 0.0, 1.0}
    # A random player loses lives (terminal for learning) far more often than it ends games.
    lives_lost = int(np.asarray(agent.buffer.terminated[0, :1400]).sum())
    metrics = np.asarray(result.lanes.metrics[0])
    games = int((metrics[:, 1] > 0).sum())  # episodes as reported: whole games
    assert games >= 1 and lives_lost >= 4 * games
    returns = metrics[:games, 0]
    assert np.all(returns >= 0) and np.all(returns == np.round(returns))  # Breakout's own points
    assert np.isfinite(float(agent.loss[0]))
