"""Policies that need nothing but the env: open-loop plans, random feasible, sampling.

Each follows `uavmeta.env.core.Policy`:
``policy(params, view, mask [L] bool, u []) -> (action [] int32, logp [])``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from uavmeta.env.core import DroneView

__all__ = [
    "masked_categorical",
    "masked_log_softmax",
    "plan_policy",
    "random_feasible_policy",
]

_MASKED_LOGIT = -1e9  # finite, so masked entries carry no inf/NaN into gradients


def masked_log_softmax(logits: jax.Array, mask: jax.Array) -> jax.Array:
    """Log-probabilities [..., L] of the softmax over allowed entries (masked ones ~ -1e9)."""
    return jax.nn.log_softmax(jnp.where(mask, logits, _MASKED_LOGIT), axis=-1)


def masked_categorical(logits: jax.Array, mask: jax.Array, u: jax.Array):
    """Sample from the masked softmax by inverse CDF with one uniform ``u`` in [0, 1).

    logits [L], mask [L] bool (at least one True), u [] -> (action [] int32, logp []).
    One uniform per decision is far cheaper than Gumbel noise over L logits.
    """
    logp_all = masked_log_softmax(logits, mask)
    probs = jnp.where(mask, jnp.exp(logp_all), 0.0)
    cdf = jnp.cumsum(probs)
    # First index whose cdf exceeds u * total; a masked entry repeats its predecessor's
    # cdf, so it can never be that first index.
    action = jnp.sum(cdf <= u * cdf[-1]).astype(jnp.int32)
    last_allowed = (mask.shape[-1] - 1 - jnp.argmax(mask[::-1])).astype(jnp.int32)
    action = jnp.minimum(action, last_allowed)
    return action, logp_all[action]


def random_feasible_policy(params, view: DroneView, mask: jax.Array, u: jax.Array):
    """Uniform over the allowed clusters; home only when no cluster is allowed.

    `params` is unused (pass None). logp is the log-probability of the choice.
    """
    del params, view
    clusters = mask[:-1]
    any_cluster = jnp.any(clusters)
    feasible = jnp.where(any_cluster, jnp.concatenate([clusters, jnp.zeros(1, bool)]), mask)
    return masked_categorical(jnp.zeros(mask.shape, u.dtype), feasible, u)


def plan_policy(plans: jax.Array, view: DroneView, mask: jax.Array, u: jax.Array):
    """Execute open-loop plans: drone n's k-th flight goes to ``plans[n, k]``.

    plans [N, P] int32, padded with -1 (or C) past each drone's last cluster. A planned
    cluster that is masked (or out of range, or past the plan) sends the drone home.
    logp is 0 (deterministic).
    """
    del u
    n_loc = mask.shape[-1]
    width = plans.shape[1]
    k = view.flights
    planned = jnp.where(k < width, plans[view.drone, jnp.minimum(k, width - 1)], n_loc - 1)
    in_range = (planned >= 0) & (planned < n_loc)
    target = jnp.clip(planned, 0, n_loc - 1)
    action = jnp.where(in_range & mask[target], target, n_loc - 1).astype(jnp.int32)
    return action, jnp.zeros((), jnp.float32)
