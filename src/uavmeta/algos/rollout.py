"""Experience: batches of episodes ``[episodes, drones, steps]`` for the learners."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from uavmeta import _random
from uavmeta._pytree import pytree_dataclass
from uavmeta.algos.networks import NetSpec, drone_state
from uavmeta.env.core import EnvParams, Policy, rollout

__all__ = ["Experience", "collect", "experience_from_episodes"]


@pytree_dataclass
class Experience:
    """E episodes of N drones over K decision steps (step j = the (j+1)-th decision).

    - ``obs`` [E, N, K, D]: state s_{n,j} = [one_hot(l, C+1), tau/T, k/K] (0 if invalid)
    - ``location`` [E, N, K] int32: location l at decision j (C where invalid)
    - ``mask`` [E, N, K, L] bool: allowed actions (L = C + 1)
    - ``action`` [E, N, K] int32: chosen action (C where invalid)
    - ``logp`` [E, N, K]: log-probability under the behaviour policy (not differentiable)
    - ``valid`` [E, N, K] bool: the decision was made (drone not home yet)
    - ``mu`` [E, N, K]: individual service rate mu_{n, j+1}, a share of the users
    - ``reward`` [E, K]: team reward r_k = sum_n mu_{n,k}
    - ``utility`` [E]: G = sum_k r_k, in [0, 1]
    - ``departure`` [E, N, K]: decision time t_dep of step j, seconds (0 if invalid)
    - ``arrival`` [E, N, K]: arrival time of flight j, seconds (0 if none)
    """

    obs: jax.Array
    location: jax.Array
    mask: jax.Array
    action: jax.Array
    logp: jax.Array
    valid: jax.Array
    mu: jax.Array
    reward: jax.Array
    utility: jax.Array
    departure: jax.Array
    arrival: jax.Array


def experience_from_episodes(ep, mission_time, spec: NetSpec) -> Experience:
    """Turn a batch of `uavmeta.env.core.Episode` (leading axis E) into an `Experience`.

    mission_time: T in seconds (scalar, or [E] when the episodes have their own envs);
    states as `uavmeta.algos.networks.drone_state` (decision j is made after j flights).
    """
    t = jnp.reshape(jnp.asarray(mission_time, ep.departure.dtype), (-1, 1, 1))
    flights = jnp.arange(ep.location.shape[-1], dtype=jnp.int32)
    obs = drone_state(ep.location, ep.departure, flights, t, spec)
    obs = jnp.where(ep.valid[..., None], obs, 0.0)
    return Experience(
        obs=obs,
        location=ep.location,
        mask=ep.mask,
        action=ep.action,
        logp=ep.logp,
        valid=ep.valid,
        mu=ep.mu,
        reward=ep.reward,
        utility=ep.utility,
        departure=ep.departure,
        arrival=ep.arrival,
    )


def collect(
    policy: Policy,
    policy_params,
    env: EnvParams,
    key: jax.Array,
    n_episodes: int,
    spec: NetSpec,
    batched_env: bool = False,
) -> tuple[Experience, object]:
    """Roll out `n_episodes` episodes and return (`Experience`, the raw `Episode` batch).

    `env` is one `EnvParams` replayed by every episode (``fixed`` mode), or with
    ``batched_env`` a tree with a leading axis E, one realization per episode
    (``resample`` mode). Uniforms are ``jax.random.uniform(key, (E, N, K))``.
    """
    n_drones = env.delay.shape[-1]
    shape = (n_episodes, n_drones, env.max_steps)
    uniforms = _random.uniform(key, shape, dtype=env.flight_time.dtype)  # = jax.random's
    run = partial(rollout, policy, policy_params)
    env_axis = 0 if batched_env else None
    ep = jax.vmap(run, in_axes=(env_axis, 0))(env, uniforms)
    return experience_from_episodes(ep, env.mission_time, spec), ep
