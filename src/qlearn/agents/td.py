"""DQN's targets, losses and target-network updates: pure functions, batched over B.

`discount` is whatever the replay batch gives: gamma^m for an m-step return, 0 where the last step
terminated. A truncated step keeps its discount, so a time limit bootstraps as usual.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

LOSSES = ("huber", "mse")


def dqn_target(reward, discount, q_next_target, q_next_online=None, double: bool = False):
    """[B] r + discount * Q_target(s', a*) with a* = argmax_a of Q_target (DQN) or of Q_online.

    Args:
        reward: [B] (n-step) rewards. discount: [B] discounts (gamma^m, or 0 at a terminal).
        q_next_target: [B, A] the target network's Q-values at s'.
        q_next_online: [B, A] the online network's Q-values at s'; needed when `double`.
        double: static; True is Double DQN (van Hasselt et al. 2016): the online network picks
            the action, the target network values it.
    """
    if double:
        if q_next_online is None:
            raise ValueError("dqn_target(double=True) needs q_next_online, the online Q-values at s'.")
        choice = jnp.argmax(q_next_online, axis=-1)
        value = jnp.take_along_axis(q_next_target, choice[..., None], axis=-1)[..., 0]
    else:
        value = jnp.max(q_next_target, axis=-1)
    return reward + discount * value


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
        kind: static, "huber" (mean of weights * huber(td)) or "mse" (0.5 * mean of weights * td^2).
        huber_delta: where the Huber loss turns from quadratic to linear.

    Returns:
        The loss, a mean over B (not normalised by the weights' sum), and td_error = target -
        Q(s, a), [B], e.g. for `replay_update_priorities`.
    """
    if kind not in LOSSES:
        raise ValueError(f"Unknown TD loss kind {kind!r}; choose one of {', '.join(LOSSES)}.")
    q_taken = jnp.take_along_axis(q, jnp.asarray(action, jnp.int32)[..., None], axis=-1)[..., 0]
    td_error = jax.lax.stop_gradient(target) - q_taken
    per_sample = huber(td_error, huber_delta) if kind == "huber" else 0.5 * td_error**2
    if weights is not None:
        per_sample = weights * per_sample
    return jnp.mean(per_sample), td_error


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
