"""VD-RL (paper Algorithm 1): per-drone actors and critics, value decomposition
``V(S) = sum_n V_n(s_n)`` (docs/learning.md).

Per update on an experience (E episodes, N drones, K decisions), by ``credit``:

- ``wall_time`` (default): decision k of drone n is credited with ``R_{n,k}``, the team
  service landing between this decision and its next one (`window_return`; so
  ``sum_k R_{n,k} = G`` and ``sum_n V_n(s_{n,0})`` estimates ``N G``). The advantage is
  GAE(lambda) of ``d_{n,k} = R_{n,k} + gamma V_n(s_{n,k+1}) - V_n(s_{n,k})`` over the
  drone's own decisions (`gae`); the critics regress the lambda-return held constant
  (`lambda_return_loss`); drone n's actor ascends ``sum_k A~_{n,k} log pi_n``.
- ``step`` (the paper's eq. 8-12 as printed): team advantage
  ``A_k = N r_k + gamma sum_n V_n(s_{n,k+1}) - sum_n V_n(s_{n,k})``, the critics descend
  ``sum_k A_k^2`` (full gradient through both value terms, eq. 14); the actors ascend
  the individual advantage ``A~_{n,k} = r_k + gamma V_n(s_{n,k+1}) - V_n(s_{n,k})``
  (``actor_advantage="individual"``) or ``A_k / N`` (``"team_share"``, an ablation).

A drone's value is 0 once it is home (and after step K).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from uavmeta.algos.base import Algorithm, action_log_probs, loss_with_aux, mean_entropy
from uavmeta.algos.losses import (
    gae,
    lambda_return_loss,
    policy_gradient_loss,
    squared_loss,
    td_error,
    window_return,
)
from uavmeta.algos.networks import (
    NetSpec,
    actor_policy,
    apply_stacked,
    drone_policy_params,
    init_stacked,
)

__all__ = ["ALGO", "drone_values", "init_params", "step_credit_terms", "vdrl_loss"]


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


def drone_values(critic, obs: jax.Array, valid: jax.Array, spec: NetSpec) -> jax.Array:
    """``V_n(s_{n,k})`` [E, N, K] from per-drone critics (leaves [N, ...]); 0 where the
    drone is home (``valid`` False)."""
    v = apply_stacked(critic, obs, spec.activation, agent_axis=1)[..., 0]
    return jnp.where(valid, v, 0.0)


def step_credit_terms(values: jax.Array, reward: jax.Array, gamma):
    """Team and individual advantages of VD-RL as the paper prints them (eq. 10, 12).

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
    *,
    credit: str,
    lam: float | None = None,
    actor_advantage: str | None = None,
):
    """VD-RL loss on an `uavmeta.algos.rollout.Experience` -> (loss [], aux dict).

    ``loss = critic loss - mean_E sum_{n,k} A~_{n,k} log pi - c H`` (module docstring);
    the advantage is a constant in the actor term and the critic terms do not reach the
    actors, so one gradient gives both updates. `credit`, `lam` and `actor_advantage` are
    the options of `uavmeta.config.VdrlConfig`, whose defaults are the only ones (``ALGO``
    passes them): lam (in [0, 1]) goes with ``credit="wall_time"``, actor_advantage
    (``individual`` or ``team_share``) with ``credit="step"``; a missing one is a
    ValueError.
    """
    v = drone_values(params["critic"], exp.obs, exp.valid, spec)
    if credit == "wall_time":
        if lam is None:
            raise ValueError("algo.lam: wall_time credit needs GAE's lambda, got None")
        reward = window_return(exp.mu, exp.arrival, exp.departure, exp.valid)
        adv = gae(reward, v, gamma, lam)
        critic_loss = lambda_return_loss(adv, v, exp.valid)
    elif credit == "step":
        team, indiv = step_credit_terms(v, exp.reward, gamma)
        critic_loss = squared_loss(team)
        if actor_advantage == "individual":
            adv = indiv
        elif actor_advantage == "team_share":
            adv = jnp.broadcast_to(team[:, None, :] / spec.n_drones, v.shape)
        else:
            raise ValueError(f"algo.actor_advantage: unknown value {actor_advantage!r}")
    else:
        raise ValueError(f"algo.credit: unknown value {credit!r}; allowed: wall_time, step")
    logp, logits = action_log_probs(params["actor"], exp, spec)
    actor_loss = policy_gradient_loss(adv, logp, exp.valid)
    entropy = mean_entropy(logits, exp, spec)
    return loss_with_aux(critic_loss, actor_loss, entropy, v, entropy_coef)


def _policy(spec: NetSpec):
    return partial(actor_policy, (spec, False))


ALGO = Algorithm(
    name="vdrl",
    init=init_params,
    policy=_policy,
    policy_params=drone_policy_params,
    loss=vdrl_loss,
    loss_options=lambda opts: {
        "credit": opts.credit,
        "lam": opts.lam,
        "actor_advantage": opts.actor_advantage,
    },
)
"""VD-RL as an `uavmeta.algos.base.Algorithm` (options: `uavmeta.config.VdrlConfig`)."""
