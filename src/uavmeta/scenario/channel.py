"""Air-to-ground channel (docs/model.md section 2; paper eq. 1-2; Al-Hourani et al. 2014).

Every function is pure and elementwise over its array arguments, so the same code
serves one link, a [U, N] table or a vmapped batch of realizations.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from uavmeta import _random
from uavmeta.config import ChannelConfig, channel_constants

SPEED_OF_LIGHT = 299_792_458.0  # m/s


def free_space_loss_db(distance_m: jax.Array, carrier_hz: float) -> jax.Array:
    """Free-space path loss ``20 log10(4 pi f_c d / c)`` in dB; `distance_m` in metres."""
    return 20.0 * jnp.log10(4.0 * jnp.pi * carrier_hz * distance_m / SPEED_OF_LIGHT)


def los_probability(elevation_deg: jax.Array, a: float, b: float) -> jax.Array:
    """``beta_LoS = 1 / (1 + a exp(-b (theta - a)))`` with theta in degrees (dimensionless)."""
    return 1.0 / (1.0 + a * jnp.exp(-b * (elevation_deg - a)))


def link_rate(
    horizontal_m: jax.Array,
    altitude_m: jax.Array,
    shadow_los_db: jax.Array,
    shadow_nlos_db: jax.Array,
    channel: ChannelConfig,
) -> jax.Array:
    """Expected uplink rate ``c_un`` in bit/s (docs/model.md section 2.4).

    All arguments broadcast against each other. `horizontal_m` is ``||p_u - x_c(u)||``
    (the drone circles above the centre), `altitude_m` is ``H_n``, the shadowing terms
    ``s_LoS``, ``s_NLoS`` are in dB.
    """
    k = channel_constants(channel)
    d = jnp.sqrt(horizontal_m**2 + altitude_m**2)
    theta = jnp.degrees(jnp.arcsin(altitude_m / d))
    p_los = los_probability(theta, channel.los_a, channel.los_b)
    fspl = free_space_loss_db(d, channel.carrier_hz)
    noise = k["noise_w_per_hz"] * channel.bandwidth_hz
    # snr = P / (N0 B 10^(h / kappa)) = exp(ln(P / (N0 B)) - h ln(10) / kappa): XLA's
    # pow costs about ten times exp on CPU, and resample mode evaluates 2 U N of them.
    log_snr0 = math.log(k["tx_power_w"] / noise)
    per_db = math.log(10.0) / k["kappa"]

    def _rate(shadow_db):
        snr = jnp.exp(log_snr0 - (fspl + shadow_db) * per_db)
        return channel.bandwidth_hz * jnp.log2(1.0 + snr)

    return p_los * _rate(shadow_los_db) + (1.0 - p_los) * _rate(shadow_nlos_db)


def sample_shadowing(
    key: jax.Array,
    shape: tuple[int, ...],
    channel: ChannelConfig,
    dtype=jnp.float32,
    rng=_random,
) -> tuple[jax.Array, jax.Array]:
    """Draw ``(s_LoS, s_NLoS)`` of the given shape, dB, Normal(mu_X, sigma_X^2).

    The standard normals are ``rng.normal(key, (2, *shape))``: by default
    `uavmeta._random`, which gives ``jax.random.normal``'s numbers faster (resample mode
    draws 2 U N of them per episode); ``rng=jax.random`` runs JAX's own code.
    """
    k = channel_constants(channel)
    z = rng.normal(key, (2, *shape), dtype=dtype)
    s_los = channel.mu_los_db + k["sigma_los_db"] * z[0]
    s_nlos = channel.mu_nlos_db + k["sigma_nlos_db"] * z[1]
    return s_los, s_nlos


def user_rates(
    user_xy: jax.Array,
    user_cluster: jax.Array,
    clusters: jax.Array,
    altitudes: jax.Array,
    shadow_los_db: jax.Array,
    shadow_nlos_db: jax.Array,
    channel: ChannelConfig,
) -> jax.Array:
    """Rate table ``c_un`` [U, N] in bit/s from positions [U, 2], clusters [C, 2],
    altitudes [N] and shadowing draws [U, N] (dB)."""
    horizontal = jnp.linalg.norm(user_xy - clusters[user_cluster], axis=-1)  # [U]
    return link_rate(
        horizontal[:, None], altitudes[None, :], shadow_los_db, shadow_nlos_db, channel
    )
