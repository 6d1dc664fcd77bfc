"""DQN targets, TD losses and target-network updates against numbers worked out by hand.

The next-state Q-values used for the targets (B = 2 samples, A = 3 actions) are

    q_next_target = [[1, 5, 3],      sample 0: target argmax 1 (value 5)
                     [2, 0, 4]]      sample 1: target argmax 2 (value 4)
    q_next_online = [[0, 1, 9],      sample 0: online argmax 2 -> target values it at 3
                     [7, 0, 1]]      sample 1: online argmax 0 -> target values it at 2

so plain and Double DQN give different numbers on both samples. Every value below is exact in
float32 unless a tolerance says otherwise.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qlearn.agents.td import dqn_target, hard_update, huber, polyak, td_loss

Q_NEXT_TARGET = jnp.array([[1.0, 5.0, 3.0], [2.0, 0.0, 4.0]])
Q_NEXT_ONLINE = jnp.array([[0.0, 1.0, 9.0], [7.0, 0.0, 1.0]])
REWARD = jnp.array([1.0, 2.0])


# -- dqn_target ----------------------------------------------------------------------------------
def test_plain_target_bootstraps_from_the_target_networks_max():
    discount = jnp.array([0.5, 0.25])
    # 1 + 0.5 * 5 = 3.5;  2 + 0.25 * 4 = 3
    np.testing.assert_array_equal(dqn_target(REWARD, discount, Q_NEXT_TARGET), [3.5, 3.0])


def test_double_target_lets_the_online_network_pick_and_the_target_network_value():
    discount = jnp.array([0.5, 0.25])
    # 1 + 0.5 * Q_target[0, 2] = 1 + 0.5 * 3 = 2.5;  2 + 0.25 * Q_target[1, 0] = 2 + 0.25 * 2 = 2.5
    double = dqn_target(REWARD, discount, Q_NEXT_TARGET, Q_NEXT_ONLINE, double=True)
    np.testing.assert_array_equal(double, [2.5, 2.5])
    # the online values are ignored unless double=True
    np.testing.assert_array_equal(dqn_target(REWARD, discount, Q_NEXT_TARGET, Q_NEXT_ONLINE), [3.5, 3.0])


def test_double_target_needs_the_online_values():
    with pytest.raises(ValueError, match="q_next_online"):
        dqn_target(REWARD, jnp.ones(2), Q_NEXT_TARGET, double=True)


@pytest.mark.parametrize("double", [False, True])
def test_terminated_target_is_the_reward(double):
    # a terminal step has discount 0 (the replay batch sets it): nothing is bootstrapped
    target = dqn_target(REWARD, jnp.zeros(2), Q_NEXT_TARGET, Q_NEXT_ONLINE, double=double)
    np.testing.assert_array_equal(target, [1.0, 2.0])


def test_truncated_target_still_bootstraps():
    # a time limit keeps discount gamma = 0.9 on sample 0; sample 1 terminated (discount 0)
    discount = jnp.array([0.9, 0.0])
    target = dqn_target(REWARD, discount, Q_NEXT_TARGET)
    np.testing.assert_allclose(target, [1.0 + 0.9 * 5.0, 2.0], rtol=1e-7)   # [5.5, 2]


def test_n_step_discounts_scale_the_bootstrap():
    # 3-step return with gamma = 0.9: discount 0.729;  2-step cut by truncation: 0.81
    discount = jnp.array([0.9**3, 0.9**2])
    reward = jnp.array([2.71, 1.9])   # 1 + 0.9 + 0.81,  1 + 0.9
    target = dqn_target(reward, discount, Q_NEXT_TARGET, Q_NEXT_ONLINE, double=True)
    # 2.71 + 0.729 * 3 = 4.897;  1.9 + 0.81 * 2 = 3.52
    np.testing.assert_allclose(target, [4.897, 3.52], rtol=1e-6)


def test_target_is_jittable_with_double_static():
    fn = jax.jit(dqn_target, static_argnames="double")
    np.testing.assert_array_equal(fn(REWARD, jnp.array([0.5, 0.25]), Q_NEXT_TARGET, Q_NEXT_ONLINE, double=True),
                                  [2.5, 2.5])


# -- td_loss -------------------------------------------------------------------------------------
# q = [[1, 2], [0, 3], [4, 4]], actions [1, 0, 1] -> Q(s, a) = [2, 0, 4];
# targets [2.5, -2, 4.25] -> td_error = target - Q(s, a) = [0.5, -2, 0.25]
Q = jnp.array([[1.0, 2.0], [0.0, 3.0], [4.0, 4.0]])
ACTION = jnp.array([1, 0, 1], jnp.int32)
TARGET = jnp.array([2.5, -2.0, 4.25])


def test_td_error_is_target_minus_q_of_the_action_taken():
    _, td_error = td_loss(Q, ACTION, TARGET)
    np.testing.assert_array_equal(td_error, [0.5, -2.0, 0.25])


def test_huber_loss_on_hand_numbers():
    # huber with delta 1: 0.5 * 0.5^2 = 0.125;  |-2| > 1: 1 * (2 - 0.5) = 1.5;  0.5 * 0.25^2 = 0.03125
    loss, _ = td_loss(Q, ACTION, TARGET, kind="huber")
    np.testing.assert_allclose(loss, (0.125 + 1.5 + 0.03125) / 3, rtol=1e-7)
    # delta 2 keeps -2 on the quadratic side: 0.5 * 4 = 2
    loss, _ = td_loss(Q, ACTION, TARGET, kind="huber", huber_delta=2.0)
    np.testing.assert_allclose(loss, (0.125 + 2.0 + 0.03125) / 3, rtol=1e-7)


def test_mse_loss_on_hand_numbers():
    # 0.5 * mean(0.25, 4, 0.0625) = 0.5 * 4.3125 / 3 = 0.71875
    loss, _ = td_loss(Q, ACTION, TARGET, kind="mse")
    np.testing.assert_allclose(loss, 0.71875, rtol=1e-7)


def test_weights_scale_each_sample():
    weights = jnp.array([1.0, 0.5, 2.0])
    # huber: (1 * 0.125 + 0.5 * 1.5 + 2 * 0.03125) / 3 = 0.9375 / 3 = 0.3125
    loss, _ = td_loss(Q, ACTION, TARGET, weights, kind="huber")
    np.testing.assert_allclose(loss, 0.3125, rtol=1e-7)
    # mse: 0.5 * (0.25 + 0.5 * 4 + 2 * 0.0625) / 3 = 0.5 * 2.375 / 3
    loss, _ = td_loss(Q, ACTION, TARGET, weights, kind="mse")
    np.testing.assert_allclose(loss, 0.5 * 2.375 / 3, rtol=1e-7)


def test_unknown_loss_kind_is_refused():
    with pytest.raises(ValueError, match="huber, mse"):
        td_loss(Q, ACTION, TARGET, kind="l1")


def test_huber_is_quadratic_then_linear():
    np.testing.assert_array_equal(huber(jnp.array([0.0, 0.5, -1.0, 3.0])), [0.0, 0.125, 0.5, 2.5])


def test_gradient_reaches_q_of_the_action_taken_only():
    grad = jax.grad(lambda q: td_loss(q, ACTION, TARGET)[0])(Q)
    # d/dQ(s,a) huber(target - Q(s,a)) / B = -clip(td, -1, 1) / 3: [-0.5, +1, -0.25] / 3
    expected = np.array([[0.0, -0.5], [1.0, 0.0], [0.0, -0.25]]) / 3
    np.testing.assert_allclose(grad, expected, rtol=1e-6)


@pytest.mark.parametrize("kind", ["huber", "mse"])
@pytest.mark.parametrize("double", [False, True])
def test_no_gradient_flows_through_the_target(kind, double):
    q = jnp.array([[1.0, 2.0], [0.0, 3.0]])
    action = jnp.array([1, 0], jnp.int32)

    def loss(q_next_target, q_next_online):
        target = dqn_target(REWARD, jnp.array([0.5, 0.25]), q_next_target, q_next_online, double=double)
        return td_loss(q, action, target, kind=kind)[0]

    g_target, g_online = jax.grad(loss, argnums=(0, 1))(Q_NEXT_TARGET, Q_NEXT_ONLINE)
    np.testing.assert_array_equal(g_target, np.zeros((2, 3)))
    np.testing.assert_array_equal(g_online, np.zeros((2, 3)))
    # and the same loss does have a gradient in q, so the zero above is not vacuous
    assert np.abs(jax.grad(lambda q: td_loss(q, action, dqn_target(
        REWARD, jnp.array([0.5, 0.25]), Q_NEXT_TARGET), kind=kind)[0])(q)).sum() > 0


# -- target networks ---------------------------------------------------------------------------
TARGET_PARAMS = {"w": jnp.array([0.0, 10.0]), "b": {"bias": jnp.float32(4.0)}}
ONLINE_PARAMS = {"w": jnp.array([2.0, 20.0]), "b": {"bias": jnp.float32(8.0)}}


def test_polyak_mixes_leaf_by_leaf():
    # 0.25 * online + 0.75 * target: w = [0.5, 12.5], bias = 2 + 3 = 5
    mixed = polyak(TARGET_PARAMS, ONLINE_PARAMS, 0.25)
    np.testing.assert_array_equal(mixed["w"], [0.5, 12.5])
    np.testing.assert_array_equal(mixed["b"]["bias"], 5.0)
    assert jax.tree.structure(mixed) == jax.tree.structure(TARGET_PARAMS)
    np.testing.assert_array_equal(polyak(TARGET_PARAMS, ONLINE_PARAMS, 1.0)["w"], [2.0, 20.0])
    np.testing.assert_array_equal(polyak(TARGET_PARAMS, ONLINE_PARAMS, 0.0)["w"], [0.0, 10.0])


def test_hard_update_selects_under_jit():
    update = jax.jit(hard_update)
    copied = update(TARGET_PARAMS, ONLINE_PARAMS, jnp.bool_(True))
    kept = update(TARGET_PARAMS, ONLINE_PARAMS, jnp.int32(7) % 5 == 0)
    np.testing.assert_array_equal(copied["w"], [2.0, 20.0])
    np.testing.assert_array_equal(copied["b"]["bias"], 8.0)
    np.testing.assert_array_equal(kept["w"], [0.0, 10.0])
    np.testing.assert_array_equal(kept["b"]["bias"], 4.0)


# -- the book's loss and update ------------------------------------------------------------------
def test_sum_squares_is_the_books_loss_and_its_gradient_is_twice_the_td_error():
    """tf.reduce_sum(tf.square(next_Q - Q)): no 1/2, no mean. On a one-hot linear Q-network
    Q(s, .) = W[s], the gradient by W[s, a] is -2 * (target - W[s, a]), summed over the batch."""
    w = jnp.array([[1.0, 2.0], [3.0, 4.0], [0.5, -1.0]])
    states, actions, targets = jnp.array([0, 2, 0]), jnp.array([1, 0, 1]), jnp.array([5.0, 1.5, 0.0])

    def loss(w, kind):
        return td_loss(w[states], actions, targets, kind=kind)[0]

    # td errors: 5 - 2 = 3, 1.5 - 0.5 = 1, 0 - 2 = -2; sum of squares 9 + 1 + 4 = 14
    assert float(loss(w, "sum-squares")) == 14.0
    expected = np.zeros((3, 2))
    expected[0, 1] = -2 * 3 + -2 * -2   # two samples of (0, 1): -2 * td each, summed
    expected[2, 0] = -2 * 1
    np.testing.assert_array_equal(jax.grad(loss)(w, "sum-squares"), expected)
    # mse is half the mean: its gradient is the sum-squares one over 2 * B
    np.testing.assert_allclose(jax.grad(loss)(w, "mse"), expected / 6, rtol=1e-6)


def test_a_scaled_target_is_the_books_chapter_6_update():
    """q_update = alpha * (reward + gamma * max Q(s')) unless done, else reward."""
    discount, terminated = jnp.array([0.5, 0.0]), jnp.array([False, True])
    # sample 0: 0.1 * (1 + 0.5 * 5) = 0.35; sample 1 terminated: its reward, 2, unscaled
    scaled = dqn_target(REWARD, discount, Q_NEXT_TARGET, terminated=terminated, scale=0.1)
    np.testing.assert_allclose(scaled, [0.35, 2.0], rtol=1e-6)
    with pytest.raises(ValueError, match="needs terminated"):
        dqn_target(REWARD, discount, Q_NEXT_TARGET, scale=0.1)
