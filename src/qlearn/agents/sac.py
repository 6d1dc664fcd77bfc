"""SAC's update rules (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications") as
small pure functions over a batch; `qlearn.agents.actor_critic.sac_step` composes them.

The policy is a Gaussian squashed by tanh: u = mu(s) + sigma(s) * eps, a = tanh(u), with the
change of variables

    log pi(a | s) = sum_i [ log N(u_i; mu_i, sigma_i) - log(1 - tanh(u_i)^2) ]

The soft target, with the temperature alpha and a' ~ pi(. | s'):

    y = r + d * (min(Q1_target(s', a'), Q2_target(s', a')) - alpha * log pi(a' | s'))

The actor minimises alpha * log pi(a | s) - min Q(s, a); the temperature minimises
-log(alpha) * (log pi(a | s) + target_entropy), which raises alpha while the policy's entropy is
below the target and lowers it above.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def log_one_minus_tanh_squared(u: jax.Array) -> jax.Array:
    """log(1 - tanh(u)^2), computed stably as 2 * (log 2 - u - softplus(-2u))."""
    return 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def squashed_gaussian(mean: jax.Array, log_std: jax.Array, eps: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(a [..., A] = tanh(mean + std * eps), log pi(a) [...] summed over the action dimensions)."""
    u = mean + jnp.exp(log_std) * eps
    gaussian = -0.5 * eps**2 - log_std - _LOG_SQRT_2PI
    return jnp.tanh(u), jnp.sum(gaussian - log_one_minus_tanh_squared(u), axis=-1)


def soft_target(reward: jax.Array, discount: jax.Array, next_q: jax.Array, next_log_prob: jax.Array,
                temperature) -> jax.Array:
    """[B] r + d * (min of the twin [B, 2] next values - alpha * log pi(a' | s')), no gradient."""
    return jax.lax.stop_gradient(reward + discount * (jnp.min(next_q, axis=-1) - temperature * next_log_prob))


def critic_loss(q: jax.Array, target: jax.Array) -> jax.Array:
    """The twin critics' loss: half the sum over both of the mean squared error."""
    return 0.5 * jnp.sum(jnp.mean((q - target[:, None]) ** 2, axis=0))


def actor_loss(log_prob: jax.Array, q_pi: jax.Array, temperature) -> jax.Array:
    """mean(alpha * log pi(a | s) - min Q(s, a)) over the batch (a the actor's own sample)."""
    return jnp.mean(temperature * log_prob - jnp.min(q_pi, axis=-1))


def temperature_loss(log_temperature: jax.Array, log_prob: jax.Array, target_entropy: float) -> jax.Array:
    """-mean(log alpha * (log pi(a | s) + target_entropy)); its gradient in log alpha is
    -(mean log pi + target_entropy) = entropy - target_entropy."""
    return -jnp.mean(log_temperature * jax.lax.stop_gradient(log_prob + target_entropy))
