"""QMIX (baseline, docs/learning.md): the VD-RL update with the sum of the drones' values
replaced by a monotonic hypernetwork mixer, ``V(S_k) = Mix(V_1..V_N; S_k)``.

The global state ``S_k`` is every drone's state at its k-th decision (0 once home) and
its validity flag. The team advantage is ``A_k = N r_k + gamma V(S_{k+1}) - V(S_k)``
with ``V(S_k) = 0`` once every drone is home; the per-drone critics and the mixer
descend ``sum_k A_k^2``. QMIX has no per-drone decomposition of A, so every drone's
actor ascends ``sum_k (A_k / N) log pi_n`` (the 1/N puts it on the scale of VD-RL's
individual advantages, which sum to A_k).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from uavmeta.algos import vdrl
from uavmeta.algos.base import Algorithm, action_log_probs, loss_with_aux, mean_entropy
from uavmeta.algos.losses import (
    mixer_weights,
    policy_gradient_loss,
    qmix_mix,
    squared_loss,
    td_error,
)
from uavmeta.algos.networks import (
    NetSpec,
    actor_policy,
    drone_policy_params,
    global_state,
    init_mlp,
)

__all__ = ["ALGO", "init_params", "mixed_values", "qmix_loss"]


def _state_dim(spec: NetSpec) -> int:
    return spec.n_drones * (spec.obs_dim + 1)


def init_params(key: jax.Array, spec: NetSpec) -> dict:
    """VD-RL's per-drone actors and critics plus the mixer's hypernetworks."""
    k_v, k1, k2, k3, k4 = jax.random.split(key, 5)
    params = vdrl.init_params(k_v, spec)
    s, n, m, h = _state_dim(spec), spec.n_drones, spec.mixer_embed, spec.mixer_hyper_hidden
    mixer = {
        "w1": init_mlp(k1, (s, n * m), spec.init, 1.0),
        "b1": init_mlp(k2, (s, m), spec.init, 1.0),
        "w2": init_mlp(k3, (s, m), spec.init, 1.0),
        "b2": init_mlp(k4, (s, h, 1), spec.init, 1.0),
    }
    return {"actor": params["actor"], "critic": {"agents": params["critic"], "mixer": mixer}}


def mixed_values(critic: dict, obs, valid, spec: NetSpec):
    """(``V(S_k)`` [E, K] from the mixer, 0 once all drones are home; ``V_n`` [E, N, K])."""
    v = vdrl.drone_values(critic["agents"], obs, valid, spec)
    state = global_state(obs, valid)
    w1, b1, w2, b2 = mixer_weights(critic["mixer"], state, spec.n_drones, spec.mixer_embed)
    total = qmix_mix(jnp.moveaxis(v, 1, 2), w1, b1, w2, b2)
    return jnp.where(jnp.any(valid, axis=1), total, 0.0), v


def qmix_loss(params: dict, exp, spec: NetSpec, gamma, entropy_coef=0.0):
    """QMIX loss on an `Experience` -> (loss [], aux); see the module docstring."""
    total, v = mixed_values(params["critic"], exp.obs, exp.valid, spec)
    team = td_error(spec.n_drones * exp.reward, total, gamma)  # [E, K]
    critic_loss = squared_loss(team)
    logp, logits = action_log_probs(params["actor"], exp, spec)
    adv = jnp.broadcast_to(team[:, None, :] / spec.n_drones, logp.shape)
    actor_loss = policy_gradient_loss(adv, logp, exp.valid)
    entropy = mean_entropy(logits, exp, spec)
    return loss_with_aux(
        critic_loss,
        actor_loss,
        entropy,
        v,
        entropy_coef,
        team_v0=total[:, 0],
    )


ALGO = Algorithm(
    name="qmix",
    init=init_params,
    policy=lambda spec: partial(actor_policy, (spec, False)),
    policy_params=drone_policy_params,
    loss=qmix_loss,
)
"""QMIX as an `uavmeta.algos.base.Algorithm`."""
