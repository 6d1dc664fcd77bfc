"""Distributional DQN's targets and losses: C51 (Bellemare et al. 2017) and QR-DQN (Dabney et al.
2018), pure functions batched over B.

The network's head (`qlearn.agents.networks.DistributionalMLP.distribution`) gives [B, A, N]:
C51's logits over N fixed atoms z, or QR-DQN's N quantile values. `discount` is what the replay
batch gives (gamma^m for an m-step return, 0 where the last step terminated), so n-step returns
and time limits behave as in `qlearn.agents.td`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from qlearn.agents.td import huber


def expected_values(head, kind: str, support=None):
    """[..., A] the means of a distributional head [..., A, N]: sum_i softmax(logits)_i z_i (C51,
    on `support` z), or the quantiles' mean (QR)."""
    if kind == "qr":
        return head.mean(axis=-1)
    return jnp.sum(jax.nn.softmax(head, axis=-1) * support, axis=-1)


def greedy_next(values_next, head_next):
    """[B, N] the next state's distribution under a* = argmax_a of `values_next` [B, A] (the
    target network's means, or the online network's for double targets as Rainbow does);
    `head_next` [B, A, N] the target network's head."""
    choice = jnp.argmax(values_next, axis=-1)
    return jnp.take_along_axis(head_next, choice[:, None, None], axis=1)[:, 0]


def c51_projection(reward, discount, next_probs, support):
    """[B, N] the projected Bellman target Phi(r + discount * z) of C51.

    Each atom z_j of the next distribution moves to Tz_j = r + discount * z_j, clipped to
    [v_min, v_max], and its probability splits between the two atoms around it in proportion to
    closeness: m_i = sum_j p_j * max(0, 1 - |Tz_j - z_i| / dz), the hat-function form of the
    paper's floor/ceil projection (no scatter, exact where Tz_j lands on an atom).

    Args:
        reward: [B]. discount: [B] (0 at a terminal: all mass on the atom nearest r).
        next_probs: [B, N] p_j, the next state's probabilities under a*. support: [N] atoms z.
    """
    v_min, v_max = support[0], support[-1]
    dz = (v_max - v_min) / (support.shape[0] - 1)
    moved = jnp.clip(reward[:, None] + discount[:, None] * support[None, :], v_min, v_max)  # [B, N] Tz_j
    weight = jnp.clip(1.0 - jnp.abs(moved[:, None, :] - support[None, :, None]) / dz, 0.0, 1.0)  # [B, i, j]
    return jnp.sum(weight * next_probs[:, None, :], axis=-1)


def c51_loss(logits, action, target_probs, weights=None):
    """(loss, cross-entropy [B]) of C51: -sum_i m_i log p_i(s, a), its mean weighted by `weights`
    (PER's importance weights), and the per-sample cross-entropy, Rainbow's priority.

    Args:
        logits: [B, A, N] the online network's head at s. action: [B] int32.
        target_probs: [B, N] the projected target m (gradients never flow into it).
    """
    taken = jnp.take_along_axis(logits, jnp.asarray(action, jnp.int32)[:, None, None], axis=1)[:, 0]
    cross_entropy = -jnp.sum(jax.lax.stop_gradient(target_probs) * jax.nn.log_softmax(taken, axis=-1), axis=-1)
    per_sample = cross_entropy if weights is None else weights * cross_entropy
    return jnp.mean(per_sample), cross_entropy


def quantile_midpoints(n: int) -> jax.Array:
    """[N] the quantile fractions tau_i = (2i + 1) / (2N) each output estimates."""
    return (2.0 * jnp.arange(n, dtype=jnp.float32) + 1.0) / (2.0 * n)


def quantile_huber_loss(quantiles, action, target_quantiles, weights=None, kappa: float = 1.0):
    """(loss, TD error [B]) of QR-DQN: the quantile Huber loss with kappa 1,

        rho_i(u) = |tau_i - 1{u < 0}| * huber_kappa(u) / kappa,   u_ij = T theta_j - theta_i,
        loss = mean over B of sum_i mean_j rho_i(u_ij).

    Args:
        quantiles: [B, A, N] the online network's quantiles at s. action: [B] int32.
        target_quantiles: [B, N] r + discount * theta_j(s', a*) (gradients never flow into it).
        weights: [B] per-sample weights, or None.

    Returns:
        The loss and mean_j T theta_j - mean_i theta_i [B] (the error of the means).
    """
    taken = jnp.take_along_axis(quantiles, jnp.asarray(action, jnp.int32)[:, None, None], axis=1)[:, 0]  # [B, N]
    target = jax.lax.stop_gradient(target_quantiles)
    u = target[:, None, :] - taken[:, :, None]  # [B, i, j]
    tau = quantile_midpoints(taken.shape[-1])[None, :, None]
    rho = jnp.abs(tau - (u < 0).astype(jnp.float32)) * huber(u, kappa) / kappa
    per_sample = jnp.sum(jnp.mean(rho, axis=-1), axis=-1)
    if weights is not None:
        per_sample = weights * per_sample
    return jnp.mean(per_sample), target.mean(axis=-1) - taken.mean(axis=-1)
