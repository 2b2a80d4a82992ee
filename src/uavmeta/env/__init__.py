"""Env layer: the event-driven world as pure JAX functions, and its plain-Python reference."""

from uavmeta.env.core import (
    DroneView,
    EnvParams,
    Episode,
    Policy,
    action_mask,
    env_params_from_arrays,
    episode_to_dict,
    instance_env_params,
    make_env_params,
    observation,
    plans_array,
    rollout,
    time_tolerance,
)
from uavmeta.env.policies import (
    masked_categorical,
    masked_log_softmax,
    plan_policy,
    random_feasible_policy,
)

__all__ = [
    "DroneView",
    "EnvParams",
    "Episode",
    "Policy",
    "action_mask",
    "env_params_from_arrays",
    "episode_to_dict",
    "instance_env_params",
    "make_env_params",
    "masked_categorical",
    "masked_log_softmax",
    "observation",
    "plan_policy",
    "plans_array",
    "random_feasible_policy",
    "rollout",
    "time_tolerance",
]
