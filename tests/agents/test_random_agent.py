"""The random baseline: uniform actions, exact policy, counters only."""

import jax
import jax.numpy as jnp
import numpy as np

from qlearn import agents
from qlearn.agents.base import Transition
from qlearn.envs.core import EnvSpec

SPEC = EnvSpec("probe", n_actions=6, n_states=3)


def test_act_is_uniform_over_a_grid_of_uniforms():
    agent = agents.random()
    state = agent.init(jax.random.key(0), SPEC)
    n = 6000
    u = (jnp.arange(n) + 0.5) / n
    actions = np.asarray(jax.vmap(lambda x: agent.act(state, 0, x))(u))
    # floor(u * 6): each action owns exactly 1/6 of [0, 1), i.e. 1000 of the 6000 midpoints
    np.testing.assert_array_equal(np.bincount(actions, minlength=6), [1000] * 6)
    # the largest float32 below 1 still gives a valid action
    assert int(agent.act(state, 0, jnp.float32(np.nextafter(np.float32(1), np.float32(0))))) == 5


def test_policy_probs_uniform_and_learn_only_counts():
    agent = agents.random()
    state = agent.init(jax.random.key(0), SPEC)
    np.testing.assert_array_equal(np.asarray(agent.policy_probs(state, 3)), np.full((3, 6), 1 / 6, np.float32))
    t = Transition(obs=jnp.int32(0), action=jnp.int32(1), reward=jnp.float32(5.0), next_obs=jnp.int32(1),
                   terminated=jnp.bool_(True), truncated=jnp.bool_(False), next_action=jnp.int32(-1),
                   mask=jnp.float32(1.0))
    state = agent.learn(state, t)
    assert (int(state.step), int(state.episode)) == (1, 1)
    state = agent.learn(state, t.replace(mask=jnp.float32(0.0)))
    assert (int(state.step), int(state.episode)) == (1, 1)


def test_policy_probs_compile_inside_the_evaluation_program():
    """Issue 17: the evaluation program traces the agent states, and `policy_probs` once called
    int() on a traced action count (a ConcretizationTypeError on `qlearn train Taxi-v4 --algo random`)."""
    agent = agents.random()
    states = jax.vmap(lambda key: agent.init(key, SPEC))(jax.random.split(jax.random.key(0), 4))
    probs = jax.jit(jax.vmap(lambda state: agent.policy_probs(state, 3)))(states)
    np.testing.assert_array_equal(np.asarray(probs), np.full((4, 3, 6), 1 / 6, np.float32))


def test_the_random_agent_on_taxi_is_evaluated_at_the_random_policy_exact_value():
    import qlearn

    result = qlearn.train(env="Taxi-v4", algo="random", episodes=20, seeds=4, eval_episodes=0)
    report = qlearn.evaluate(result, episodes=3)
    # Its greedy policy is the uniform one, so its exact return is the random baseline's (value iteration's).
    assert report["random"]["exact"] and len(report["per_seed_exact_mean_return"]) == 4
    np.testing.assert_allclose(report["per_seed_exact_mean_return"], report["random"]["mean_return"], rtol=1e-5)
