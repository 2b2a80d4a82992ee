"""Open-loop plans on instance files: fly them with either engine, or draw random ones.

A joint plan is one cluster list per drone (docs/model.md section 7.1); the drone flies
home after its list ends, or earlier when its next planned cluster is masked
(docs/model.md section 7.2).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from uavmeta.env.core import episode_to_dict, instance_env_params, plans_array, rollout
from uavmeta.env.policies import plan_policy
from uavmeta.env.reference import (
    outcome_to_dict,
    plan_decider,
    simulate,
    uniform_feasible_decider,
)
from uavmeta.scenario.instance import Instance

__all__ = ["ENGINES", "random_feasible_plans", "simulate_instance"]

ENGINES = ("jax", "reference")


def simulate_instance(inst: Instance, engine: str = "reference") -> dict:
    """Execute the plans of `inst` and return the outcome document (docs/model.md section 7.2).

    `engine` is ``"reference"`` (the plain-Python simulator) or ``"jax"`` (the jitted core,
    run in float64 so that both engines agree to 1e-6 s). A missing ``plans`` entry means
    every drone stays home. The document holds ``G`` (fraction of requests served, in
    [0, 1]), ``r`` [K] (team reward of every drone's k-th flight) and per drone its visits
    (cluster, arrival and hover in seconds, served user indices) and its home time in s.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine: unknown engine {engine!r}; allowed: {', '.join(ENGINES)}")
    plans = inst.plans if inst.plans is not None else [()] * inst.n_drones
    if engine == "reference":
        return outcome_to_dict(simulate(inst, plan_decider(plans)))
    with jax.enable_x64(True):  # scoped: the caller's float32 default is left alone
        env = instance_env_params(inst, jnp.float64)
        plan_arr = jnp.asarray(plans_array(plans, inst.n_drones, inst.max_steps))
        u = jnp.zeros((inst.n_drones, inst.max_steps), jnp.float64)
        episode = jax.jit(rollout, static_argnums=0)(plan_policy, plan_arr, env, u)
        return episode_to_dict(episode, env)


def random_feasible_plans(
    inst: Instance, rng: np.random.Generator, count: int
) -> list[tuple[tuple[int, ...], ...]]:
    """`count` joint plans flown by the random feasible heuristic on `inst`.

    Each plan takes ``N x K`` uniforms from `rng` (one per decision, drawn as one
    ``[N, K]`` block) and is the cluster sequence the reference simulator flies with
    them: a tuple of N tuples of cluster indices, every one feasible, so `simulate`
    replays it as written.
    """
    out = []
    for _ in range(count):
        u = rng.random((inst.n_drones, inst.max_steps))
        flown = simulate(inst, uniform_feasible_decider(u))
        out.append(tuple(tuple(v.cluster for v in d.visits) for d in flown.drones))
    return out
