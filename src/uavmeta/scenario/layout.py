"""Layout generation: cluster centres, users and drone altitudes (docs/model.md section 1)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from uavmeta._pytree import pytree_dataclass
from uavmeta.config import WorldConfig


@pytree_dataclass
class Layout:
    """The fixed geometry of a world.

    Users are stored cluster by cluster when generated (user ``u`` belongs to
    cluster ``u // users_per_cluster``); instance files may order them freely.
    """

    clusters: jax.Array  # [C, 2] cluster centres x_c, metres
    user_cluster: jax.Array  # [U] int32, cluster c(u) of each user
    user_xy: jax.Array  # [U, 2] user positions p_u, metres
    altitudes: jax.Array  # [N] drone altitudes H_n, metres


def _uniform_disc(key: jax.Array, n: int, radius: float) -> jax.Array:
    """[n, 2] points uniform in the disc of `radius` metres around the origin."""
    k_r, k_a = jax.random.split(key)
    r = radius * jnp.sqrt(jax.random.uniform(k_r, (n,)))
    a = 2.0 * jnp.pi * jax.random.uniform(k_a, (n,))
    return jnp.stack([r * jnp.cos(a), r * jnp.sin(a)], axis=-1)


def sample_layout(key: jax.Array, world: WorldConfig) -> Layout:
    """Draw a layout: C centres uniform in the disc of `area_radius` around O, and
    `users_per_cluster` users uniform in the disc of `service_radius` around each.

    Pure in `key`; vmappable over keys. Altitudes are ``H_n = base + step * n``.
    """
    k_c, k_u = jax.random.split(key)
    n_c, n_per = world.n_clusters, world.users_per_cluster
    clusters = _uniform_disc(k_c, n_c, world.area_radius)
    user_cluster = jnp.repeat(jnp.arange(n_c, dtype=jnp.int32), n_per)
    offsets = _uniform_disc(k_u, n_c * n_per, world.service_radius)
    user_xy = clusters[user_cluster] + offsets
    altitudes = world.altitude_base + world.altitude_step * jnp.arange(
        world.n_drones, dtype=clusters.dtype
    )
    return Layout(clusters, user_cluster, user_xy, altitudes)


def cluster_slots(user_cluster: np.ndarray, n_clusters: int) -> np.ndarray:
    """Host-side table of the users of each cluster, padded with -1.

    Returns an int32 array ``[C, M]`` (M = size of the largest cluster, at least 1)
    whose row ``c`` lists the user indices of cluster ``c`` in increasing order.
    """
    user_cluster = np.asarray(user_cluster)
    counts = np.bincount(user_cluster, minlength=n_clusters)
    width = max(1, int(counts.max(initial=0)))
    slots = np.full((n_clusters, width), -1, dtype=np.int32)
    for c in range(n_clusters):
        members = np.flatnonzero(user_cluster == c)
        slots[c, : members.size] = members
    return slots


def regular_slots(world: WorldConfig) -> np.ndarray:
    """`cluster_slots` of a generated layout: ``[C, users_per_cluster]``, row c = c*M..c*M+M-1."""
    n_c, n_per = world.n_clusters, world.users_per_cluster
    return np.arange(n_c * n_per, dtype=np.int32).reshape(n_c, n_per)
