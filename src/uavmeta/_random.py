"""`jax.random` draws, from the same bits, at a fraction of their cost on CPU.

On CPU, JAX evaluates its Threefry-2x32 generator as a rolled loop over five blocks of
rounds, so every block sends the whole array of counters through memory; drawing the
channel's shadowing terms (2 U N numbers per realization) then dominates resample mode.
Here the same 20 rounds are unrolled into plain integer operations, which XLA fuses into
one vectorised loop: the bits come out about 10x faster.

Traps remain on the way to normals. XLA fuses elementwise work into whatever consumes
it, and some fused loops stop being vectorised: the hash with XLA's ``erf_inv`` (its
``log1p``) runs slower than before, and the normals fused into the link rate's
``exp`` and ``log2`` run ten times slower than either alone. So the hash and the
transform to normals run inside a `jax.lax.scan` over a few parts of the counters,
whose output XLA must materialise. And XLA's ``erf_inv`` itself costs about five
times the hash because of that ``log1p``: `erf_inv` below is
the same single-precision approximation (M. Giles, "Approximating the erfinv
function", GPU Computing Gems, 2011; also XLA's) in Giles' original form with
``log((1 - x)(1 + x))``.

For a Threefry-2x32 key (typed, or raw uint32 data), float32 and
``jax_threefry_partitionable`` on (the default since JAX 0.5) every function hashes
the same counters as its `jax.random` namesake and applies the same transform: bits
and uniforms are identical, normals agree to about 1e-5 relative (the two ``erf_inv``
differ by a few ulps; near the switch between Giles' two branches by up to 5e-6).
For any other key implementation, dtype or setting it simply calls `jax.random`.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["erf_inv", "normal", "random_bits", "threefry2x32", "truncated_normal", "uniform"]

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))  # Threefry-2x32 (Salmon et al. 2011)
_PARITY = np.uint32(0x1BD11BDA)


def _rotate_left(v: jax.Array, r: int) -> jax.Array:
    return (v << np.uint32(r)) | (v >> np.uint32(32 - r))


def threefry2x32(k1, k2, x1, x2) -> tuple[jax.Array, jax.Array]:
    """Threefry-2x32 with 20 rounds, unrolled: key words k1, k2 and counter words x1,
    x2 (uint32, broadcasting) -> the two output words (uint32, broadcast shape)."""
    ks = (k1, k2, k1 ^ k2 ^ _PARITY)
    x1, x2 = x1 + ks[0], x2 + ks[1]
    for block in range(5):
        for r in _ROTATIONS[block % 2]:
            x1 = x1 + x2
            x2 = _rotate_left(x2, r) ^ x1
        x1 = x1 + ks[(block + 1) % 3]
        x2 = x2 + ks[(block + 2) % 3] + np.uint32(block + 1)
    return x1, x2


# Giles (2011), single precision: erfinv(x) = x p(w) with w = -log((1 - x)(1 + x)),
# p a polynomial in w - 2.5 (w < 5) or in sqrt(w) - 3 (w >= 5); highest degree first.
_CENTRAL = (2.81022636e-08, 3.43273939e-07, -3.5233877e-06, -4.39150654e-06, 0.00021858087,
            -0.00125372503, -0.00417768164, 0.246640727, 1.50140941)  # fmt: skip
_TAIL = (-0.000200214257, 0.000100950558, 0.00134934322, -0.00367342844, 0.00573950773,
         -0.0076224613, 0.00943887047, 1.00167406, 2.83297682)  # fmt: skip


def erf_inv(x: jax.Array) -> jax.Array:
    """Inverse error function of float32 x in [-1, 1], elementwise (Giles 2011; relative
    error about 1e-6 against the exact function; -inf at -1, +inf at 1)."""
    w = -jnp.log((1.0 - x) * (1.0 + x))
    central = w < 5.0
    t = jnp.where(central, w - 2.5, jnp.sqrt(w) - 3.0)
    p = jnp.where(central, np.float32(_CENTRAL[0]), np.float32(_TAIL[0]))
    for c, d in zip(_CENTRAL[1:], _TAIL[1:], strict=True):
        p = jnp.where(central, np.float32(c), np.float32(d)) + p * t
    return jnp.where(jnp.abs(x) == 1.0, x * np.float32(np.inf), p * x)


def _threefry_data(key) -> jax.Array | None:
    """The [..., 2] uint32 data of a Threefry key, or None for other generators."""
    if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        if str(jax.random.key_impl(key)) != "threefry2x32" or key.ndim:
            return None
        return jax.random.key_data(key)
    if jax.config.jax_default_prng_impl != "threefry2x32" or key.shape != (2,):
        return None
    return jnp.asarray(key, jnp.uint32)


def _fast(key, dtype) -> jax.Array | None:
    """Key data when the fast path reproduces `jax.random` exactly, else None."""
    if not jax.config.jax_threefry_partitionable or jnp.dtype(dtype) != jnp.float32:
        return None
    return _threefry_data(key)


def _bits(data: jax.Array, shape: tuple[int, ...], finish=None) -> jax.Array:
    """``jax.random.bits`` of a key with data [2] for `shape`, uint32; with `finish`
    (an elementwise map of uint32 bits), ``finish(bits)``, computed next to the hash."""
    n = math.prod(shape)
    if n == 0:
        bits = jnp.zeros(shape, jnp.uint32)
        return bits if finish is None else finish(bits)
    if n >= 2**32:
        raise ValueError(f"random_bits: {n} numbers exceed the 32-bit counter")

    # The partitionable layout hashes the 64-bit counter i (high word 0 here) of
    # element i (row-major) and keeps the xor of the two output words.
    def hashed(carry, low):
        b1, b2 = threefry2x32(data[0], data[1], jnp.zeros_like(low), low)
        return carry, (b1 ^ b2) if finish is None else finish(b1 ^ b2)

    # A scan's stacked output is materialised, so its body is fused with nothing
    # outside. It runs over the leading axis when that is short (the 2 of the
    # shadowing draws), so that its output is the result itself: a reshape after it
    # would make a vmapped program transpose the numbers.
    if len(shape) > 1 and 2 <= shape[0] <= 8:
        counters = jax.lax.iota(jnp.uint32, n).reshape(shape)
    else:
        counters = jax.lax.iota(jnp.uint32, 2 * ((n + 1) // 2)).reshape(2, -1)
    out = jax.lax.scan(hashed, None, counters)[1]
    return out if out.shape == shape else out.reshape(-1)[:n].reshape(shape)


def random_bits(key, shape: tuple[int, ...]) -> jax.Array:
    """``jax.random.bits(key, shape)`` (uint32)."""
    shape = tuple(int(s) for s in shape)
    data = _threefry_data(key) if jax.config.jax_threefry_partitionable else None
    if data is None:
        return jax.random.bits(key, shape)
    return _bits(data, shape)


def _unit_floats(bits: jax.Array) -> jax.Array:
    """Uniform float32 in [0, 1) from the top 23 bits, as `jax.random.uniform`."""
    mantissa = (bits >> np.uint32(9)) | np.uint32(0x3F800000)
    return jax.lax.bitcast_convert_type(mantissa, jnp.float32) - np.float32(1.0)


def _scaled(bits: jax.Array, minval, maxval) -> jax.Array:
    minval = jnp.asarray(minval, jnp.float32)
    maxval = jnp.asarray(maxval, jnp.float32)
    return jnp.maximum(minval, _unit_floats(bits) * (maxval - minval) + minval)


def uniform(key, shape: tuple[int, ...], dtype=jnp.float32, minval=0.0, maxval=1.0):
    """``jax.random.uniform(key, shape, dtype, minval, maxval)``; minval, maxval
    broadcast to `shape`."""
    data = _fast(key, dtype)
    if data is None:
        return jax.random.uniform(key, shape, dtype, minval, maxval)
    return _scaled(_bits(data, tuple(shape)), minval, maxval)


def normal(key, shape: tuple[int, ...], dtype=jnp.float32) -> jax.Array:
    """``jax.random.normal(key, shape, dtype)``: standard normal ``sqrt(2) erf_inv(u)``
    of the same uniforms u in (-1, 1)."""
    data = _fast(key, dtype)
    if data is None:
        return jax.random.normal(key, shape, dtype)
    lo = np.nextafter(np.float32(-1.0), np.float32(0.0))

    def finish(bits):
        return np.float32(np.sqrt(2.0)) * erf_inv(_scaled(bits, lo, np.float32(1.0)))

    return _bits(data, tuple(shape), finish)


def truncated_normal(key, lower, upper, shape: tuple[int, ...], dtype=jnp.float32):
    """``jax.random.truncated_normal(key, lower, upper, shape, dtype)``: a standard normal
    conditioned on (lower, upper), bounds broadcasting to `shape`."""
    data = _fast(key, dtype)
    if data is None:
        return jax.random.truncated_normal(key, lower, upper, shape, dtype)
    sqrt2 = np.float32(np.sqrt(2.0))
    lower = jnp.asarray(lower, jnp.float32)
    upper = jnp.asarray(upper, jnp.float32)
    a = jax.lax.erf(lower / sqrt2)
    b = jax.lax.erf(upper / sqrt2)
    out = sqrt2 * erf_inv(_scaled(_bits(data, tuple(shape)), a, b))
    return jnp.clip(
        out,
        jax.lax.nextafter(jax.lax.stop_gradient(lower), np.float32(np.inf)),
        jax.lax.nextafter(jax.lax.stop_gradient(upper), np.float32(-np.inf)),
    )
