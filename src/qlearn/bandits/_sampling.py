"""Fast exact samplers for the posteriors the strategies draw from, fed by blocks of random bits.

`jax.random.beta` runs a rejection loop per element and made about 0.1 million 10-armed Thompson
decisions a second here; the Marsaglia-Tsang gamma sampler below, vectorised over the whole block
and fed by one draw of random bits per step, is more than 20 times faster. A Beta(a, b) draw is
the ratio X / (X + Y) of two gamma draws X ~ Gamma(a), Y ~ Gamma(b).

Marsaglia-Tsang rejects a candidate with probability under 5 % (at shape 1; far less for larger
shapes). The first candidate of every element comes from the block; the few rejected elements are
redrawn from a small shared pool of fresh candidates in a `while_loop` that runs only while some
element is still rejected, so the result is exact, not an approximation.

No shape can make that loop spin: a shape below 1 or NaN (a posterior fed rewards outside
[0, 1]) is never accepted by Marsaglia-Tsang, so such elements are NaN at once, and the loop is
bounded by `max_retry_rounds` besides (far more rounds than valid shapes ever need).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

POOL = 64  # the fewest fresh candidates per retry round, shared by all rejected elements of the batch ...
POOL_SHARE = 16  # ... and at least one per this many elements: a big batch is not retried 64 at a time


CANDIDATES = 1  # Marsaglia-Tsang candidates drawn up front per gamma draw (more measured slower on CPU)


def bits(key: jax.Array, shape: tuple) -> jax.Array:
    """uint32 random bits of `shape` from XLA's RngBitGenerator, seeded by `key`.

    Threefry (JAX's default generator) costs about 15 ns a word on CPU, which was half the time of
    a Thompson step; the RngBitGenerator (Philox on CPU) is more than ten times cheaper. Its
    128-bit seed is four Threefry words of `key`, so the stream is still a function of the key.
    """
    seed = jax.random.bits(key, (4,), jnp.uint32)
    return jax.random.bits(jax.random.wrap_key_data(seed, impl="rbg"), shape, jnp.uint32)


def uniform_from_bits(bits: jax.Array) -> jax.Array:
    """uint32 bits -> float32 uniforms in [0, 1) (23 random mantissa bits)."""
    return jax.lax.bitcast_convert_type((bits >> 9) | jnp.uint32(0x3F800000), jnp.float32) - 1.0


def normal_from_uniform(u: jax.Array) -> jax.Array:
    """Standard normals from uniforms in [0, 1) by the inverse CDF, sqrt(2) * erfinv(2u - 1).

    The argument is shifted half a step, to the open interval (-1, 1) and symmetric about 0, as
    `jax.random.normal` does. Box-Muller (a log, a square root, a cosine and a sine per pair) was
    a third of a Thompson step here: XLA:CPU calls libm's scalar sinf and cosf one element at a
    time, while erfinv is a vectorised polynomial and a log.
    """
    return np.float32(np.sqrt(2.0)) * jax.lax.erf_inv(2.0 * u - np.float32(1.0 - 2.0**-23))


def _marsaglia_tsang(shape, z, u):
    """Candidate Gamma(shape >= 1) draws from normals z and uniforms u, and whether each is accepted."""
    d = shape - 1.0 / 3.0
    c = jax.lax.rsqrt(9.0 * d)
    v = (1.0 + c * z) ** 3
    safe_v = jnp.maximum(v, 1e-30)
    squeeze = u < 1.0 - 0.0331 * z**4
    exact = jnp.log(jnp.maximum(u, 1e-30)) < 0.5 * z**2 + d * (1.0 - safe_v + jnp.log(safe_v))
    return d * safe_v, (v > 0) & (squeeze | exact)


def gamma(shape: jax.Array, z: jax.Array, u: jax.Array, key: jax.Array) -> jax.Array:
    """Exact Gamma(shape, 1) draws for shapes >= 1, of any array shape [...].

    Args:
        shape: [...] float32 shape parameters, each >= 1.
        z: [K, ...] standard normals and u: [K, ...] uniforms in [0, 1): each element's first K
            candidates (a leading axis of 1 may be left out); the first accepted one is taken.
        key: PRNG key of the retry loop (drawn from only when all K candidates are rejected).
    Returns:
        [...] float32 gamma draws.
    """
    if not isinstance(z, (list, tuple)) and z.ndim == shape.ndim:
        z, u = [z], [u]
    valid = shape >= 1.0  # False for NaN too: those are NaN at once instead of retried for ever
    draw, ok = _marsaglia_tsang(shape, z[0], u[0])
    for k in range(1, len(z)):
        candidate, accepted = _marsaglia_tsang(shape, z[k], u[k])
        draw = jnp.where(ok, draw, candidate)
        ok = ok | accepted
    flat = _retry(shape.reshape(-1), draw.reshape(-1), (ok | ~valid).reshape(-1), key)
    return jnp.where(valid, flat.reshape(shape.shape), jnp.nan)


def pool_size(elements: int) -> int:
    """Fresh candidates per retry round for a batch of `elements` gamma draws: POOL, or one per
    POOL_SHARE elements if that is more. About 5 % of first candidates are rejected, so a pool of
    64 took elements / 1,300 rounds, each over the whole batch: hundreds for the 10^6 draws of a
    1,000-armed Thompson's probabilities (about 100 s here); a pool that grows with the batch
    takes a few."""
    return max(POOL, -(-elements // POOL_SHARE))


def max_retry_rounds(elements: int) -> int:
    """The retry loop's bound for a batch of `elements` gamma draws.

    Each round offers `pool_size` fresh candidates, each accepted with probability over 95 % at a
    valid shape, so even a batch rejected whole needs about elements / (0.95 pool) rounds; twice
    that plus 64 is never reached by valid shapes (the chance is below 1e-30) and ends any other loop.
    """
    return 2 * -(-elements // pool_size(elements)) + 64


def _retry(shape, draw, ok, key):
    """Redraw rejected elements from pools of POOL fresh candidates until all are accepted."""
    rounds, pool = max_retry_rounds(shape.size), pool_size(shape.size)

    def still_rejected(carry):
        return ~jnp.all(carry[1]) & (carry[2] < rounds)

    def redraw(carry):
        draw, ok, round_ = carry
        key_z, key_u = jax.random.split(jax.random.fold_in(key, round_))
        z = jax.random.normal(key_z, (pool,))
        u = jax.random.uniform(key_u, (pool,))
        rank = jnp.cumsum(~ok) - 1  # the k-th rejected element takes the k-th pool candidate
        slot = jnp.clip(rank, 0, pool - 1)
        candidate, accepted = _marsaglia_tsang(shape, z[slot], u[slot])
        fixed = ~ok & (rank < pool) & accepted
        return jnp.where(fixed, candidate, draw), ok | fixed, round_ + 1

    draw, ok, _ = jax.lax.while_loop(still_rejected, redraw, (draw, ok, jnp.int32(0)))
    return jnp.where(ok, draw, jnp.nan)


def beta(a: jax.Array, b: jax.Array, bits: jax.Array, key: jax.Array) -> jax.Array:
    """Exact Beta(a, b) draws for a, b >= 1 of shape [...], as X / (X + Y).

    Args:
        a, b: [...] float32 parameters, each >= 1.
        bits: [4K, ...] uint32 random bits, word-major (a short trailing axis is slow on CPU), four
            words per candidate: the normals of X's and Y's k-th candidates, then their
            acceptance uniforms. The first accepted of the K candidates is taken.
        key: PRNG key of the retry pool.
    """
    x, y = _gamma_pair(a, b, uniform_from_bits(bits), key)
    return x / (x + y)


def _gamma_pair(a, b, u, key):
    """Gamma(a) and Gamma(b) draws from uniforms u [4K, ...], four words per candidate."""
    candidates = range(u.shape[0] // 4)
    z_a = [normal_from_uniform(u[4 * k]) for k in candidates]
    z_b = [normal_from_uniform(u[4 * k + 1]) for k in candidates]
    u_a = [u[4 * k + 2] for k in candidates]
    u_b = [u[4 * k + 3] for k in candidates]
    return gamma(a, z_a, u_a, jax.random.fold_in(key, 0)), gamma(b, z_b, u_b, jax.random.fold_in(key, 1))


def beta_small_shapes(a, b, bits, key):
    """Beta(a, b) for any a, b > 0: Gamma(s) = Gamma(s + 1) * U^(1/s) lifts shapes below 1.

    Args as `beta`, with bits [4K + 2, ...] (two more words, last, for the lifting uniforms).
    """
    u = uniform_from_bits(bits)
    lift_a = jnp.where(a < 1, jnp.exp(jnp.log1p(-u[-2]) / a), 1.0)
    lift_b = jnp.where(b < 1, jnp.exp(jnp.log1p(-u[-1]) / b), 1.0)
    x, y = _gamma_pair(jnp.where(a < 1, a + 1, a), jnp.where(b < 1, b + 1, b), u[:-2], key)
    x, y = x * lift_a, y * lift_b
    return x / jnp.maximum(x + y, 1e-30)


def uniform(key: jax.Array, shape: tuple) -> jax.Array:
    """float32 uniforms in [0, 1) of `shape` from Philox bits (`bits`): `jax.random.uniform`
    without Threefry's per-call loop of small kernels inside a simulation's scan on CPU."""
    return uniform_from_bits(bits(key, shape))


def draw_beta(key: jax.Array, a: jax.Array, b: jax.Array, batch_shape: tuple = (),
              small_shapes: bool = False) -> jax.Array:
    """[*batch_shape, ...] exact Beta(a, b) draws (a, b: [...]; each >= 1 unless `small_shapes`)."""
    shape = (*batch_shape, *jnp.broadcast_shapes(jnp.shape(a), jnp.shape(b)))
    bits_key, retry_key = jax.random.split(key)
    block = bits(bits_key, (4 * CANDIDATES + (2 if small_shapes else 0), *shape))
    sampler = beta_small_shapes if small_shapes else beta
    return sampler(jnp.broadcast_to(a, shape), jnp.broadcast_to(b, shape), block, retry_key)
