"""The losses and estimators of the PPO learners (IPPO, MAPPO), once, each tested alone.

Shapes: a batch of decisions is any array shape ``[...]``; ``weight [...]`` (float or
bool) says which entries count: 1 for a valid decision inside the current minibatch, 0
for a drone that is home, a padding slot, or a decision of another minibatch. Every loss
is a weighted mean over the entries with weight > 0, so a minibatch's loss does not
depend on how much padding it carries.

The reward a decision is credited with is the team service that lands in wall time
while the decision is in force (`window_team_reward`, the credit of the default VD-RL,
docs/model.md section 5.3); the advantage is GAE(gamma, lambda) over each drone's own
decisions (`gae_advantages`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from uavmeta.algos.networks import masked_entropy

__all__ = [
    "clipped_surrogate_loss",
    "gae_advantages",
    "masked_mean",
    "mean_policy_entropy",
    "normalise_advantages",
    "value_loss",
    "window_team_reward",
]


def masked_mean(x: jax.Array, weight: jax.Array) -> jax.Array:
    """``sum(weight x) / max(sum(weight), 1e-8)``: x, weight [...] -> []; 0 when no
    entry has weight."""
    w = jnp.asarray(weight, x.dtype)
    return jnp.sum(w * x) / jnp.maximum(jnp.sum(w), 1e-8)


def window_team_reward(
    mu: jax.Array, departure: jax.Array, arrival: jax.Array, valid: jax.Array
) -> jax.Array:
    """``R_{n,k}``: the team service landing in drone n's window of decision k.

    Drone n's decisions cut wall time into windows ``W_{n,k} = (t_dep(n,k),
    t_dep(n,k+1)]``, the first closed at 0 and the last (the decision after which the
    drone makes no other) open-ended. ``R_{n,k}`` is the sum of ``mu[m, j]`` over every
    drone m (n included) and flight j whose arrival time lies in ``W_{n,k}``. A drone's
    windows partition time, so ``sum_k R_{n,k} = G`` for every drone.

    mu [..., N, K] (service of flight j; 0 for flights home and unflown steps),
    departure, arrival [..., N, K] seconds, valid [..., N, K] bool (decision made;
    valid decisions of a drone are a prefix of its K steps) -> [..., N, K], 0 where
    invalid. Undiscounted in wall time; the discount is applied per decision by GAE.
    """
    k = mu.shape[-1]
    lower = jnp.where(jnp.arange(k) == 0, -jnp.inf, departure)
    next_valid = jnp.concatenate([valid[..., 1:], jnp.zeros_like(valid[..., :1])], axis=-1)
    next_dep = jnp.concatenate([departure[..., 1:], jnp.zeros_like(departure[..., :1])], axis=-1)
    upper = jnp.where(next_valid, next_dep, jnp.inf)
    t = arrival[..., None, None, :, :]  # [..., 1, 1, N', K'] every flight
    inside = (t > lower[..., :, :, None, None]) & (t <= upper[..., :, :, None, None])
    total = jnp.sum(jnp.where(inside, mu[..., None, None, :, :], 0.0), axis=(-2, -1))
    return jnp.where(valid, total, 0.0)


def gae_advantages(delta: jax.Array, gamma, lam) -> jax.Array:
    """GAE: ``A_k = sum_{l >= 0} (gamma lam)^l delta_{k+l}`` along the last axis.

    delta [..., K] TD errors of one drone's successive decisions (0 after its last
    decision, so nothing leaks from padding) -> [..., K]. ``lam = 0`` gives the TD
    errors, ``lam = 1`` (with gamma = 1 and values 0 after the last decision) the Monte
    Carlo return minus the value.
    """
    decay = jnp.asarray(gamma * lam, delta.dtype)

    def back(carry, d):
        a = d + decay * carry
        return a, a

    xs = jnp.moveaxis(delta, -1, 0)
    _, adv = jax.lax.scan(back, jnp.zeros_like(xs[0]), xs, reverse=True)
    return jnp.moveaxis(adv, 0, -1)


def normalise_advantages(advantage: jax.Array, weight: jax.Array, eps: float = 1e-8):
    """``(A - mean) / (std + eps)`` with the weighted mean and (population) standard
    deviation over the entries of weight > 0: advantage, weight [...] -> [...], 0 where
    the weight is 0. A batch with one weighted entry normalises it to 0."""
    mean = masked_mean(advantage, weight)
    var = masked_mean((advantage - mean) ** 2, weight)
    out = (advantage - mean) / (jnp.sqrt(var) + eps)
    return jnp.where(jnp.asarray(weight) > 0, out, 0.0)


def clipped_surrogate_loss(
    logp: jax.Array, logp_old: jax.Array, advantage: jax.Array, weight: jax.Array, clip
) -> jax.Array:
    """PPO's clipped surrogate, to be descended: ``-mean_w min(rho A, clip(rho, 1 - eps,
    1 + eps) A)`` with ``rho = exp(logp - logp_old)``.

    logp [...] differentiable log pi_theta(a|s); logp_old [...] of the behaviour policy
    and advantage [...] are held constant; weight [...]; clip = eps > 0 -> []. Where the
    clipped term is the smaller one (rho above 1 + eps with A > 0, below 1 - eps with
    A < 0) the gradient is zero.
    """
    adv = jax.lax.stop_gradient(advantage)
    ratio = jnp.exp(logp - jax.lax.stop_gradient(logp_old))
    clipped = jnp.clip(ratio, 1.0 - clip, 1.0 + clip)
    objective = jnp.minimum(ratio * adv, clipped * adv)
    return -masked_mean(objective, weight)


def value_loss(
    values: jax.Array,
    values_old: jax.Array,
    returns: jax.Array,
    weight: jax.Array,
    value_clip: float | None = None,
) -> jax.Array:
    """Critic loss ``mean_w (V - R)^2`` with optional PPO-style clipping.

    values [...] differentiable V_theta(s); values_old [...] the values at collection
    time and returns [...] the targets (lambda-returns), both held constant; weight
    [...]. With `value_clip` = c the loss is ``mean_w max((V - R)^2, (V_c - R)^2)`` with
    ``V_c = V_old + clip(V - V_old, -c, c)``, whose gradient is zero where the clipped
    term is the larger. -> [].
    """
    ret = jax.lax.stop_gradient(returns)
    err = (values - ret) ** 2
    if value_clip is not None:
        old = jax.lax.stop_gradient(values_old)
        v_clip = old + jnp.clip(values - old, -value_clip, value_clip)
        err = jnp.maximum(err, (v_clip - ret) ** 2)
    return masked_mean(err, weight)


def mean_policy_entropy(logits: jax.Array, support: jax.Array, weight: jax.Array) -> jax.Array:
    """Weighted mean entropy (nats) of the masked softmax policies: logits [..., L],
    support [..., L] bool (the allowed actions), weight [...] -> []. The entropy bonus
    subtracts ``entropy_coef`` times this from the actor loss."""
    return masked_mean(masked_entropy(logits, support), weight)
