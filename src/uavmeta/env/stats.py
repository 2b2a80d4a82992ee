"""Scenario statistics: what a world looks like to the random feasible policy.

`uavmeta info` prints these. They show whether a preset is degenerate: if no visit
ever hovers, or the energy mask never removes a cluster, the problem collapses to a
routing puzzle without the trade-offs of the paper.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import numpy as np

from uavmeta.env.core import make_env_params, rollout
from uavmeta.env.policies import random_feasible_policy
from uavmeta.scenario import sample_layout, sample_realization, sample_task
from uavmeta.stats import G_BOUNDS, mean_ci95

__all__ = ["degenerate_reasons", "scenario_statistics"]


@partial(jax.jit, static_argnums=(1, 2))
def _random_episodes(key, cfg, n_episodes: int):
    """[E] episodes, each on its own freshly drawn layout, task and realization."""
    w = cfg.world

    def one(k):
        k_l, k_t, k_r, k_u = jax.random.split(k, 4)
        layout = sample_layout(k_l, w)
        real = sample_realization(k_r, layout, sample_task(k_t, cfg), cfg)
        env = make_env_params(layout, real, cfg)
        u = jax.random.uniform(k_u, (w.n_drones, w.max_steps))
        return env.n_countable, rollout(random_feasible_policy, None, env, u)

    return jax.lax.map(one, jax.random.split(key, n_episodes), batch_size=256)


def _mean(values) -> float:
    """The mean of `values`, NaN when there are none: a mean over no flights is no 0."""
    return float(np.mean(values)) if np.size(values) else float("nan")


def degenerate_reasons(stats: dict, margin: float = 0.05) -> list[str]:
    """Why the world of `stats` (`scenario_statistics`) lacks the paper's trade-offs, one
    phrase per reason (empty: none): hovering or the energy mask at a share within
    `margin` of 0 or of 1, or not measurable (no visit)."""
    reasons = []
    hover, masked = stats["share_visits_hovering"], stats["share_decisions_energy_masked"]
    if math.isnan(hover):
        reasons.append("no drone visits a cluster, so hovering never happens")
    elif hover < margin:
        reasons.append(f"hardly any visit hovers ({hover:.1%}), so hovering hardly matters")
    elif hover > 1 - margin:
        reasons.append(f"almost every visit hovers ({hover:.1%}), so hovering is no choice")
    if math.isnan(masked):
        reasons.append("no decision to mask")
    elif masked < margin:
        reasons.append(
            f"the energy mask removes a cluster at {masked:.1%} of decisions, so it hardly matters"
        )
    elif masked > 1 - margin:
        reasons.append(
            f"the energy mask removes a cluster at {masked:.1%} of decisions, so the time "
            "budget leaves hardly any choice"
        )
    return reasons


def scenario_statistics(cfg, n_episodes: int = 2000, seed: int = 0) -> dict:
    """Statistics over `n_episodes` random-feasible episodes, each in a fresh world.

    Returns a dict: ``mean_flight_leg_s`` (flights between distinct locations),
    ``mean_hover_s`` (over cluster visits), ``share_visits_hovering`` (hover > 0;
    these three and ``share_zero_length_flights`` are NaN, null in JSON, when there was
    no flight or visit to average over),
    ``share_decisions_energy_masked`` (decisions with k < K-1 where the time budget
    removes at least one cluster besides the drone's own), ``mean_active_users`` (A),
    ``G_random`` as
    ``[mean, lo95, hi95]``, plus ``share_zero_length_flights`` and ``episodes``.

    ``share_zero_length_flights`` (flights, home ones included, that end where they
    start; a drone staying home at time 0 is no flight) is a check of the mask: a drone
    never re-picks the cluster it is at, so it is 0 in every world whose clusters sit
    apart.
    """
    n_countable, ep = _random_episodes(jax.random.key(seed), cfg, n_episodes)
    ep = jax.tree.map(np.asarray, ep)
    n_c, n_k = cfg.world.n_clusters, cfg.world.max_steps
    valid = ep.valid
    leg = np.where(valid, ep.arrival - ep.departure, 0.0)
    moving = valid & (leg > 0)
    flights = valid & ~((ep.location == n_c) & (ep.action == n_c))  # not "stay home"
    to_cluster = valid & (ep.action < n_c)
    before_k = np.arange(n_k)[None, None, :] < n_k - 1
    # The time budget removes a cluster: one other than the drone's own is masked (its
    # own is always masked, and every cluster is once k = K-1).
    own = np.arange(n_c) == ep.location[..., None]  # [..., C]
    masked = valid & before_k & ~np.all(ep.mask[..., :n_c] | own, axis=-1)
    g_mean, g_lo, g_hi = mean_ci95(ep.utility, bounds=G_BOUNDS)
    return {
        "episodes": int(n_episodes),
        "mean_flight_leg_s": _mean(leg[moving]),
        "share_zero_length_flights": _mean(~moving[flights]),
        "mean_hover_s": _mean(ep.hover[to_cluster]),
        "share_visits_hovering": _mean(ep.hover[to_cluster] > 0),
        "share_decisions_energy_masked": float(masked.sum() / max(1, (valid & before_k).sum())),
        "mean_active_users": float(np.asarray(n_countable).mean()),
        "G_random": [g_mean, g_lo, g_hi],
    }
