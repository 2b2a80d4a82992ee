"""The event-driven drone world of docs/model.md section 4 as a jittable, vmappable rollout.

Design (see docs/rules.md for the rules themselves):

- `EnvParams` holds everything one realization fixes (travel times, request times,
  transmission delays); it is an argument, never an attribute, so a batch of
  realizations or tasks is just a vmapped params tree.
- `rollout` runs one episode as an event-ordered `lax.scan` of exactly ``N * K``
  steps: each step takes the pending arrival with the smallest time (ties: smallest
  drone index), serves the cluster, and lets that drone decide its next flight.
  A drone's policy sees only its own `DroneView`, so deciding as soon as the drone's
  hover ends is the same as deciding "at" the departure time.
- The events are module-level functions on an explicit `EnvState`: `next_drone`,
  `land` (serve an arrival), `action_mask`, `legal_action` and `dispatch` (start the
  next flight). `rollout` and the Gymnax-style `uavmeta.env.step` API both use them.
- A policy is a pure function ``policy(policy_params, view, mask, u) -> (action, logp)``
  where ``u`` in [0, 1) is the uniform reserved for that decision; the uniforms are an
  argument of the rollout, indexed by (drone, decision), so every engine and every
  event order sees the same randomness.

Shapes: N drones, C clusters, L = C + 1 locations (index C is the depot O), M user
slots per cluster, K steps per drone. Times in seconds.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from uavmeta._pytree import pytree_dataclass, static_field

__all__ = [
    "DroneView",
    "EnvParams",
    "EnvState",
    "Episode",
    "Landing",
    "Policy",
    "action_mask",
    "dispatch",
    "env_params_from_arrays",
    "drone_state",
    "episode_to_dict",
    "initial_state",
    "instance_env_params",
    "land",
    "legal_action",
    "make_env_params",
    "next_drone",
    "observation",
    "plans_array",
    "rollout",
    "time_tolerance",
]


@pytree_dataclass
class EnvParams:
    """Everything a realization fixes, laid out per cluster for the event loop: C
    clusters, L = C + 1 locations, M user slots per cluster (the largest cluster; the
    rest padding), N drones.

    Fields:

    - ``flight_time``: [L, L] seconds between locations (index C is the depot O)
    - ``request_time``: [C, M] t_u of countable users (active, t_u <= T), else +inf
    - ``delay``: [C, M, N] transmission delay D_un = b_u / c_un, seconds (0 in padding)
    - ``user_index``: [C, M] int32 index of the user in the instance, -1 in padding
    - ``n_countable``: [] A = number of active users with t_u <= T (float)
    - ``mission_time``: [] T, seconds
    - ``pass_time``: [] 2 d_r / V, seconds spent crossing a service area
    - ``max_steps``: K, the most flights a drone makes (a static int)
    """

    flight_time: jax.Array
    request_time: jax.Array
    delay: jax.Array
    user_index: jax.Array
    n_countable: jax.Array
    mission_time: jax.Array
    pass_time: jax.Array
    max_steps: int = static_field()


@pytree_dataclass
class DroneView:
    """What a drone knows when it decides: its own state only (docs/model.md section 5.1).

    Fields:

    - ``drone``: [] int32 drone index n
    - ``location``: [] int32 current location l (C = depot)
    - ``departure``: [] t_dep, seconds
    - ``flights``: [] int32 k, flights made so far
    - ``visited``: [C] bool clusters this drone has visited
    """

    drone: jax.Array
    location: jax.Array
    departure: jax.Array
    flights: jax.Array
    visited: jax.Array


Policy = Callable[[Any, DroneView, jax.Array, jax.Array], tuple[jax.Array, jax.Array]]
"""``policy(policy_params, view, mask [L] bool, u []) -> (action [] int32, logp [])``."""


@pytree_dataclass
class Episode:
    """The outcome of one episode; per-drone arrays are indexed by step j = k - 1.

    Decision j of a drone is the choice of its (j+1)-th flight, made after j flights;
    its reward ``mu[n, j]`` is earned on arriving from that flight.

    Fields:

    - ``location``: [N, K] int32 location at decision j
    - ``departure``: [N, K] departure time t_dep at decision j, seconds
    - ``mask``: [N, K, L] bool allowed actions at decision j
    - ``action``: [N, K] int32 action of decision j (C on invalid rows)
    - ``logp``: [N, K] log-probability of the action under the policy
    - ``valid``: [N, K] bool decision j was made (drone not home yet)
    - ``arrival``: [N, K] arrival time of flight j, seconds (0 if none)
    - ``hover``: [N, K] hover time after flight j, seconds
    - ``n_served``: [N, K] int32 users served after flight j
    - ``mu``: [N, K] service rate mu_{n, j+1} = n_served / max(1, A)
    - ``home_time``: [N] time the drone landed at O, seconds
    - ``served_by``: [C, M] int32 n * K + j of the serving flight, -1 if unserved
    - ``reward``: [K] team rewards r_k = sum_n mu_{n,k}
    - ``utility``: [] G = sum_k r_k
    """

    location: jax.Array
    departure: jax.Array
    mask: jax.Array
    action: jax.Array
    logp: jax.Array
    valid: jax.Array
    arrival: jax.Array
    hover: jax.Array
    n_served: jax.Array
    mu: jax.Array
    home_time: jax.Array
    served_by: jax.Array
    reward: jax.Array
    utility: jax.Array


def time_tolerance(mission_time):
    """Slack, in seconds, allowed when comparing a flight plan with T (1 ms, or 1e-6 T).

    Float32 times near T = 1200 s are spaced about 1e-4 s apart; without a tolerance a
    drone whose return slack binds exactly could see a cluster as allowed in float64 and
    masked in float32.
    """
    return jnp.maximum(1e-3, 1e-6 * mission_time)


def observation(location: jax.Array, departure: jax.Array, mission_time, n_locations: int):
    """Network input ``[one_hot(l, C+1), tau / T]`` with ``tau = T - t_dep``.

    The first C + 2 numbers of the drone state of docs/model.md section 5.1.

    Shapes: location [...] int, departure [...] seconds -> [..., C + 2].
    """
    onehot = jax.nn.one_hot(location, n_locations, dtype=departure.dtype)
    tau = ((mission_time - departure) / mission_time)[..., None]
    return jnp.concatenate([onehot, tau], axis=-1)


def drone_state(location, departure, flights, mission_time, n_locations: int, max_steps: int):
    """A drone's state ``[one_hot(l, C+1), tau / T, k / K]`` (docs/model.md section 5.1):
    `observation` followed by the flights made k (the mask depends on k, so the state
    must show it). The one definition, for the learners (`uavmeta.algos.networks`), the
    step API and PettingZoo alike.

    Shapes: location, flights [...] int, departure [...] seconds, mission_time (T,
    seconds) broadcastable to [...]; n_locations C + 1, max_steps K -> [..., C + 3] in
    the dtype of `departure`.
    """
    obs = observation(location, jnp.asarray(departure), mission_time, n_locations)
    k = jnp.asarray(flights, obs.dtype) / max_steps
    return jnp.concatenate([obs, jnp.broadcast_to(k, obs.shape[:-1])[..., None]], axis=-1)


def action_mask(env: EnvParams, location, departure, flights) -> jax.Array:
    """Allowed actions [L] bool (docs/rules.md): cluster c iff ``c != l`` (a drone never
    re-picks the cluster it is at), ``k < K-1`` and the flight to c and on home fits in T
    (up to `time_tolerance`); returning home (index C) always.

    location [] int32 (C = the depot), departure [] seconds, flights [] int32 k.
    """
    n_clusters = env.request_time.shape[0]
    to_c = env.flight_time[location, :n_clusters]  # [C]
    c_home = env.flight_time[:n_clusters, n_clusters]  # [C]
    fits = departure + to_c + c_home <= env.mission_time + time_tolerance(env.mission_time)
    elsewhere = jnp.arange(n_clusters) != location
    clusters_ok = fits & elsewhere & (flights < env.max_steps - 1)
    return jnp.concatenate([clusters_ok, jnp.ones((1,), dtype=bool)])


def env_params_from_arrays(
    clusters,
    active,
    request_time,
    bits,
    rate,
    *,
    slots,
    speed,
    service_radius,
    mission_time,
    max_steps: int,
    origin=(0.0, 0.0),
) -> EnvParams:
    """Build `EnvParams` from per-user arrays (jax or numpy; vmappable over realizations).

    clusters [C, 2] m, active [U] bool, request_time [U] s, bits [U], rate [U, N] bit/s;
    slots [C, M] int host table from `uavmeta.scenario.cluster_slots` (cluster
    membership). Scalars in SI units.
    """
    clusters = jnp.asarray(clusters)
    dtype = clusters.dtype
    points = jnp.concatenate([clusters, jnp.asarray(origin, dtype)[None, :]], axis=0)
    gap = points[:, None, :] - points[None, :, :]
    flight_time = jnp.sqrt(jnp.sum(gap * gap, axis=-1)) / speed  # [L, L]
    slots = np.asarray(slots)
    pad = slots < 0
    request_time = jnp.asarray(request_time, dtype)
    countable = jnp.asarray(active, bool) & (request_time <= mission_time)
    t_user = jnp.where(countable, request_time, jnp.inf)  # [U]
    delay = jnp.asarray(bits, dtype)[:, None] / jnp.asarray(rate, dtype)  # [U, N]
    if np.array_equal(slots.ravel(), np.arange(slots.size)):
        # Users stored cluster by cluster (generated layouts): a reshape, not a gather,
        # which is several times cheaper inside a vmapped resample loop.
        t_slot = t_user.reshape(slots.shape)
        delay_slot = delay.reshape(*slots.shape, delay.shape[-1])
    else:
        # Padding points at one extra "nobody" entry past the last user (never pending,
        # no delay), so the gather stays in range even in a world with no users at all.
        n_users = t_user.shape[0]
        t_ext = jnp.concatenate([t_user, jnp.full((1,), jnp.inf, dtype)])
        delay_ext = jnp.concatenate([delay, jnp.zeros((1, delay.shape[-1]), dtype)])
        idx = np.where(pad, n_users, slots)
        t_slot = t_ext[idx]
        delay_slot = delay_ext[idx]
    return EnvParams(
        flight_time=flight_time,
        request_time=t_slot,
        delay=delay_slot,
        user_index=jnp.asarray(slots, jnp.int32),
        n_countable=jnp.sum(countable).astype(dtype),
        mission_time=jnp.asarray(mission_time, dtype),
        pass_time=jnp.asarray(2.0 * service_radius / speed, dtype),
        max_steps=int(max_steps),
    )


def make_env_params(layout, realization, cfg, slots=None) -> EnvParams:
    """`EnvParams` of a `Layout` and `Realization` under config `cfg` (vmappable over
    realizations). `slots` defaults to the regular table of generated layouts."""
    from uavmeta.scenario.layout import regular_slots

    w = cfg.world
    return env_params_from_arrays(
        layout.clusters,
        realization.active,
        realization.request_time,
        realization.bits,
        realization.rate,
        slots=regular_slots(w) if slots is None else slots,
        speed=w.speed,
        service_radius=w.service_radius,
        mission_time=w.mission_time,
        max_steps=w.max_steps,
    )


@pytree_dataclass
class EnvState:
    """The world between two decisions (the carry of `rollout`, the state of `step`).

    A drone is *pending* while ``arrival`` is finite (it flies to ``target``), and *home*
    once it has landed at O (``arrival`` +inf again, ``flights >= 1``). Before its first
    decision at time 0 a drone is at O with ``flights == 0`` and ``arrival`` +inf.
    """

    target: jax.Array  # [N] int32 destination of the pending flight (C = the depot O)
    arrival: jax.Array  # [N] arrival time of the pending flight, seconds; +inf if none
    flights: jax.Array  # [N] int32 k, flights landed so far
    visited: jax.Array  # [N, C] bool clusters each drone has visited
    served_by: jax.Array  # [C, M] int32 n * K + j of the serving flight, -1 if unserved
    home_time: jax.Array  # [N] time the drone landed at O, seconds (0 until then)
    actor: jax.Array  # [] int32 drone whose decision comes next; N once every drone is home
    location: jax.Array  # [] int32 where the actor stands (C = the depot O)
    departure: jax.Array  # [] the actor's departure time t_dep, seconds
    clock: jax.Array  # [] time of the latest processed arrival, seconds (0 at the start)


@pytree_dataclass
class Landing:
    """What one processed arrival did (`land`); ``live`` is False (and the arrival did
    nothing) when the drone had none pending."""

    drone: jax.Array  # [] int32 the drone that landed
    live: jax.Array  # [] bool an arrival was pending
    at_cluster: jax.Array  # [] bool it landed at a cluster (it decides next)
    cluster: jax.Array  # [] int32 where it landed, clipped to 0..C-1 (valid if at_cluster)
    flight: jax.Array  # [] int32 j, the 0-based index of the flight that ended
    time: jax.Array  # [] arrival time, seconds (0 if not live)
    hover: jax.Array  # [] hover time at the cluster, seconds
    served: jax.Array  # [M] bool users of the cluster served on this arrival
    n_served: jax.Array  # [] int32 number of them
    departure: jax.Array  # [] time + hover: when the drone decides again, seconds


def initial_state(env: EnvParams) -> EnvState:
    """Every drone at O at time 0 before its first decision; drone 0 decides first."""
    n_clusters, n_slots, n_drones = env.delay.shape
    dtype = env.flight_time.dtype
    return EnvState(
        target=jnp.full((n_drones,), n_clusters, jnp.int32),
        arrival=jnp.full((n_drones,), jnp.inf, dtype),
        flights=jnp.zeros((n_drones,), jnp.int32),
        visited=jnp.zeros((n_drones, n_clusters), bool),
        served_by=jnp.full((n_clusters, n_slots), -1, jnp.int32),
        home_time=jnp.zeros((n_drones,), dtype),
        actor=jnp.zeros((), jnp.int32),
        location=jnp.asarray(n_clusters, jnp.int32),
        departure=jnp.zeros((), dtype),
        clock=jnp.zeros((), dtype),
    )


def legal_action(mask: jax.Array, action) -> jax.Array:
    """``action`` if it is in ``0..C`` and allowed by ``mask`` [L] bool, else C (home)."""
    n_loc = mask.shape[-1]
    action = jnp.asarray(action, jnp.int32)
    ok = (action >= 0) & (action < n_loc) & mask[jnp.clip(action, 0, n_loc - 1)]
    return jnp.where(ok, action, n_loc - 1).astype(jnp.int32)


def next_drone(state: EnvState) -> jax.Array:
    """[] int32 drone of the earliest pending arrival, ties by smallest index (0 if none)."""
    return jnp.argmin(state.arrival).astype(jnp.int32)


def land(env: EnvParams, state: EnvState, drone) -> tuple[EnvState, Landing]:
    """Process the pending arrival of `drone` (docs/rules.md, docs/model.md section 4.4).

    Ends its flight (``flights += 1``, no flight pending). At a cluster: serves the
    pending users it can (hovering at most the return slack) and marks the cluster
    visited; at O: records the landing time. A drone with no pending arrival leaves the
    state unchanged. The drone's next flight is set by `dispatch`.
    """
    n_clusters, n_slots, n_drones = env.delay.shape
    n_steps = env.max_steps
    drones = jnp.arange(n_drones, dtype=jnp.int32)
    clusters_idx = jnp.arange(n_clusters, dtype=jnp.int32)
    t = state.arrival[drone]
    live = jnp.isfinite(t)
    c = state.target[drone]
    j = state.flights[drone]  # this arrival ends flight j (0-based)
    at_cluster = live & (c < n_clusters)
    cc = jnp.minimum(c, n_clusters - 1)
    t_safe = jnp.where(live, t, 0.0)

    on_row = clusters_idx == cc  # [C]
    req = env.request_time[cc]  # [M]
    dly = env.delay[cc, :, drone]  # [M]
    free = state.served_by[cc] < 0
    pending = at_cluster & free & (req <= t_safe)
    needed = jnp.maximum(jnp.max(jnp.where(pending, dly, 0.0)) - env.pass_time, 0.0)
    slack = jnp.maximum(env.mission_time - t_safe - env.flight_time[cc, n_clusters], 0.0)
    serve_all = needed <= slack
    hover = jnp.where(at_cluster, jnp.where(serve_all, needed, slack), 0.0)
    serve = pending & (serve_all | (dly <= slack + env.pass_time))
    code = drone * n_steps + j

    me = (drones == drone) & live  # [N]
    visited_me = state.visited[drone] | (on_row & at_cluster)
    new = dataclasses.replace(
        state,
        arrival=jnp.where(me, jnp.inf, state.arrival),
        flights=jnp.where(me, j + 1, state.flights),
        visited=jnp.where(me[:, None], visited_me[None, :], state.visited),
        served_by=jnp.where(on_row[:, None] & serve[None, :], code, state.served_by),
        home_time=jnp.where(me & (c == n_clusters), t_safe, state.home_time),
        clock=jnp.where(live, t_safe, state.clock),
    )
    landing = Landing(
        drone=jnp.asarray(drone, jnp.int32),
        live=live,
        at_cluster=at_cluster,
        cluster=cc,
        flight=j,
        time=t_safe,
        hover=hover,
        served=serve,
        n_served=jnp.sum(serve, dtype=jnp.int32),
        departure=t_safe + hover,
    )
    return new, landing


def dispatch(env: EnvParams, state: EnvState, drone, location, departure, action, go=True):
    """Start `drone`'s flight from `location` at `departure` (s) to `action` (C = home).

    `action` must already be legal (`legal_action`); nothing changes where `go` is False.
    Returns the new `EnvState`.
    """
    n_drones = state.arrival.shape[0]
    me = (jnp.arange(n_drones, dtype=jnp.int32) == drone) & go
    arrival = departure + env.flight_time[location, action]
    return dataclasses.replace(
        state,
        target=jnp.where(me, action, state.target),
        arrival=jnp.where(me, arrival, state.arrival),
    )


def rollout(policy: Policy, policy_params, env: EnvParams, uniforms: jax.Array) -> Episode:
    """Run one episode of docs/model.md section 4 and return its `Episode`.

    `policy` is a static callable (see `Policy`), `uniforms` [N, K] in [0, 1) are the
    random numbers of each decision. Jit and vmap freely, e.g.
    ``jax.jit(jax.vmap(partial(rollout, policy), in_axes=(None, 0, 0)))``.

    Built from the event functions that `uavmeta.env.step` uses: every drone decides at
    O at time 0 (in index order), then a scan of exactly ``N * K`` events, each the
    earliest pending arrival (`next_drone`, `land`) followed by that drone's decision
    (`action_mask`, the policy, `legal_action`, `dispatch`) if it landed at a cluster.
    """
    n_clusters, n_slots, n_drones = env.delay.shape
    n_steps, n_loc = env.max_steps, n_clusters + 1
    dtype = env.flight_time.dtype
    drones = jnp.arange(n_drones, dtype=jnp.int32)
    steps = jnp.arange(n_steps, dtype=jnp.int32)
    uniforms = uniforms.astype(dtype)

    def decide(drone, location, departure, flights, visited):
        view = DroneView(drone, location, departure, flights, visited)
        mask = action_mask(env, location, departure, flights)
        u = uniforms[drone, jnp.minimum(flights, n_steps - 1)]
        action, logp = policy(policy_params, view, mask, u)
        return legal_action(mask, action), logp, mask

    # Decision 0 of every drone, at O at time 0 (a vectorised `dispatch` of all drones).
    state = initial_state(env)
    home = state.target
    zeros_f = state.home_time
    act0, logp0, mask0 = jax.vmap(decide)(drones, home, zeros_f, state.flights, state.visited)
    state = dataclasses.replace(state, target=act0, arrival=env.flight_time[n_clusters, act0])

    def per_step(first, fill, dt):
        buf = jnp.full((n_drones, n_steps), fill, dt)
        return buf.at[:, 0].set(first) if first is not None else buf

    rec = {
        "location": per_step(home, n_clusters, jnp.int32),
        "departure": per_step(zeros_f, 0.0, dtype),
        "mask": jnp.zeros((n_drones, n_steps, n_loc), bool).at[:, 0].set(mask0),
        "action": per_step(act0, n_clusters, jnp.int32),
        "logp": per_step(logp0.astype(dtype), 0.0, dtype),
        "valid": per_step(jnp.ones((n_drones,), bool), False, bool),
        "arrival": per_step(None, 0.0, dtype),
        "hover": per_step(None, 0.0, dtype),
        "n_served": per_step(None, 0, jnp.int32),
    }

    def event(carry, _):
        state, r = carry
        i = next_drone(state)
        state, landed = land(env, state, i)
        j, cc, departure = landed.flight, landed.cluster, landed.departure
        # Decide the next flight (after K-1 clusters the mask leaves only home).
        action, logp, mask = decide(i, cc, departure, j + 1, state.visited[i])
        state = dispatch(env, state, i, cc, departure, action, landed.at_cluster)

        me = (drones == i) & landed.live  # [N]
        here = me[:, None] & (steps == j)[None, :]  # [N, K] cell of flight j
        nxt = jnp.minimum(j + 1, n_steps - 1)
        there = me[:, None] & (steps == nxt)[None, :] & landed.at_cluster  # decision j+1
        rec = {
            "arrival": jnp.where(here, landed.time, r["arrival"]),
            "hover": jnp.where(here, landed.hover, r["hover"]),
            "n_served": jnp.where(here, landed.n_served, r["n_served"]),
            "location": jnp.where(there, cc, r["location"]),
            "departure": jnp.where(there, departure, r["departure"]),
            "mask": jnp.where(there[:, :, None], mask[None, None, :], r["mask"]),
            "action": jnp.where(there, action, r["action"]),
            "logp": jnp.where(there, logp.astype(dtype), r["logp"]),
            "valid": r["valid"] | there,
        }
        return (state, rec), None

    (state, r), _ = jax.lax.scan(event, (state, rec), None, length=n_drones * n_steps)
    mu = r["n_served"].astype(dtype) / jnp.maximum(env.n_countable, 1.0)
    reward = jnp.sum(mu, axis=0)
    return Episode(
        location=r["location"],
        departure=r["departure"],
        mask=r["mask"],
        action=jnp.where(r["valid"], r["action"], n_clusters),
        logp=jnp.where(r["valid"], r["logp"], 0.0),
        valid=r["valid"],
        arrival=r["arrival"],
        hover=r["hover"],
        n_served=r["n_served"],
        mu=mu,
        home_time=state.home_time,
        served_by=state.served_by,
        reward=reward,
        utility=jnp.sum(reward),
    )


def instance_env_params(inst, dtype=jnp.float32) -> EnvParams:
    """`EnvParams` of an `uavmeta.scenario.instance.Instance` in the given float dtype.

    Float64 needs ``jax.config.update("jax_enable_x64", True)`` first.
    """
    from uavmeta.scenario.layout import cluster_slots

    cast = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return env_params_from_arrays(
        cast(inst.clusters),
        inst.active,
        cast(inst.request_time),
        cast(inst.bits),
        cast(inst.rate),
        slots=cluster_slots(inst.user_cluster, inst.n_clusters),
        speed=inst.speed,
        service_radius=inst.service_radius,
        mission_time=inst.mission_time,
        max_steps=inst.max_steps,
        origin=cast(inst.origin),
    )


def plans_array(plans, n_drones: int, width: int) -> np.ndarray:
    """Open-loop plans as an int32 array [N, width] for `plan_policy`, padded with -1.

    `plans` is one cluster list per drone; entries past `width` are dropped (the mask
    sends a drone home after K-1 clusters anyway).
    """
    out = np.full((n_drones, width), -1, np.int32)
    for n, plan in enumerate(plans):
        p = list(plan)[:width]
        out[n, : len(p)] = p
    return out


def episode_to_dict(episode: Episode, env: EnvParams) -> dict:
    """The outcome document of docs/model.md section 7.2 from one (unbatched) `Episode`.

    Host-side (numpy); user indices are positions in the instance's user list.
    """
    ep = jax.tree.map(np.asarray, episode)
    user_index = np.asarray(env.user_index)
    n_drones, n_steps = ep.action.shape
    n_clusters = ep.mask.shape[-1] - 1
    drones = []
    for n in range(n_drones):
        visits = []
        for j in range(n_steps):
            if not ep.valid[n, j] or ep.action[n, j] >= n_clusters:
                continue
            code = n * n_steps + j
            served = sorted(int(u) for u in user_index[ep.served_by == code])
            visits.append(
                {
                    "cluster": int(ep.action[n, j]),
                    "arrival": float(ep.arrival[n, j]),
                    "hover": float(ep.hover[n, j]),
                    "served": served,
                }
            )
        drones.append({"visits": visits, "home": float(ep.home_time[n])})
    return {"G": float(ep.utility), "r": [float(x) for x in ep.reward], "drones": drones}
