"""Action selection from one row of Q-values, driven by a single uniform number.

Each rule takes the Q-values of one state, `q_row` [A], and one uniform `u` in [0, 1) and returns
an int32 action; callers vmap them. One uniform per decision (instead of a PRNG key) lets the
training loop draw a whole block of random numbers at once: drawing them step by step was half
the cost of a compiled tabular step.

Ties. `greedy` breaks ties between equal maxima uniformly at random by default. A zero-initialised
Q-table is all ties, and NumPy's `argmax` (first index), as the book uses, then always tries action
0 first; pass `tie_break="first"` to get exactly that.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

TIE_BREAKS = ("random", "first")
STRATEGIES = ("epsilon-greedy", "boltzmann", "greedy")


def greedy(q_row: jax.Array, u: jax.Array, tie_break: str = "random") -> jax.Array:
    """An action with the largest Q-value; among ties the `floor(u * n_ties)`-th (or the first)."""
    is_max = q_row == q_row.max()
    if tie_break == "first":
        return jnp.argmax(is_max).astype(jnp.int32)
    ties_so_far = jnp.cumsum(is_max)
    pick = jnp.floor(u * ties_so_far[-1])  # the last running count is the number of ties
    return jnp.argmax(ties_so_far > pick).astype(jnp.int32)


def epsilon_greedy(q_row: jax.Array, u: jax.Array, epsilon: jax.Array, tie_break: str = "random") -> jax.Array:
    """With probability epsilon a uniformly random action, else `greedy`.

    One uniform serves both draws: given `u < epsilon`, `u / epsilon` is again uniform in [0, 1)
    and picks the random action; otherwise `(u - epsilon) / (1 - epsilon)` breaks greedy ties.
    """
    n_actions = q_row.shape[-1]
    explore = u < epsilon
    random_action = jnp.minimum(jnp.floor(u / jnp.maximum(epsilon, 1e-30) * n_actions), n_actions - 1)
    rest = (u - epsilon) / jnp.maximum(1.0 - epsilon, 1e-30)
    return jnp.where(explore, random_action.astype(jnp.int32), greedy(q_row, rest, tie_break))


def boltzmann(q_row: jax.Array, u: jax.Array, temperature: jax.Array) -> jax.Array:
    """An action drawn with probability proportional to exp(Q / temperature)."""
    cumulative = jnp.cumsum(boltzmann_probs(q_row, temperature))
    return jnp.minimum(jnp.sum(cumulative <= u), q_row.shape[-1] - 1).astype(jnp.int32)


def greedy_probs(q_row: jax.Array, tie_break: str = "random") -> jax.Array:
    """[A] probabilities of `greedy`: uniform over the maxima (or all on the first)."""
    is_max = (q_row == q_row.max()).astype(q_row.dtype)
    if tie_break == "first":
        return jax.nn.one_hot(jnp.argmax(is_max), q_row.shape[-1], dtype=q_row.dtype)
    return is_max / is_max.sum()


def epsilon_greedy_probs(q_row: jax.Array, epsilon: jax.Array, tie_break: str = "random") -> jax.Array:
    """[A] probabilities of `epsilon_greedy` (the policy Expected SARSA averages over)."""
    n_actions = q_row.shape[-1]
    epsilon = jnp.asarray(epsilon, q_row.dtype)  # a float64 row's probabilities sum to 1 in float64
    return epsilon / n_actions + (1.0 - epsilon) * greedy_probs(q_row, tie_break)


def boltzmann_probs(q_row: jax.Array, temperature: jax.Array) -> jax.Array:
    """[A] softmax(Q / temperature), computed stably."""
    return jax.nn.softmax(q_row / jnp.maximum(temperature, 1e-30))
