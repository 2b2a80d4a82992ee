"""The shape every algorithm module exposes to the training loop (`Algorithm`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from uavmeta.algos.networks import NetSpec, actor_logits, masked_entropy, policy_mask
from uavmeta.env.policies import masked_log_softmax

__all__ = ["Algorithm", "action_log_probs", "loss_with_aux", "mean_entropy"]


@dataclasses.dataclass(frozen=True)
class Algorithm:
    """An algorithm as data: pure functions, no state.

    - ``init(key, spec) -> params`` (``{}`` for heuristics)
    - ``policy(spec) -> Policy`` (a static callable for `uavmeta.env.core.rollout`)
    - ``policy_params(params, env) -> Any`` (what that policy takes as its parameters)
    - ``loss(params, exp, spec, gamma, entropy_coef) -> (loss [], aux)``, None when the
      algorithm does not learn; aux has ``critic_loss``, ``actor_loss``, ``entropy`` []
      and ``v0`` [] (V(S_0)), ``v0_parts`` [N] (V_n(s_{n,0})), episode means.
    """

    name: str
    init: Callable[[jax.Array, NetSpec], Any]
    policy: Callable[[NetSpec], Callable]
    policy_params: Callable[[Any, Any], Any]
    loss: Callable | None = None
    loss_options: Callable[[Any], dict] = lambda train_cfg: {}
    """``TrainConfig -> dict`` of extra keyword arguments of `loss` (algorithm options)."""

    @property
    def learns(self) -> bool:
        """True when the algorithm has a loss to descend."""
        return self.loss is not None


def action_log_probs(actor, exp, spec: NetSpec, shared: bool = False):
    """Differentiable ``log pi(a_{n,k} | s_{n,k})`` [E, N, K] and logits [E, N, K, L],
    recomputed from the recorded states, masks and actions of an `Experience` (under the
    policy's support `policy_mask`, as in the rollout)."""
    logits = actor_logits(actor, exp.obs, spec, shared)
    logp_all = masked_log_softmax(logits, policy_mask(exp.mask, exp.location, spec.exclude_stay))
    logp = jnp.take_along_axis(logp_all, exp.action[..., None], axis=-1)[..., 0]
    return jnp.where(exp.valid, logp, 0.0), logits


def mean_entropy(logits, exp, spec: NetSpec) -> jax.Array:
    """Mean policy entropy (nats) over the valid decisions of an `Experience` -> []."""
    ent = masked_entropy(logits, policy_mask(exp.mask, exp.location, spec.exclude_stay))
    n = jnp.maximum(jnp.sum(exp.valid), 1)
    return jnp.sum(jnp.where(exp.valid, ent, 0.0)) / n


def loss_with_aux(critic_loss, actor_loss, entropy, values, entropy_coef=0.0, team_v0=None):
    """The total loss ``critic + actor - c H`` and the aux dict every learner reports.

    critic_loss, actor_loss, entropy []; values [E, N, K] per-drone values;
    team_v0 [E] the team value V(S_0) when it is not ``sum_n V_n(s_{n,0})`` (QMIX's mixer).
    """
    if team_v0 is None:
        team_v0 = jnp.sum(values[:, :, 0], axis=-1)
    aux = {
        "critic_loss": critic_loss,
        "actor_loss": actor_loss,
        "entropy": entropy,
        "v0": jnp.mean(team_v0),
        "v0_parts": jnp.mean(values[:, :, 0], axis=0),
    }
    return critic_loss + actor_loss - entropy_coef * entropy, aux
