"""A Gymnax-style step API over the event-driven world: ``reset`` and ``step``.

The world is asynchronous: drones decide at different times. `step` therefore acts
for one drone at a time, the drone whose decision comes next in simulated time, in
exactly the order `uavmeta.env.core.rollout` processes events: at time 0 every drone
decides at O in index order; afterwards the drone whose arrival at a cluster comes
next (ties by drone index) decides as soon as it has served the cluster, for its
departure after the hover (a drone sees only its own state, so deciding on landing is
the same as deciding at the departure). Arrivals at O need no decision and are
processed inside `step`.

Both functions are pure and jittable, and vmap over a batch of worlds (``params`` is
an `EnvParams`, the realization; the key is unused, since a realization fixes every
random quantity, and is kept for the Gymnax signature)::

    obs, state = reset(key, env)
    while not done:
        action = my_policy(obs)  # obs["action_mask"] [C+1] bool says what is allowed
        obs, state, reward, done, info = step(key, state, action, env)

`step` and `rollout` are built from the same module-level event functions
(`uavmeta.env.core.land`, `dispatch`, `legal_action`, `action_mask`), and a test
drives `step` with the rollout's actions on the engine-comparison worlds and checks
that the two agree exactly. See docs/env.md.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from uavmeta.env.core import (
    EnvParams,
    EnvState,
    action_mask,
    dispatch,
    drone_state,
    initial_state,
    land,
    legal_action,
    next_drone,
)

__all__ = ["Obs", "drone_state", "observe", "reset", "step"]

Obs = dict
"""The observation of the drone that decides next, a dict of arrays:

- ``"observation"`` [C+3] float: its state ``[one_hot(l, C+1), tau / T, k / K]``
  (`drone_state`), all a decentralised policy may see;
- ``"action_mask"`` [C+1] bool: the allowed actions (index C = home, always allowed);
- ``"drone"`` [] int32 its index n (N once every drone is home), ``"location"`` []
  int32 l (C = the depot O), ``"departure"`` [] t_dep in seconds, ``"flights"`` []
  int32 k, ``"visited"`` [C] bool the clusters it has visited (the fields of
  `uavmeta.env.core.DroneView`).
"""


def observe(state: EnvState, params: EnvParams) -> Obs:
    """The `Obs` of the drone that decides next in `state` (home only once all are home)."""
    n_clusters, _, n_drones = params.delay.shape
    done = state.actor >= n_drones
    n = jnp.minimum(state.actor, n_drones - 1)
    flights = state.flights[n]
    mask = action_mask(params, state.location, state.departure, flights)
    mask = mask & jnp.concatenate([jnp.full((n_clusters,), ~done), jnp.ones((1,), bool)])
    return {
        "observation": drone_state(
            state.location,
            state.departure,
            flights,
            params.mission_time,
            n_clusters + 1,
            params.max_steps,
        ),
        "action_mask": mask,
        "drone": state.actor,
        "location": state.location,
        "departure": state.departure,
        "flights": flights,
        "visited": state.visited[n],
    }


def _check_params(params) -> None:
    """TypeError unless `params` is an `EnvParams` (at trace time: costs nothing); a
    config or an instance would fail on a missing attribute."""
    if not isinstance(params, EnvParams):
        raise TypeError(
            "params: expected an EnvParams (uavmeta.env.instance_env_params(inst) of an "
            f"instance, docs/env.md), got {type(params).__name__}"
        )


def reset(key: jax.Array, params: EnvParams) -> tuple[Obs, EnvState]:
    """Start an episode: every drone at O at time 0, drone 0 to decide first.

    key: unused (the realization `params` fixes everything). Returns ``(obs, state)``.
    """
    del key
    _check_params(params)
    state = initial_state(params)
    return observe(state, params), state


def _advance(params: EnvParams, state: EnvState, skip: jax.Array):
    """Process arrivals in event order until one lands at a cluster (that drone becomes
    the actor) or none is pending (actor N). Does nothing where `skip` is True.

    Returns (state, users served per drone [N] int32 during the advance).
    """
    n_drones = state.arrival.shape[0]
    drones = jnp.arange(n_drones, dtype=jnp.int32)

    def pending(carry):
        state, found, _ = carry
        return ~found & jnp.any(jnp.isfinite(state.arrival))

    def one_arrival(carry):
        state, _, served = carry
        i = next_drone(state)
        state, landed = land(params, state, i)
        found = landed.at_cluster
        state = dataclasses.replace(
            state,
            actor=jnp.where(found, i, state.actor),
            location=jnp.where(found, landed.cluster, state.location),
            departure=jnp.where(found, landed.departure, state.departure),
        )
        return state, found, served + jnp.where(drones == i, landed.n_served, 0)

    start = (state, skip, jnp.zeros((n_drones,), jnp.int32))
    state, found, served = jax.lax.while_loop(pending, one_arrival, start)
    actor = jnp.where(found, state.actor, n_drones).astype(jnp.int32)
    return dataclasses.replace(state, actor=actor), served


def step(
    key: jax.Array, state: EnvState, action, params: EnvParams
) -> tuple[Obs, EnvState, jax.Array, jax.Array, dict]:
    """Apply the action of the drone that decides now, then run the world to the next
    decision.

    action: [] int, a cluster 0..C-1 or C (home); a masked or out-of-range action sends
    the drone home, as in the rollout. key: unused.

    Returns ``(obs, state, reward, done, info)``:

    - obs: the `Obs` of the drone that decides next;
    - reward: [N] the service rates ``mu`` earned in this step, ``mu = served / max(1,
      A)`` per drone (A = countable users). Service happens on arriving at a cluster,
      and that arrival hands the next decision to the drone that made it, so at most
      the next actor's entry is non-zero; summed over an episode, ``reward.sum()`` is G
      and ``reward[n]`` drone n's share of it;
    - done: [] bool, every drone is home (later steps change nothing and earn 0);
    - info: ``{"drone": [] int32 the next actor (N when done), "time": [] simulated
      time now, seconds (its arrival; 0 during the time-0 decisions), "departure": []
      its departure time t_dep, seconds, "flights": [] int32 its k, "n_served": [N]
      int32 users served in this step}``.
    """
    del key
    _check_params(params)
    action = jnp.asarray(action)
    if not jnp.issubdtype(action.dtype, jnp.integer):  # at trace time: costs nothing
        raise TypeError(
            f"action: expected an integer, a cluster 0..C-1 or C (home), got {action.dtype}"
            " (an argmax or a sample of the policy, not its probabilities)"
        )
    n_clusters, _, n_drones = params.delay.shape
    finished = state.actor >= n_drones
    n = jnp.minimum(state.actor, n_drones - 1)
    flights = state.flights[n]
    mask = action_mask(params, state.location, state.departure, flights)
    act = legal_action(mask, action)
    state = dispatch(params, state, n, state.location, state.departure, act, ~finished)
    # At time 0 the drones decide in index order before any arrival is processed.
    time_zero_next = ~finished & (flights == 0) & (n + 1 < n_drones)
    state = dataclasses.replace(
        state,
        actor=jnp.where(time_zero_next, n + 1, state.actor).astype(jnp.int32),
        location=jnp.where(time_zero_next, n_clusters, state.location).astype(jnp.int32),
        departure=jnp.where(time_zero_next, 0.0, state.departure).astype(state.departure.dtype),
    )
    state, served = _advance(params, state, time_zero_next)
    dtype = params.flight_time.dtype
    reward = served.astype(dtype) / jnp.maximum(params.n_countable, 1.0)
    obs = observe(state, params)
    done = state.actor >= n_drones
    info = {
        "drone": state.actor,
        "time": state.clock,
        "departure": state.departure,
        "flights": obs["flights"],
        "n_served": served,
    }
    return obs, state, reward, done, info
