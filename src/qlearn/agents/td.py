"""DQN's targets, losses and target-network updates: pure functions, batched over B.

`discount` is whatever the replay batch gives: gamma^m for an m-step return, 0 where the last step
terminated. A truncated step keeps its discount, so a time limit bootstraps as usual.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

LOSSES = ("huber", "mse", "sum-squares")


def dqn_target(reward, discount, q_next_target, q_next_online=None, double: bool = False, terminated=None,
               scale: float = 1.0):
    """[B] r + discount * Q_target(s', a*) with a* = argmax_a of Q_target (DQN) or of Q_online.

    Args:
        reward: [B] (n-step) rewards. discount: [B] discounts (gamma^m, or 0 at a terminal).
        q_next_target: [B, A] the target network's Q-values at s'.
        q_next_online: [B, A] the online network's Q-values at s'; needed when `double`.
        double: static; True is Double DQN (van Hasselt et al. 2016): the online network picks
            the action, the target network values it.
        terminated: [B] bool, where the last step terminated; needed when `scale` is not 1.
        scale: static; the whole target of a step that did not terminate is multiplied by it:
            scale * (r + discount * Q(s', a*)), r alone where it terminated. 1 is DQN's target;
            the book's chapter 6 code scales by its alpha, 0.1 (`q_update = alpha * (reward +
            gamma * max Q(s'))`), which makes the fixed point Q = 0.1 * r + 0.1 * gamma * max Q:
            rewards shrunk tenfold and a discount of 0.1 * gamma.
    """
    if double:
        if q_next_online is None:
            raise ValueError("dqn_target(double=True) needs q_next_online, the online Q-values at s'.")
        choice = jnp.argmax(q_next_online, axis=-1)
        value = jnp.take_along_axis(q_next_target, choice[..., None], axis=-1)[..., 0]
    else:
        value = jnp.max(q_next_target, axis=-1)
    target = reward + discount * value
    if scale == 1.0:
        return target
    if terminated is None:
        raise ValueError("dqn_target(scale != 1) needs terminated, the flags of the last step.")
    return jnp.where(terminated, reward, scale * target)


def huber(x, delta=1.0):
    """Elementwise Huber loss: x^2 / 2 for |x| <= delta, delta * (|x| - delta / 2) beyond."""
    abs_x = jnp.abs(x)
    quadratic = jnp.minimum(abs_x, delta)
    return 0.5 * quadratic**2 + delta * (abs_x - quadratic)


def td_loss(q, action, target, weights=None, kind: str = "huber", huber_delta=1.0):
    """(loss scalar, td_error [B]) of Q(s, a) against a fixed target.

    Args:
        q: [B, A] online Q-values at s. action: [B] int32 actions taken. target: [B] TD targets
            (gradients never flow into them: they are stop_gradient'ed here).
        weights: [B] importance weights (PER), or None for all ones.
        kind: static, "huber" (mean of weights * huber(td)), "mse" (0.5 * mean of weights * td^2)
            or "sum-squares" (sum of weights * td^2, no 1/2 and no mean: the book's chapter 5
            `tf.reduce_sum(tf.square(next_Q - Q_output))`, whose gradient is 2 * B times mse's).
        huber_delta: where the Huber loss turns from quadratic to linear.

    Returns:
        The loss, a mean over B (a sum for "sum-squares"; not normalised by the weights' sum),
        and td_error = target - Q(s, a), [B], e.g. for `replay_update_priorities`.
    """
    if kind not in LOSSES:
        raise ValueError(f"Unknown TD loss kind {kind!r}; choose one of {', '.join(LOSSES)}.")
    q_taken = jnp.take_along_axis(q, jnp.asarray(action, jnp.int32)[..., None], axis=-1)[..., 0]
    td_error = jax.lax.stop_gradient(target) - q_taken
    if kind == "huber":
        per_sample = huber(td_error, huber_delta)
    else:
        per_sample = td_error**2 if kind == "sum-squares" else 0.5 * td_error**2
    if weights is not None:
        per_sample = weights * per_sample
    total = jnp.sum(per_sample) if kind == "sum-squares" else jnp.mean(per_sample)
    return total, td_error


def polyak(target_params, online_params, tau, keep=None):
    """tau * online + keep * target, leaf by leaf, with keep = 1 - tau unless given (tau = 1
    copies the online network).

    `keep` lets a caller whose tau is a float32 array pass 1 - tau rounded from double precision,
    as a Python-number tau gives it: 1 - tau computed in float32 differs in the last bit for 41%
    of the taus 0.001, 0.002, ..., 1.
    """
    keep = 1.0 - tau if keep is None else keep
    return jax.tree.map(lambda t, o: (tau * o + keep * t).astype(t.dtype), target_params, online_params)


def hard_update(target_params, online_params, do_update):
    """The online params where `do_update` (a bool array, e.g. step % period == 0), else target."""
    return jax.tree.map(lambda t, o: jnp.where(do_update, o, t), target_params, online_params)
