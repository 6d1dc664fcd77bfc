"""TD3 and SAC: their targets and losses by hand on tiny batches, the squashed Gaussian's density
against samples, the rescaling to a Box's bounds, exact resume, and the refusals."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import qlearn
import qlearn.agents.sac as sac
import qlearn.agents.td3 as td3
from qlearn.agents.actor_critic import ActorCriticAgent, from_box, normals, to_box
from qlearn.agents.continuous_config import ContinuousConfig, replay_defaults
from qlearn.envs.core import EnvSpec
from qlearn.errors import QlearnError
from qlearn.training.checkpoints import progress_of

BOX = EnvSpec("Box-v0", None, obs_shape=(2,), max_steps=10, reward_threshold=None, kwargs={},
              action_shape=(2,), action_low=(-1.0, 0.0), action_high=(3.0, 10.0))


def tiny_agent(rule: str, **fields) -> ActorCriticAgent:
    config = dataclasses.replace(replay_defaults(rule), hidden=(8,), buffer_size=64, batch_size=4, learning_starts=0)
    return ActorCriticAgent(config, ContinuousConfig(**fields), BOX, gamma=0.9, rule=rule)


# -- TD3 -----------------------------------------------------------------------------------------
def test_td3s_smoothed_target_by_hand():
    target_action = jnp.array([[0.9, -0.2], [0.0, -0.95]])
    eps = jnp.array([[1.0, -4.0], [0.5, -1.0]])
    # sigma 0.2, clip 0.5: noise [[0.2, -0.5 (clipped from -0.8)], [0.1, -0.2]]; actions clipped to [-1, 1].
    smoothed = td3.smoothed_action(target_action, eps, policy_noise=0.2, noise_clip=0.5)
    np.testing.assert_allclose(smoothed, [[1.0, -0.7], [0.1, -1.0]], rtol=1e-6)
    next_q = jnp.array([[2.0, 3.0], [-1.0, -4.0]])
    target = td3.clipped_double_q_target(jnp.array([1.0, 0.5]), jnp.array([0.9, 0.0]), next_q)
    np.testing.assert_allclose(target, [1.0 + 0.9 * 2.0, 0.5], rtol=1e-6)  # the second terminated
    q = jnp.array([[2.0, 3.0], [0.0, 1.0]])  # y = [2.8, 0.5]
    assert td3.critic_loss(q, target) == pytest.approx(((2 - 2.8) ** 2 + 0.5**2) / 2 + ((3 - 2.8) ** 2 + 0.5**2) / 2)
    assert td3.actor_loss(q) == pytest.approx(-1.0)


def test_td3_updates_its_actor_and_targets_every_policy_delay_steps():
    agent = tiny_agent("td3", policy_delay=2)
    state = filled(agent, agent.init(jax.random.key(0)))
    u = jax.random.uniform(jax.random.key(1), (3, agent.update_noise_size))
    one = agent.update(state, True, u[0])
    two = agent.update(one, True, u[1])
    same = lambda a, b: all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))  # noqa: E731
    assert not same(one.params["critic"], state.params["critic"])
    assert same(one.params["actor"], state.params["actor"]) and same(one.target_params, state.target_params)
    assert not same(two.params["actor"], one.params["actor"]) and not same(two.target_params, one.target_params)
    tau = agent.config.tau
    moved = jax.tree.map(lambda t, o: tau * o + (1 - tau) * t, one.target_params["critic"], two.params["critic"])
    for a, b in zip(jax.tree.leaves(moved), jax.tree.leaves(two.target_params["critic"])):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


# -- SAC -----------------------------------------------------------------------------------------
def test_sacs_entropy_term_and_temperature_loss_by_hand():
    next_q = jnp.array([[2.0, 1.0], [0.0, 3.0]])
    next_log_prob = jnp.array([-1.0, 0.5])
    target = sac.soft_target(jnp.array([1.0, 2.0]), jnp.array([0.9, 0.0]), next_q, next_log_prob, 0.2)
    np.testing.assert_allclose(target, [1.0 + 0.9 * (1.0 + 0.2), 2.0], rtol=1e-6)
    log_prob = jnp.array([-1.0, 0.5])
    q_pi = jnp.array([[1.0, 2.0], [3.0, -1.0]])
    assert sac.actor_loss(log_prob, q_pi, 0.5) == pytest.approx(((0.5 * -1 - 1) + (0.5 * 0.5 + 1)) / 2)
    # d/d(log alpha) of -log alpha * (mean log pi + H) is -(mean log pi + H) = -(-0.25 - 2) = 2.25.
    grad = jax.grad(sac.temperature_loss)(jnp.float32(0.3), log_prob, -2.0)
    assert grad == pytest.approx(2.25)


def test_sacs_temperature_takes_one_adam_step_against_the_entropy_gap():
    agent = tiny_agent("sac", init_temperature=0.5)
    state = filled(agent, agent.init(jax.random.key(0)))
    u = jax.random.uniform(jax.random.key(1), (agent.update_noise_size,))
    after = agent.update(state, True, u)
    b = agent.config.batch_size
    rows = np.minimum(np.floor(np.asarray(u[:b]) * 32).astype(int), 31)  # 32 rows written, one env
    obs = state.buffer.obs[rows, 0]
    mean, log_std = agent.actor.apply(state.params["actor"], obs)
    eps = normals(u[b:]).reshape(2, b, 2)[1]
    _, log_prob = sac.squashed_gaussian(mean, log_std, eps)
    gap = float(jnp.mean(log_prob)) + agent.target_entropy  # > 0: entropy below target, alpha must rise
    # Adam's first step moves by the learning rate against the gradient's sign: -(gap) * -1.
    expected = math.log(0.5) + agent.config.learning_rate * np.sign(gap)
    assert float(after.log_temperature) == pytest.approx(expected, abs=1e-6)


def test_the_squashed_gaussians_log_probability_matches_the_sampled_density():
    mean, log_std = jnp.array([0.4]), jnp.array([math.log(0.8)])
    eps = jax.random.normal(jax.random.key(0), (400_000, 1))
    actions, log_prob = jax.vmap(lambda e: sac.squashed_gaussian(mean, log_std, e))(eps)
    counts, edges = np.histogram(np.asarray(actions[:, 0]), bins=40, range=(-0.9, 0.9))
    sampled = counts / (len(eps) * (edges[1] - edges[0]))
    centres = jnp.asarray((edges[:-1] + edges[1:]) / 2)
    # The density at a = tanh(u): invert, then the change of variables the function claims.
    u = jnp.arctanh(centres)
    claimed = np.exp(np.asarray(jax.vmap(lambda x: sac.squashed_gaussian(mean, log_std, (x[None] - mean) / 0.8)[1])(u)))
    np.testing.assert_allclose(sampled, claimed, rtol=0.05)
    # And at the samples themselves, log pi is the Gaussian's log density minus log |da/du|.
    u0 = mean + 0.8 * eps[:5, 0:1]
    gaussian = -0.5 * eps[:5, 0] ** 2 - math.log(0.8) - 0.5 * math.log(2 * math.pi)
    np.testing.assert_allclose(log_prob[:5], gaussian - np.log(1 - np.tanh(u0[:, 0]) ** 2), rtol=1e-4)


# -- the Box -------------------------------------------------------------------------------------
def test_actions_are_rescaled_to_the_boxs_bounds_and_back():
    low, high = BOX.action_low, BOX.action_high
    np.testing.assert_allclose(to_box(jnp.array([-1.0, -1.0]), low, high), [-1.0, 0.0])
    np.testing.assert_allclose(to_box(jnp.array([1.0, 1.0]), low, high), [3.0, 10.0])
    np.testing.assert_allclose(to_box(jnp.array([0.0, 0.5]), low, high), [1.0, 7.5])
    a = jnp.array([-0.3, 0.8])
    np.testing.assert_allclose(from_box(to_box(a, low, high), low, high), a, atol=1e-6)
    for rule in ("td3", "sac"):
        agent = tiny_agent(rule)
        state = agent.init(jax.random.key(2))
        obs = jax.random.normal(jax.random.key(3), (50, 2)) * 10
        u = jax.random.uniform(jax.random.key(4), (50, 2))
        for explore in (False, True):
            actions = np.asarray(jax.vmap(lambda o, uu: agent.act(state, o, uu, explore))(obs, u))
            assert actions.shape == (50, 2)
            assert (actions >= np.array(low) - 1e-6).all() and (actions <= np.array(high) + 1e-6).all()
        # Before learning_starts the action is uniform in the Box: low + u * (high - low).
        waiting = dataclasses.replace(agent.config, learning_starts=5)
        warm = ActorCriticAgent(waiting, agent.continuous, BOX, rule=rule)
        np.testing.assert_allclose(warm.act(state, obs[0], u[0]), np.array(low) + np.asarray(u[0]) * np.array([4, 10]),
                                   rtol=1e-5)


def filled(agent, state):
    """`state` with 32 random transitions of the Box env in its buffer."""
    from qlearn.agents.base import Transition

    key = jax.random.key(5)
    for i in range(32):
        key, k1, k2, k3 = jax.random.split(key, 4)
        obs = jax.random.normal(k1, (1, 2))
        action = to_box(jax.random.uniform(k2, (1, 2), minval=-1, maxval=1), BOX.action_low, BOX.action_high)
        t = Transition(obs=obs, action=action, reward=jax.random.normal(k3, (1,)), next_obs=obs + 0.1,
                       terminated=jnp.array([i % 7 == 6]), truncated=jnp.array([False]),
                       next_action=jnp.array([-1]), mask=jnp.ones(1))
        state = agent.observe(state, t)
    return state


# -- skipped learn rounds ------------------------------------------------------------------------
def test_a_learn_round_with_no_lane_ready_is_skipped_and_changes_nothing_it_would_not():
    from qlearn.training.deep_loop import any_lane, learn_round
    from qlearn.training.lanes import LANE_AXIS

    flags = jnp.array([False, True])
    np.testing.assert_array_equal(jax.vmap(any_lane, axis_name=LANE_AXIS)(flags), [True, True])
    np.testing.assert_array_equal(jax.vmap(any_lane, axis_name=LANE_AXIS)(jnp.array([False, False])), [False, False])
    assert bool(any_lane(jnp.array(True)))  # one lane, unbatched
    agent = tiny_agent("td3", policy_delay=1)
    waiting = ActorCriticAgent(dataclasses.replace(agent.config, learning_starts=20, gradient_steps=2),
                               agent.continuous, BOX, rule="td3")
    one = filled(waiting, waiting.init(jax.random.key(0)))  # 32 steps taken: past learning_starts
    lanes = jax.tree.map(lambda *x: jnp.stack(x), one, one.replace(step=jnp.int32(10)))  # lane 1 not yet
    noise = jax.random.uniform(jax.random.key(1), (2, 2, waiting.update_noise_size))
    plain = jax.vmap(lambda s, u: jax.lax.scan(lambda s, x: (waiting.update(s, True, x), None), s, u)[0])(lanes, noise)
    skipping = jax.vmap(lambda s, u: learn_round(waiting, s, True, u), axis_name=LANE_AXIS)
    for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(skipping(lanes, noise))):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    assert int(plain.updates[0]) == 2 and int(plain.updates[1]) == 0
    idle = lanes.replace(step=jnp.int32([10, 10]))
    for a, b in zip(jax.tree.leaves(idle), jax.tree.leaves(skipping(idle, noise))):
        assert np.array_equal(np.asarray(a), np.asarray(b))


# -- training: exact resume ----------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_a_stopped_pendulum_run_resumes_to_the_uninterrupted_bits(algo):
    config = qlearn.TrainConfig(env="Pendulum-v1", algo=algo, seeds=2, steps=800, episodes=10, eval_every=400,
                                solve_episodes=2, dqn={"hidden": (16,), "buffer_size": 1000, "batch_size": 16,
                                                       "learning_starts": 200})
    whole = qlearn.train(config)
    first = qlearn.train(config, on_chunk=lambda result: True)  # stops after its first chunk
    assert int(np.asarray(first.lanes.agent.step).max()) < 800
    resumed = qlearn.train(config, resume=progress_of(first))
    for a, b in zip(jax.tree.leaves(whole.lanes), jax.tree.leaves(resumed.lanes)):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    for a, b in zip(jax.tree.leaves(whole.best_params), jax.tree.leaves(resumed.best_params)):
        assert np.array_equal(np.asarray(a), np.asarray(b))


# -- refusals ------------------------------------------------------------------------------------
@pytest.mark.parametrize("options, pattern", [
    ({"env": "CartPole-v1", "algo": "td3"}, r"CartPole-v1 has discrete actions and td3 acts in a continuous \(Box\)"),
    ({"env": "Pendulum-v1", "algo": "sac", "dqn": {"dueling": True}}, r"dueling=True is a DQN setting that sac"),
    ({"env": "Pendulum-v1", "algo": "td3", "continuous": {"policy_delay": 0}}, r"policy_delay must be a whole number"),
    ({"env": "Pendulum-v1", "algo": "dqn", "continuous": {"policy_delay": 3}}, r"continuous settings are TD3's and SAC's"),
    ({"env": "Pendulum-v1", "algo": "td3", "dqn": {"buffer_size": 10**11}}, r"TD3 with a replay buffer of"),
])
def test_refusals_are_one_sentence(options, pattern):
    with pytest.raises(QlearnError, match=pattern) as refusal:
        qlearn.train(qlearn.TrainConfig(seeds=1, steps=10, **options))
    assert "\n" not in str(refusal.value)
