"""The algorithmic tasks against a plain-Python reference of gym 0.19 (tests/envs/algorithmic_reference.py),
step for step: observations, rewards, terminations, the curriculum and the render."""

from __future__ import annotations

import itertools

import gymnasium
import jax
import numpy as np
import pytest

import qlearn
from qlearn.envs.algorithmic import TASKS, flat_action, tuple_action
from qlearn.envs.algorithmic.gymnasium_face import frame_of
from qlearn.envs.algorithmic.render import Frame, render_text
from qlearn.errors import QlearnError
from algorithmic_reference import Reference

FLAT_SIZES = {"Copy-v0": 20, "RepeatCopy-v0": 20, "DuplicatedInput-v0": 20, "Reverse-v0": 8,
              "ReversedAddition-v0": 24, "ReversedAddition3-v0": 24}


def grid_noise(rng, size):
    """Uniforms on a grid of 60ths, away from every floor(u * base) boundary (base 2, 3, 5 and the
    offset's 3), so the reference's float64 and the env's float32 draw the same symbols."""
    return ((rng.integers(0, 60, size) + 0.5) / 60).astype(np.float32)


def episode_modes(window: int, cycles: int):
    """Per episode, how to act: a run of perfect episodes longer than the curriculum's window,
    then one each of a late mistake, random actions and never writing (the time limit)."""
    for _ in range(cycles):
        yield from ["perfect"] * (window + 2)
        yield from ["mistake", "random", "wander", "perfect"]


def choose(mode, reference: Reference, rng, n_moves, base):
    """(move, write, symbol) for `mode`, from the reference's state (an oracle)."""
    move = int(rng.integers(n_moves))
    expected = reference.target[reference.write_head]
    if mode == "perfect" or (mode == "mistake" and reference.write_head < len(reference.target) - 1):
        return move, 1, expected
    if mode == "mistake":
        return move, 1, (expected + 1) % base
    if mode == "wander":
        return move, 0, int(rng.integers(base))
    return move, int(rng.integers(2)), int(rng.integers(base))


@pytest.fixture(scope="module")
def compiled():
    """Each task's env and its jitted step (compiled once per task for the module)."""
    envs = {task_id: qlearn.make(task_id) for task_id in TASKS}
    return {task_id: (env, jax.jit(env.step_with_noise), jax.jit(env.reset_with_noise)) for task_id, env in envs.items()}


@pytest.mark.parametrize("task_id", list(TASKS))
def test_spaces_and_registration(task_id):
    env = qlearn.make(task_id)
    face = qlearn.to_gymnasium(env)
    base = TASKS[task_id].base
    assert env.spec.n_states == base + 1 and env.spec.n_actions == FLAT_SIZES[task_id]
    assert env.spec.max_steps == 200
    assert face.observation_space == gymnasium.spaces.Discrete(base + 1)
    moves = 4 if "Addition" in task_id else 2
    assert face.action_space == gymnasium.spaces.Tuple((gymnasium.spaces.Discrete(moves), gymnasium.spaces.Discrete(2),
                                                        gymnasium.spaces.Discrete(base)))
    thresholds = {"RepeatCopy-v0": 75.0, "DuplicatedInput-v0": 9.0}
    assert env.spec.reward_threshold == thresholds.get(task_id, 25.0)


@pytest.mark.parametrize("task_id", list(TASKS))
def test_step_for_step_with_the_reference(task_id, compiled):
    env, step, reset = compiled[task_id]
    task, params = env.task, env.default_params
    rng = np.random.default_rng(list(TASKS).index(task_id))
    reference = Reference(task_id)
    noise = grid_noise(rng, env.noise_size)
    obs, state = reset(noise, params)
    assert int(obs) == reference.reset(noise.tolist())
    lengths, returns, last_action, last_reward = {reference.min_length}, [], None, 0.0
    modes = list(episode_modes(task.window, cycles=3))
    for episode, mode in enumerate(modes):
        done = False
        while not done:
            assert render_text(task, frame_of(state, last_action, last_reward)) == reference.render(last_action, last_reward)
            last_action = choose(mode, reference, rng, len(task.moves), task.base)
            noise = grid_noise(rng, env.noise_size)
            obs, state, reward, terminated, truncated, info = step(noise, state, flat_action(task, *last_action), params)
            ref_obs, ref_reward, done = reference.step(last_action)
            last_reward = ref_reward
            assert (int(info["final_observation"]), float(reward), bool(terminated), bool(truncated)) == (ref_obs, ref_reward, done, False)
            assert bool(info["penalty"]) == (ref_reward < 0)
            assert bool(info["success"]) == (done and ref_reward == 1.0 and reference.write_head == len(reference.target))
        returns.append(reference.episode_total_reward - len(reference.target))
        if episode + 1 < len(modes):
            assert int(obs) == reference.reset(noise.tolist())
            last_action, last_reward = None, 0.0
            assert (int(state.min_length), int(state.target_length)) == (reference.min_length, len(reference.target))
            lengths.add(reference.min_length)
    assert len(lengths) == 4, "three runs of perfect episodes lengthen the tape three times"
    assert min(returns) < -1, "the mixed episodes fail too"


def test_the_books_render():
    """The render the book prints (Copy, input DADC, DA written, the head on the third cell)."""
    frame = Frame(inputs=np.array([[3], [0], [3], [2]]), head=(2, 0), target=[3, 0, 3, 2], write_head=2, time=3,
                  last_action=(1, 1, 0), last_reward=1.0, episode_return=2.0)
    green = gymnasium.utils.colorize
    expected = ("Total length of input instance: 4, step: 3\n"
                "==========================================\n"
                f"Observation Tape    :   DA{green('D', 'green', highlight=True)}C  \n"
                f"Output Tape         :   D{green('A', 'green', highlight=True)}\n"
                "Targets             :   DADC  \n\n"
                "Current reward      :   1.000\n"
                "Cumulative reward   :   2.000\n"
                "Action              :   Tuple(move over input: right,\n"
                "                              write to the output tape: True,\n"
                "                              prediction: A)\n")
    assert render_text(TASKS["Copy-v0"], frame) == expected


@pytest.mark.parametrize("task_id", ["Copy-v0", "ReversedAddition3-v0"])
def test_flat_action_index_both_ways(task_id):
    task = TASKS[task_id]
    shape = (len(task.moves), 2, task.base)
    for move, write, symbol in itertools.product(*map(range, shape)):
        index = flat_action(task, move, write, symbol)
        assert index == np.ravel_multi_index((move, write, symbol), shape)
        assert tuple_action(task, index) == (move, write, symbol)
    assert sorted(flat_action(task, *np.unravel_index(i, shape)) for i in range(np.prod(shape))) == list(range(np.prod(shape)))


def test_gymnasium_face_perfect_policy_earns_the_target_and_lengthens_the_tape():
    face = qlearn.to_gymnasium(qlearn.make("Copy-v0"), render_mode="ansi", seed=3)
    lengths, flat_face = [], qlearn.to_gymnasium(qlearn.make("Copy-v0"), seed=3)
    for episode in range(25):
        obs, _ = face.reset()
        flat_face.reset()
        lengths.append(face.min_length)
        episode_return, done, target_length = 0.0, False, int(face.state.target_length)
        while not done:
            action = (1, 1, obs)  # write what you read, move right: Copy's memoryless solution
            obs, reward, terminated, truncated, info = face.step(action)
            flat = flat_face.step(int(np.ravel_multi_index(action, (2, 2, 5))))
            assert flat[:4] == (obs, reward, terminated, truncated)
            episode_return += reward
            done = terminated or truncated
        assert episode_return == target_length and info["success"] and not truncated
        assert "Total length of input instance" in face.render()
    assert lengths[:10] == [2] * 10 and lengths[10:20] == [3] * 10 and lengths[20] == 4


def test_gymnasium_face_counts_an_unfinished_episode_at_reset():
    """gym's reset ran the curriculum on whatever episode was there, finished or not."""
    face = qlearn.to_gymnasium(qlearn.make("Copy-v0"), seed=0)
    obs, _ = face.reset()

    def perfect_episodes(n):
        nonlocal obs
        for _ in range(n):
            terminated = False
            while not terminated:
                obs, _, terminated, _, _ = face.step((1, 1, obs))
            obs, _ = face.reset()

    perfect_episodes(5)
    obs, _ = face.reset()  # an episode not played: shortfall -(its length), at most -2
    perfect_episodes(5)
    assert face.min_length == 2, "the unplayed episode is among the last ten"
    perfect_episodes(5)
    assert face.min_length == 3


def test_gymnasium_face_refuses_bad_actions_and_render_modes():
    face = qlearn.to_gymnasium(qlearn.make("Reverse-v0"))
    face.reset(seed=1)
    with pytest.raises(QlearnError, match="is not in Tuple"):
        face.step((2, 0, 0))
    with pytest.raises(QlearnError, match="render_mode='rgb_array' is not supported"):
        qlearn.to_gymnasium(qlearn.make("Reverse-v0"), render_mode="rgb_array")
