"""TD errors, advantages, the QMIX mixer and the losses of every learner, once.

Conventions (docs/learning.md): an experience holds E episodes of N drones over K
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
    "gae",
    "lambda_return_loss",
    "mixer_weights",
    "next_values",
    "policy_gradient_loss",
    "qmix_mix",
    "squared_loss",
    "td_error",
    "window_return",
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


def mixer_weights(mixer: dict, state: jax.Array, n_drones: int, embed: int):
    """Hypernetwork outputs for global states ``state [..., S]``:
    (w1 [..., N, M], b1 [..., M], w2 [..., M], b2 [...]) for `qmix_mix`.

    `mixer` holds four MLPs (`uavmeta.algos.networks.init_mlp`): ``w1`` (S -> N*M),
    ``b1`` (S -> M), ``w2`` (S -> M) single linear layers and ``b2`` (S -> H -> 1) with
    a ReLU hidden layer, as in Rashid et al. (2018), whatever ``network.activation`` is.
    """
    lead = state.shape[:-1]
    w1 = mlp_apply(mixer["w1"], state).reshape(*lead, n_drones, embed)
    b1 = mlp_apply(mixer["b1"], state)
    w2 = mlp_apply(mixer["w2"], state)
    b2 = mlp_apply(mixer["b2"], state, "relu")[..., 0]
    return w1, b1, w2, b2


def window_return(
    mu: jax.Array, arrival: jax.Array, departure: jax.Array, valid: jax.Array
) -> jax.Array:
    """Wall-time credit ``R_{n,k}``: the team service that lands while decision k of
    drone n is in force.

    Drone n's decisions at ``departure[n, k]`` cut wall time into windows
    ``W_{n,k} = (t_dep(n,k), t_dep(n,k+1)]``, the first closed at 0 and the last (its
    last valid decision) open-ended. ``R_{n,k}`` sums ``mu[m, j]`` over every drone m
    and flight j whose ``arrival[m, j]`` lies in ``W_{n,k}``; invalid decisions get 0.
    So ``sum_k R_{n,k} = G`` for every drone n.

    mu, arrival (seconds), departure (seconds), valid [..., N, K] -> [..., N, K].
    Flights never flown must have ``mu = 0`` (their arrival time does not matter).
    """
    n, k = mu.shape[-2:]
    first = jnp.arange(k) == 0
    lo = jnp.where(first, -jnp.inf, departure)  # the first window is closed at 0
    later_valid = jnp.concatenate([valid[..., 1:], jnp.zeros_like(valid[..., :1])], axis=-1)
    later_dep = jnp.concatenate([departure[..., 1:], jnp.zeros_like(departure[..., :1])], axis=-1)
    hi = jnp.where(later_valid, later_dep, jnp.inf)  # open-ended after the last decision
    lead = mu.shape[:-2]
    arr = arrival.reshape(*lead, 1, 1, n * k)  # every flight of every drone
    gain = mu.reshape(*lead, 1, 1, n * k)
    inside = (arr > lo[..., None]) & (arr <= hi[..., None])  # [..., N, K, N*K]
    return jnp.where(valid, jnp.sum(jnp.where(inside, gain, 0.0), axis=-1), 0.0)


def gae(reward: jax.Array, values: jax.Array, gamma, lam) -> jax.Array:
    """Generalised advantage estimate over a drone's own decisions.

    ``A_k = sum_{l >= 0} (gamma lam)^l d_{k+l}`` with the TD errors
    ``d_k = reward_k + gamma V(s_{k+1}) - V(s_k)`` (`td_error`: the value after the
    last step is 0, and values must be 0 after the drone's last decision). ``lam = 0``
    is the one-step TD error, ``lam = 1`` the Monte Carlo return minus ``V(s_k)``.
    reward, values [..., K] -> [..., K]; gamma, lam Python floats in [0, 1].
    """
    delta = td_error(reward, values, gamma)
    k = delta.shape[-1]
    lag = jnp.arange(k)[None, :] - jnp.arange(k)[:, None]  # [k, j] = j - k
    weight = jnp.where(lag >= 0, jnp.power(gamma * lam, jnp.maximum(lag, 0)), 0.0)
    return jnp.einsum("...j,kj->...k", delta, weight.astype(delta.dtype))


def lambda_return_loss(advantage: jax.Array, values: jax.Array, valid: jax.Array) -> jax.Array:
    """Critic loss regressing the lambda-return ``A + V`` held constant:
    ``mean_E sum_{n,k} (stop_grad(A + V) - V)^2`` over valid decisions.
    advantage, values, valid [E, N, K] -> []."""
    target = jax.lax.stop_gradient(advantage + values)
    return squared_loss(jnp.where(valid, target - values, 0.0))
