"""IAC (baseline, docs/learning.md): independent actor-critic, each drone learning from
its own reward ``mu_{n,k}``.

As the paper (the defaults): one actor and one critic shared by all drones (the drone
id appended to the state) and the one-step TD error
``delta_{n,k} = mu_{n,k} + gamma V(s_{n,k+1}, n) - V(s_{n,k}, n)``, the critic on its
square, the actor on delta. Two ablations (`uavmeta.config.IacConfig`): separate
per-drone networks (``shared_network: false``, VD-RL's architecture) and VD-RL's
estimator (``estimator: gae``: GAE(lambda) of the own-reward TD errors, the critic
regressing the lambda-return).
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp

from uavmeta.algos import vdrl
from uavmeta.algos.base import Algorithm, action_log_probs, loss_with_aux, mean_entropy
from uavmeta.algos.losses import (
    gae,
    lambda_return_loss,
    policy_gradient_loss,
    squared_loss,
    td_error,
)
from uavmeta.algos.networks import (
    NetSpec,
    actor_policy,
    drone_policy_params,
    init_mlp,
    mlp_apply,
    with_drone_id,
)

__all__ = ["ALGO", "iac_loss", "init_params", "shared_values"]


def init_params(key: jax.Array, spec: NetSpec) -> dict:
    """One shared actor (D + N -> L) and critic (D + N -> 1), leaves without agent axis."""
    k_a, k_c = jax.random.split(key)
    d = spec.obs_dim + spec.n_drones
    return {
        "actor": init_mlp(
            k_a, (d, *spec.actor_hidden, spec.n_locations), spec.init, spec.actor_out_scale
        ),
        "critic": init_mlp(k_c, (d, *spec.critic_hidden, 1), spec.init, spec.critic_out_scale),
    }


def shared_values(critic, obs: jax.Array, valid: jax.Array, spec: NetSpec) -> jax.Array:
    """``V(s_{n,k}, n)`` [E, N, K] of the shared critic; 0 where invalid."""
    drone = jnp.broadcast_to(jnp.arange(spec.n_drones)[None, :, None], obs.shape[:-1])
    v = mlp_apply(critic, with_drone_id(obs, drone, spec.n_drones), spec.activation)[..., 0]
    return jnp.where(valid, v, 0.0)


def iac_loss(
    params: dict,
    exp,
    spec: NetSpec,
    gamma,
    entropy_coef=0.0,
    *,
    shared: bool,
    estimator: str,
    lam: float | None = None,
):
    """IAC loss on an `Experience` -> (loss [], aux).

    ``estimator="td"``: ``mean_E sum_{n,k} delta^2 - mean_E sum_{n,k} delta log pi - c H``
    (delta a constant in the actor term); ``"gae"``: advantage ``gae(mu, V, gamma, lam)``,
    critic on the lambda-return. `shared` selects the shared network (leaves without
    agent axis) or per-drone ones (leaves [N, ...]), matching the parameters. The options
    are `uavmeta.config.IacConfig`'s, whose defaults are the only ones (``ALGO`` passes
    them); ``lam`` goes with ``estimator="gae"`` (a missing one is a ValueError).
    """
    if shared:
        v = shared_values(params["critic"], exp.obs, exp.valid, spec)
    else:
        v = vdrl.drone_values(params["critic"], exp.obs, exp.valid, spec)
    if estimator == "td":
        adv = td_error(exp.mu, v, gamma)  # [E, N, K]
        critic_loss = squared_loss(adv)
    elif estimator == "gae":
        if lam is None:
            raise ValueError("algo.lam: the gae estimator needs GAE's lambda, got None")
        adv = gae(exp.mu, v, gamma, lam)
        critic_loss = lambda_return_loss(adv, v, exp.valid)
    else:
        raise ValueError(f"algo.estimator: unknown value {estimator!r}; allowed: td, gae")
    logp, logits = action_log_probs(params["actor"], exp, spec, shared=shared)
    actor_loss = policy_gradient_loss(adv, logp, exp.valid)
    entropy = mean_entropy(logits, exp, spec)
    return loss_with_aux(critic_loss, actor_loss, entropy, v, entropy_coef)


def _configure(algorithm: Algorithm, opts) -> Algorithm:
    """Separate per-drone networks (VD-RL's) when ``opts.shared_network`` is false."""
    if opts.shared_network:
        return algorithm
    return dataclasses.replace(
        algorithm,
        init=vdrl.init_params,
        policy=lambda spec: partial(actor_policy, (spec, False)),
        policy_params=drone_policy_params,
    )


ALGO = Algorithm(
    name="iac",
    init=init_params,
    policy=lambda spec: partial(actor_policy, (spec, True)),
    policy_params=lambda params, env: (params["actor"], env.mission_time),
    loss=iac_loss,
    loss_options=lambda opts: {
        "shared": opts.shared_network,
        "estimator": opts.estimator,
        "lam": opts.lam,
    },
    configure=_configure,
)
"""IAC as an `uavmeta.algos.base.Algorithm` (options: `uavmeta.config.IacConfig`)."""
