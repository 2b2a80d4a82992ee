"""Anytime search for large worlds: many joint plans at once through the jitted core.

An evolutionary large-neighbourhood search over joint open-loop plans (int32
``[N, K-1]`` arrays, -1 = "home from here on"). An elite population, seeded with the
greedy plan, random feasible rollouts and random cluster sequences, is perturbed by
small moves: change, insert or delete one planned cluster of one drone, swap two of a
drone's clusters, or copy one drone's plan tail from another elite. Every batch of
children is scored at once by ``jit(vmap(rollout(plan_policy)))``, and children are
replaced by the plans the simulator actually flew (masked clusters become "home"), so
the elite set holds canonical, feasible plans. The best plans are re-scored by the
float64 reference simulator, whose G is the number reported.

The upper bound is the admissible bound of `uavmeta.oracle.search` at the root (no
search needed); the gap is ``(upper_bound - G) / upper_bound``.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from uavmeta.env.core import instance_env_params, plans_array, rollout
from uavmeta.env.plans import random_feasible_plans
from uavmeta.env.policies import plan_policy
from uavmeta.oracle.search import (
    OracleResult,
    _World,
    greedy_plans,
    plan_served,
    relative_gap,
)
from uavmeta.scenario.instance import Instance

__all__ = ["anytime_search"]


@jax.jit
def _score(plans, env, uniforms):
    """plans [B, N, W] int32 -> (G [B], flown actions [B, N, K] int32)."""
    ep = jax.vmap(functools.partial(rollout, plan_policy), in_axes=(0, None, None))(
        plans, env, uniforms
    )
    return ep.utility, jnp.where(ep.valid, ep.action, -1)


def _canonical(actions: np.ndarray, n_clusters: int, width: int) -> np.ndarray:
    """Flown actions [B, N, K] -> plans [B, N, width]: clusters until the first home, -1 after."""
    a = actions[..., :width].astype(np.int32)
    home = (a < 0) | (a >= n_clusters)
    after = np.cumsum(home, axis=-1) > 0
    return np.where(after, -1, a).astype(np.int32)


def _mutate(
    parents: np.ndarray, rng: np.random.Generator, n_clusters: int, donors: np.ndarray
) -> np.ndarray:
    """One random move on each plan of `parents` [B, N, W] (a new array)."""
    b, n_d, w = parents.shape
    out = parents.copy()
    rows = np.arange(b)
    drone = rng.integers(0, n_d, b)
    pos = rng.integers(0, w, b)
    new_c = rng.integers(0, n_clusters, b).astype(np.int32)
    kind = rng.integers(0, 6, b)
    plan = out[rows, drone]  # [B, W] copies
    # Length of each chosen plan (entries before the first -1).
    length = np.argmax(np.concatenate([plan < 0, np.ones((b, 1), bool)], axis=1), axis=1)
    pos = np.minimum(pos, length)  # act inside the plan or just past its end
    cols = np.arange(w)[None, :]
    p = pos[:, None]
    # 0, 1: change one cluster (past the end: append)
    change = plan.copy()
    change[rows, np.minimum(pos, w - 1)] = new_c
    # 2: insert a cluster at pos
    shifted = np.concatenate([plan[:, :1], plan[:, :-1]], axis=1)
    insert = np.where(cols < p, plan, np.where(cols == p, new_c[:, None], shifted))
    # 3: delete the cluster at pos
    left = np.concatenate([plan[:, 1:], np.full((b, 1), -1, np.int32)], axis=1)
    delete = np.where(cols < p, plan, left)
    # 4: swap the clusters at pos and a random other position inside the plan
    other = rng.integers(0, np.maximum(length, 1))
    swap = plan.copy()
    swap[rows, np.minimum(pos, w - 1)] = plan[rows, np.minimum(other, w - 1)]
    swap[rows, np.minimum(other, w - 1)] = plan[rows, np.minimum(pos, w - 1)]
    # 5: take the tail from pos of the same drone's plan in a donor elite
    donor = donors[rng.integers(0, donors.shape[0], b), drone]
    splice = np.where(cols < p, plan, donor)
    choice = np.select(
        [kind[:, None] <= 1, kind[:, None] == 2, kind[:, None] == 3, kind[:, None] == 4],
        [change, insert, delete, swap],
        default=splice,
    )
    # Anything after a -1 is irrelevant; keep plans canonical-ish.
    after = np.cumsum(choice < 0, axis=1) > 0
    out[rows, drone] = np.where(after, -1, choice).astype(np.int32)
    return out


def anytime_search(
    inst: Instance,
    *,
    time_limit: float = 60.0,
    batch: int = 2048,
    elites: int = 64,
    seed: int = 0,
    extra_plans=(),
    node_limit: int | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> OracleResult:
    """Best joint plan found within `time_limit` seconds, with an upper bound and the gap.

    batch: plans scored per jitted call; elites: population kept between batches;
    seed: host RNG seed for the moves; extra_plans: joint plans (cluster lists per drone)
    to seed the population with; node_limit: stop once this many plans are scored (None:
    no limit; checked between batches, and the initial population is always scored). The
    moves depend only on `seed`, so a search that ends by `node_limit` (or by meeting the
    bound) returns the same plan however fast or loaded the machine is. The returned G is
    the reference simulator's (float64); `proven` is True only if G reaches the bound.
    `nodes` counts plans scored. should_stop: asked between batches; True ends the
    search as a limit would (``stopped_by`` "interrupt").
    """
    start = time.perf_counter()
    deadline = start + time_limit
    n_c, n_d, k = inst.n_clusters, inst.n_drones, inst.max_steps
    width = max(1, k - 1)
    world = _World(inst)
    bound_count = world.root_bound()
    a = max(1, world.n_countable)
    env = instance_env_params(inst)
    uniforms = jnp.zeros((n_d, k), env.flight_time.dtype)
    rng = np.random.default_rng(seed)

    # Initial population: greedy, the caller's plans, and random cluster sequences (the
    # simulator turns their masked entries into "home", so what survives is feasible).
    # Everything is scored in batches of exactly `batch` plans: one jit compilation.
    seeds = [plans_array(greedy_plans(inst, world), n_d, width)]
    seeds += [plans_array(p, n_d, width) for p in extra_plans]
    seeds += [plans_array(p, n_d, width) for p in random_feasible_plans(inst, rng, 8)]
    randoms = rng.integers(0, n_c, (batch - len(seeds) % batch, n_d, width)).astype(np.int32)
    pool = np.concatenate([np.stack(seeds), randoms], axis=0)
    scores, flown = [], []
    for i in range(0, len(pool), batch):
        g, acts = _score(jnp.asarray(pool[i : i + batch]), env, uniforms)
        scores.append(np.asarray(g))
        flown.append(_canonical(np.asarray(acts), n_c, width))
    g, pool = np.concatenate(scores), np.concatenate(flown)
    scored = len(pool)
    elite_plans, elite_g = _select(pool, g, elites)
    target = bound_count / a

    def nodes_left() -> bool:
        return node_limit is None or scored < node_limit

    interrupted = False
    while time.perf_counter() < deadline and elite_g[0] < target - 1e-9 and nodes_left():
        if should_stop is not None and should_stop():
            interrupted = True
            break
        parents = elite_plans[rng.integers(0, len(elite_plans), batch)]
        children = _mutate(parents, rng, n_c, elite_plans)
        if rng.random() < 0.5:  # a second move on half of the batch widens the neighbourhood
            half = batch // 2
            children[:half] = _mutate(children[:half], rng, n_c, elite_plans)
        g, acts = _score(jnp.asarray(children), env, uniforms)
        scored += batch
        flown = _canonical(np.asarray(acts), n_c, width)
        elite_plans, elite_g = _select(
            np.concatenate([elite_plans, flown]), np.concatenate([elite_g, np.asarray(g)]), elites
        )
    if elite_g[0] >= target - 1e-9:
        stopped_by = "proof"
    elif interrupted or (should_stop is not None and should_stop()):
        # a stop asked for while the clock also ran out (a search set up for minutes in
        # a big world) is still the stop: the caller exits as stopped
        stopped_by = "interrupt"
    else:
        stopped_by = "time" if nodes_left() else "nodes"
    # Re-score the best few in float64 by the reference and keep the best of those.
    best_plans, best_g, best_served = None, -1.0, -1
    for cand in elite_plans[: min(8, len(elite_plans))]:
        plans = tuple(tuple(int(c) for c in row if c >= 0) for row in cand)
        g_ref, served = plan_served(inst, plans)
        if served > best_served:
            best_plans, best_g, best_served = plans, g_ref, served
    upper = max(bound_count, best_served) / a
    proven = best_served >= bound_count
    return OracleResult(
        plans=best_plans,
        utility=best_g,
        served=best_served,
        n_countable=world.n_countable,
        upper_bound=upper,
        gap=0.0 if proven else relative_gap(best_g, upper),
        proven=proven,
        nodes=scored,
        seconds=time.perf_counter() - start,
        method="anytime",
        stopped_by=stopped_by,
    )


def _select(plans: np.ndarray, g: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """The `size` best distinct plans (by G, descending) of `plans` [B, N, W], g [B]."""
    flat = plans.reshape(len(plans), -1)
    _, first = np.unique(flat, axis=0, return_index=True)
    order = first[np.argsort(-g[first], kind="stable")][:size]
    return plans[order], g[order]
