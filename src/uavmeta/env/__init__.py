"""Env layer: the event-driven world as pure JAX functions, and its plain-Python reference.

`rollout` runs whole episodes under a policy; `reset` / `step` drive the same world one
decision at a time (Gymnax style, see docs/env.md); `simulate_instance` flies the plans
of an instance file with either engine.
"""

from uavmeta.env.core import (
    DroneView,
    EnvParams,
    EnvState,
    Episode,
    Landing,
    Policy,
    action_mask,
    dispatch,
    env_params_from_arrays,
    episode_to_dict,
    initial_state,
    instance_env_params,
    land,
    legal_action,
    make_env_params,
    next_drone,
    observation,
    plans_array,
    rollout,
    time_tolerance,
)
from uavmeta.env.plans import random_feasible_plans, simulate_instance
from uavmeta.env.policies import (
    masked_categorical,
    masked_log_softmax,
    plan_policy,
    random_feasible_policy,
)
from uavmeta.env.step import Obs, drone_state, observe, reset, step

__all__ = [
    "DroneView",
    "EnvParams",
    "EnvState",
    "Episode",
    "Landing",
    "Obs",
    "Policy",
    "action_mask",
    "dispatch",
    "drone_state",
    "env_params_from_arrays",
    "episode_to_dict",
    "initial_state",
    "instance_env_params",
    "land",
    "legal_action",
    "make_env_params",
    "masked_categorical",
    "masked_log_softmax",
    "next_drone",
    "observation",
    "observe",
    "plan_policy",
    "plans_array",
    "random_feasible_plans",
    "random_feasible_policy",
    "reset",
    "rollout",
    "simulate_instance",
    "step",
    "time_tolerance",
]
