"""VD-RL (paper Algorithm 1, SPEC section 5): per-drone actors and critics, value
decomposition ``V(S_k) = sum_n V_n(s_{n,k})``.

Per update on an experience (E episodes, N drones, K steps):

- team advantage ``A_k = N r_k + gamma sum_n V_n(s_{n,k+1}) - sum_n V_n(s_{n,k})``;
  the critics descend ``sum_k A_k^2`` (full gradient through both value terms, eq. 14);
- individual advantage ``A~_{n,k} = r_k + gamma V_n(s_{n,k+1}) - V_n(s_{n,k})``, a
  constant, and drone n's actor ascends ``sum_k A~_{n,k} log pi_n(a_{n,k}|s_{n,k})``;
- a drone's value is 0 once it is home (and after step K).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from uavmeta.algos.base import Algorithm, action_log_probs, loss_with_aux, mean_entropy
from uavmeta.algos.losses import (
    policy_gradient_loss,
    squared_loss,
    td_error,
    team_return_after,
)
from uavmeta.algos.networks import (
    NetSpec,
    actor_policy,
    apply_stacked,
    home_state,
    init_stacked,
)

__all__ = ["ALGO", "drone_values", "init_params", "vdrl_loss", "vdrl_terms"]


def init_params(key: jax.Array, spec: NetSpec) -> dict:
    """Per-drone actor (D -> L) and critic (D -> 1) MLPs, leaves [N, ...]."""
    k_a, k_c = jax.random.split(key)
    d, n = spec.obs_dim, spec.n_drones
    return {
        "actor": init_stacked(
            k_a, n, (d, *spec.actor_hidden, spec.n_locations), spec.init, spec.actor_out_scale
        ),
        "critic": init_stacked(
            k_c, n, (d, *spec.critic_hidden, 1), spec.init, spec.critic_out_scale
        ),
    }


def drone_values(
    critic, obs: jax.Array, valid: jax.Array, spec: NetSpec, home_value: str = "zero"
) -> jax.Array:
    """``V_n(s_{n,k})`` [E, N, K] from per-drone critics (leaves [N, ...]).

    Where the drone is home (``valid`` False) the value is 0 (``home_value="zero"``,
    SPEC 5) or the critic's value of the home state `home_state` (``"learned"``).
    """
    if home_value == "learned":
        obs = jnp.where(valid[..., None], obs, home_state(obs, spec))
        return apply_stacked(critic, obs, spec.activation, agent_axis=1)[..., 0]
    if home_value != "zero":
        raise ValueError(f"train.home_value: unknown value {home_value!r}; allowed: zero, learned")
    v = apply_stacked(critic, obs, spec.activation, agent_axis=1)[..., 0]
    return jnp.where(valid, v, 0.0)


def vdrl_terms(values: jax.Array, reward: jax.Array, gamma):
    """Team and individual advantages of VD-RL.

    values [E, N, K] (0 where invalid), reward [E, K] team rewards r_k ->
    (team A [E, K], individual A~ [E, N, K]); ``sum_n A~_{n,k} = A_k``.
    """
    n = values.shape[-2]
    team = td_error(n * reward, jnp.sum(values, axis=-2), gamma)
    indiv = td_error(reward[..., None, :], values, gamma)
    return team, indiv


def vdrl_loss(
    params: dict,
    exp,
    spec: NetSpec,
    gamma,
    entropy_coef=0.0,
    individual_weight=0.0,
    home_value: str = "zero",
    team_credit: str = "step",
):
    """VD-RL loss on an `uavmeta.algos.rollout.Experience` -> (loss [], aux dict).

    ``loss = mean_E sum_k A_k^2 + w mean_E sum_{n,k} A~_{n,k}^2
    - mean_E sum_{n,k} A~_{n,k} log pi - c H``; the actor term does not reach the critics
    (A~ is a constant) and the critic terms do not reach the actors, so one gradient gives
    both updates. SPEC 5 is ``w = 0`` and ``home_value="zero"``; the options are
    `TrainConfig.critic_individual_weight` and `TrainConfig.home_value`.
    """
    if team_credit == "time":
        # Each decision is credited with the team reward earned after it in wall time;
        # the critics regress on that return and serve as the actors' baselines.
        v = drone_values(params["critic"], exp.obs, exp.valid, spec)
        ret = team_return_after(exp.mu, exp.departure, exp.arrival)
        indiv = jnp.where(exp.valid, ret - v, 0.0)
        critic_loss = squared_loss(indiv)
    elif team_credit == "step":
        v = drone_values(params["critic"], exp.obs, exp.valid, spec, home_value)
        team, indiv = vdrl_terms(v, exp.reward, gamma)
        critic_loss = squared_loss(team) + individual_weight * squared_loss(indiv)
    else:
        raise ValueError(f"train.team_credit: unknown value {team_credit!r}; allowed: step, time")
    logp, logits = action_log_probs(params["actor"], exp, spec)
    actor_loss = policy_gradient_loss(indiv, logp, exp.valid)
    entropy = mean_entropy(logits, exp, spec)
    return loss_with_aux(
        critic_loss,
        actor_loss,
        entropy,
        v,
        entropy_coef,
    )


def _policy(spec: NetSpec):
    return partial(actor_policy, (spec, False))


ALGO = Algorithm(
    name="vdrl",
    init=init_params,
    policy=_policy,
    policy_params=lambda params, env: (params["actor"], env.mission_time),
    loss=vdrl_loss,
    loss_options=lambda tc: {
        "individual_weight": tc.critic_individual_weight,
        "home_value": tc.home_value,
        "team_credit": tc.team_credit,
    },
)
"""VD-RL as an `uavmeta.algos.base.Algorithm`."""
