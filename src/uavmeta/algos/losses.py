"""TD errors, advantages, the QMIX mixer and the losses of every learner, once.

Conventions (SPEC section 5): an experience holds E episodes of N drones over K
decision steps; index k of a drone is its (k+1)-th decision, whose reward is earned on
arriving from the flight it chose. Values are already multiplied by the validity flag
(0 once a drone is home), and the value after the last step is 0, so
``V(s_{n,k+1})`` is the value array shifted by one step with a 0 appended.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from uavmeta.algos.networks import mlp_apply

__all__ = [
    "mixer_weights",
    "next_values",
    "policy_gradient_loss",
    "qmix_mix",
    "squared_loss",
    "td_error",
    "team_return_after",
]


def next_values(values: jax.Array) -> jax.Array:
    """``V(s_{k+1})``: values [..., K] shifted left along the last axis, 0 after step K-1."""
    return jnp.concatenate([values[..., 1:], jnp.zeros_like(values[..., :1])], axis=-1)


def td_error(reward: jax.Array, values: jax.Array, gamma) -> jax.Array:
    """``delta_k = reward_k + gamma V(s_{k+1}) - V(s_k)``; reward, values [..., K] -> [..., K].

    VD-RL's team advantage is ``td_error(N r, sum_n V_n)``, its individual advantage
    ``td_error(r, V_n)``, IAC's TD error ``td_error(mu_n, V_n)``, QMIX's
    ``td_error(N r, Mix(V; S))``.
    """
    return reward + gamma * next_values(values) - values


def squared_loss(delta: jax.Array) -> jax.Array:
    """Critic loss: ``sum over steps (and agents) of delta^2``, averaged over the leading
    episode axis. delta [E, ...] -> []."""
    return jnp.mean(jnp.sum(jnp.reshape(delta**2, (delta.shape[0], -1)), axis=-1))


def policy_gradient_loss(advantage: jax.Array, logp: jax.Array, valid: jax.Array) -> jax.Array:
    """Actor loss ``-sum_{n,k} stop_grad(A_{n,k}) log pi(a_{n,k}|s_{n,k})`` over valid
    decisions, averaged over episodes. advantage, logp, valid [E, N, K] -> []."""
    adv = jax.lax.stop_gradient(advantage)
    terms = jnp.where(valid, adv * logp, 0.0)
    return -jnp.mean(jnp.sum(terms, axis=(-2, -1)))


def qmix_mix(
    values: jax.Array, w1: jax.Array, b1: jax.Array, w2: jax.Array, b2: jax.Array
) -> jax.Array:
    """Monotonic QMIX mixing of per-drone values.

    ``Mix = |w2| . elu(V |w1| + b1) + b2``: values [..., N], w1 [..., N, M], b1 [..., M],
    w2 [..., M], b2 [...] -> [...]. Absolute values make every weight non-negative, so
    ``dMix/dV_n >= 0`` whatever the hypernetworks output. With M = N, w1 = I, b1 = 0,
    w2 = 1, b2 = 0 and non-negative values it is the sum of VD-RL.
    """
    hidden = jax.nn.elu(jnp.einsum("...n,...nm->...m", values, jnp.abs(w1)) + b1)
    return jnp.einsum("...m,...m->...", hidden, jnp.abs(w2)) + b2


def mixer_weights(mixer: dict, state: jax.Array, n_drones: int, embed: int, activation="tanh"):
    """Hypernetwork outputs for global states ``state [..., S]``:
    (w1 [..., N, M], b1 [..., M], w2 [..., M], b2 [...]) for `qmix_mix`.

    `mixer` holds four MLPs (`uavmeta.algos.networks.init_mlp`): ``w1`` (S -> N*M),
    ``b1`` (S -> M), ``w2`` (S -> M) single layers and ``b2`` (S -> H -> 1).
    """
    lead = state.shape[:-1]
    w1 = mlp_apply(mixer["w1"], state, activation).reshape(*lead, n_drones, embed)
    b1 = mlp_apply(mixer["b1"], state, activation)
    w2 = mlp_apply(mixer["w2"], state, activation)
    b2 = mlp_apply(mixer["b2"], state, "relu")[..., 0]
    return w1, b1, w2, b2


def team_return_after(mu: jax.Array, departure: jax.Array, arrival: jax.Array) -> jax.Array:
    """The team reward earned after each decision, in wall time.

    For decision j of drone n, made at ``departure[n, j]``: the drone's own rewards of
    flights j, j+1, ... plus every other drone's reward ``mu[n', j']`` whose flight
    arrives strictly after that time. mu, departure, arrival [..., N, K] (seconds;
    rewards of unflown steps are 0) -> [..., N, K]. Undiscounted: G is a plain sum.
    """
    n, k = mu.shape[-2:]
    later = arrival[..., None, None, :, :] > departure[..., :, :, None, None]
    same_drone = jnp.eye(n, dtype=bool)[:, None, :, None]
    own_later = jnp.arange(k)[:, None] <= jnp.arange(k)[None, :]  # [j, j']
    counted = jnp.where(same_drone, own_later[None, :, None, :], later)
    return jnp.sum(counted * mu[..., None, None, :, :], axis=(-2, -1))
