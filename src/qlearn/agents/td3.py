"""TD3's update rules (Fujimoto et al. 2018, "Addressing Function Approximation Error in
Actor-Critic Methods") as small pure functions over a batch; `qlearn.agents.actor_critic.td3_step`
composes them into one gradient step.

The target of a transition (s, a, r, s') with discount d (gamma, or 0 where s' is terminal):

    a' = clip(pi_target(s') + clip(sigma * eps, -c, c), -1, 1),   eps ~ N(0, I)
    y  = r + d * min(Q1_target(s', a'), Q2_target(s', a'))

The critics regress on y; every `policy_delay` steps the actor climbs Q1(s, pi(s)) and the targets
move by Polyak averaging.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def smoothed_action(target_action: jax.Array, eps: jax.Array, policy_noise, noise_clip) -> jax.Array:
    """[B, A] the target policy's action with clipped Gaussian noise, kept in [-1, 1].

    `target_action` [B, A] in [-1, 1]; `eps` [B, A] standard normal draws."""
    noise = jnp.clip(policy_noise * eps, -noise_clip, noise_clip)
    return jnp.clip(target_action + noise, -1.0, 1.0)


def clipped_double_q_target(reward: jax.Array, discount: jax.Array, next_q: jax.Array) -> jax.Array:
    """[B] r + d * min over the twin critics' [B, 2] next values (no gradient flows into it)."""
    return jax.lax.stop_gradient(reward + discount * jnp.min(next_q, axis=-1))


def critic_loss(q: jax.Array, target: jax.Array) -> jax.Array:
    """The twin critics' loss: the sum over both of the mean squared error to the target."""
    return jnp.sum(jnp.mean((q - target[:, None]) ** 2, axis=0))


def actor_loss(q_pi: jax.Array) -> jax.Array:
    """-mean Q1(s, pi(s)) from the critics' [B, 2] values of the actor's actions."""
    return -jnp.mean(q_pi[:, 0])
