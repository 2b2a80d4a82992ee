"""Hand-written baselines that need no learning (policies in the sense of
`uavmeta.env.core.Policy`): random feasible, greedy nearest-unvisited, stay home."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from uavmeta.env.core import DroneView
from uavmeta.env.policies import random_feasible_policy

__all__ = ["greedy_policy", "random_feasible_policy", "stay_home_policy"]


def greedy_policy(flight_time: jax.Array, view: DroneView, mask: jax.Array, u: jax.Array):
    """Fly to the nearest allowed cluster this drone has not visited yet; home if none.

    `flight_time` [L, L] (seconds, `EnvParams.flight_time`) is the policy's parameter.
    Ties go to the smallest cluster index. Deterministic: logp is 0.
    """
    del u
    clusters = mask[:-1] & ~view.visited
    times = jnp.where(clusters, flight_time[view.location, :-1], jnp.inf)
    action = jnp.where(jnp.any(clusters), jnp.argmin(times), mask.shape[-1] - 1)
    return action.astype(jnp.int32), jnp.zeros((), jnp.float32)


def stay_home_policy(params, view: DroneView, mask: jax.Array, u: jax.Array):
    """Always return home (at time 0: never take off). Deterministic: logp is 0."""
    del params, view, u
    return jnp.asarray(mask.shape[-1] - 1, jnp.int32), jnp.zeros((), jnp.float32)
