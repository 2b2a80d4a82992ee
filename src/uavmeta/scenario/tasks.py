"""Tasks (request patterns) and realizations (docs/model.md section 3)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from uavmeta import _random
from uavmeta._pytree import pytree_dataclass
from uavmeta.config import Config
from uavmeta.scenario.channel import sample_shadowing, user_rates
from uavmeta.scenario.layout import Layout


@pytree_dataclass
class Task:
    """A request pattern over a fixed layout, one entry per cluster."""

    activity: jax.Array  # [C] probability p_c that a user of cluster c requests
    peak: jax.Array  # [C] peak request time m_c, seconds
    spread: jax.Array  # [C] spread s_c of request times, seconds


@pytree_dataclass
class Realization:
    """One draw of every user's request and of the channel."""

    active: jax.Array  # [U] bool, does user u request in [0, T]
    request_time: jax.Array  # [U] t_u, seconds
    bits: jax.Array  # [U] b_u, bits
    rate: jax.Array  # [U, N] c_un, bit/s


def sample_task(key: jax.Array, cfg: Config) -> Task:
    """Draw a task from p(Z): ``p_c ~ U(p_min, p_max)``, ``m_c ~ U(peak_min T, peak_max T)``,
    ``s_c ~ U(spread_min T, spread_max T)``; arrays [C]. Vmappable over keys."""
    t, n_c = cfg.world.mission_time, cfg.world.n_clusters
    k_p, k_m, k_s = jax.random.split(key, 3)
    tc = cfg.tasks
    return Task(
        activity=jax.random.uniform(k_p, (n_c,), minval=tc.p_min, maxval=tc.p_max),
        peak=jax.random.uniform(k_m, (n_c,), minval=tc.peak_min * t, maxval=tc.peak_max * t),
        spread=jax.random.uniform(k_s, (n_c,), minval=tc.spread_min * t, maxval=tc.spread_max * t),
    )


def sample_realization(
    key: jax.Array, layout: Layout, task: Task, cfg: Config, rng=_random
) -> Realization:
    """Draw a realization of `task` on `layout` (docs/model.md section 3).

    ``active_u ~ Bernoulli(p_c(u))``, ``t_u ~ Normal(m_c, s_c^2)`` truncated to [0, T],
    ``b_u ~ U(b_min, b_max)``, shadowing per (u, n) as in docs/model.md section 2.3. Vmappable.
    The draws are ``rng.uniform``, ``rng.truncated_normal`` and ``rng.normal``: by
    default `uavmeta._random`, the numbers of `jax.random` computed faster on CPU;
    ``rng=jax.random`` runs JAX's own code (the benchmarks' baseline).
    """
    t_max = cfg.world.mission_time
    n_u = layout.user_cluster.shape[0]
    n_d = layout.altitudes.shape[0]
    dtype = layout.clusters.dtype
    k_a, k_t, k_b, k_s = jax.random.split(key, 4)
    c = layout.user_cluster
    active = rng.uniform(k_a, (n_u,), dtype=dtype) < task.activity[c]
    mean, spread = task.peak[c], task.spread[c]
    lower, upper = (0.0 - mean) / spread, (t_max - mean) / spread
    z = rng.truncated_normal(k_t, lower, upper, (n_u,), dtype=dtype)
    request_time = jnp.clip(mean + spread * z, 0.0, t_max)
    bits = rng.uniform(
        k_b, (n_u,), dtype=dtype, minval=cfg.tasks.bits_min, maxval=cfg.tasks.bits_max
    )
    s_los, s_nlos = sample_shadowing(k_s, (n_u, n_d), cfg.channel, dtype, rng)
    rate = user_rates(
        layout.user_xy, c, layout.clusters, layout.altitudes, s_los, s_nlos, cfg.channel
    )
    return Realization(active, request_time, bits, rate)
