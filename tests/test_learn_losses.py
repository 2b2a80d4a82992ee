"""VD-RL, IAC and QMIX losses: hand-worked cases, the mixer, gradients vs finite differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavmeta.algos import iac, qmix, vdrl
from uavmeta.algos.losses import (
    next_values,
    policy_gradient_loss,
    qmix_mix,
    squared_loss,
    td_error,
    team_return_after,
)
from uavmeta.algos.networks import net_spec, policy_mask
from uavmeta.algos.rollout import collect
from uavmeta.algos.train import ALGORITHMS, seed_env
from uavmeta.config import load_config

TINY = [
    "world.n_drones=2",
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "world.area_radius=3000.0",
    "network.actor_hidden=[8]",
    "network.critic_hidden=[8]",
    "network.mixer_embed=4",
    "network.mixer_hyper_hidden=8",
]


def test_vdrl_two_drones_two_steps_by_hand():
    # N = 2 drones, K = 2 steps, gamma = 0.5, one episode.
    # Values (already 0 after home; drone 1 is home after its first decision):
    #   V_0 = [1.0, 0.5], V_1 = [2.0, 0.0];  team rewards r = [0.3, 0.1].
    # Team:  sum_n V = [3.0, 0.5], next = [0.5, 0.0]
    #   A_0 = 2*0.3 + 0.5*0.5 - 3.0 = -2.15
    #   A_1 = 2*0.1 + 0.5*0.0 - 0.5 = -0.30
    #   critic loss = 2.15^2 + 0.3^2 = 4.6225 + 0.09 = 4.7125
    # Individual A~_{n,k} = r_k + gamma V_n(s_{n,k+1}) - V_n(s_{n,k}):
    #   drone 0: 0.3 + 0.25 - 1.0 = -0.45,  0.1 + 0 - 0.5 = -0.40
    #   drone 1: 0.3 + 0    - 2.0 = -1.70,  0.1 + 0 - 0   =  0.10 (invalid step)
    #   column sums -2.15 and -0.30 equal A (value decomposition).
    # Actor loss with log pi = [[-1, -2], [-0.5, -3]], valid [[1, 1], [1, 0]]:
    #   -[(-0.45)(-1) + (-0.40)(-2) + (-1.70)(-0.5)] = -(0.45 + 0.80 + 0.85) = -2.10
    v = jnp.array([[[1.0, 0.5], [2.0, 0.0]]])
    r = jnp.array([[0.3, 0.1]])
    team, indiv = vdrl.vdrl_terms(v, r, 0.5)
    np.testing.assert_allclose(team, [[-2.15, -0.30]], atol=1e-6)
    np.testing.assert_allclose(indiv, [[[-0.45, -0.40], [-1.70, 0.10]]], atol=1e-6)
    np.testing.assert_allclose(jnp.sum(indiv, axis=1), team, atol=1e-6)
    assert float(squared_loss(team)) == pytest.approx(4.7125, abs=1e-5)
    logp = jnp.array([[[-1.0, -2.0], [-0.5, -3.0]]])
    valid = jnp.array([[[True, True], [True, False]]])
    assert float(policy_gradient_loss(indiv, logp, valid)) == pytest.approx(-2.10, abs=1e-5)


def test_td_error_and_next_values_edges():
    v = jnp.array([[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(next_values(v), [[2.0, 3.0, 0.0]])
    np.testing.assert_allclose(td_error(jnp.array([[1.0, 1.0, 1.0]]), v, 1.0), [[2.0, 2.0, -2.0]])
    # losses average over episodes: two copies give the same loss as one
    d = jnp.array([[1.0, -2.0]])
    assert float(squared_loss(jnp.concatenate([d, d]))) == pytest.approx(5.0)


def test_policy_gradient_loss_does_not_reach_advantage():
    adv = jnp.array([[[2.0]]])
    g = jax.grad(lambda a: policy_gradient_loss(a, jnp.array([[[-1.0]]]), jnp.array([[[True]]])))(
        adv
    )
    assert float(g[0, 0, 0]) == 0.0


def test_qmix_mixer_unit_weights_is_the_sum():
    vals = jnp.array([0.2, 1.5, 0.0, 3.0])
    n = vals.shape[0]
    out = qmix_mix(vals, jnp.eye(n), jnp.zeros(n), jnp.ones(n), jnp.zeros(()))
    assert float(out) == pytest.approx(float(jnp.sum(vals)), rel=1e-6)
    # one mixing unit with weight 1: elu(sum) = sum for a non-negative sum
    out1 = qmix_mix(vals, jnp.ones((n, 1)), jnp.zeros(1), jnp.ones(1), jnp.zeros(()))
    assert float(out1) == pytest.approx(float(jnp.sum(vals)), rel=1e-6)


def test_qmix_mixer_is_monotonic_for_any_hypernetwork_output():
    key = jax.random.key(0)
    for i in range(20):
        k = jax.random.split(jax.random.fold_in(key, i), 6)
        n, m = 5, 7
        vals = 3 * jax.random.normal(k[0], (n,))
        w1, b1 = jax.random.normal(k[1], (n, m)), jax.random.normal(k[2], (m,))
        w2, b2 = jax.random.normal(k[3], (m,)), jax.random.normal(k[4], ())
        grad = jax.grad(qmix_mix)(vals, w1, b1, w2, b2)
        assert bool(jnp.all(grad >= 0)), grad
        bump = vals + jnp.abs(jax.random.normal(k[5], (n,)))
        assert float(qmix_mix(bump, w1, b1, w2, b2)) >= float(qmix_mix(vals, w1, b1, w2, b2))


def test_qmix_mixer_network_is_monotonic_in_drone_values():
    cfg = load_config("paper", TINY)
    spec = net_spec(cfg)
    params = qmix.init_params(jax.random.key(1), spec)
    exp = _experience(cfg, "qmix", params, 2)

    def total(scale):
        crit = params["critic"]
        agents = jax.tree.map(lambda x: x, crit["agents"])
        agents[-1] = {**agents[-1], "b": agents[-1]["b"] + scale}
        return jnp.sum(qmix.mixed_values({**crit, "agents": agents}, exp.obs, exp.valid, spec)[0])

    assert float(jax.grad(total)(0.0)) >= 0.0


def _experience(cfg, algo, params, episodes):
    spec = net_spec(cfg)
    a = ALGORITHMS[algo]
    _, _, env = seed_env(jax.random.key(3), cfg)
    exp, _ = collect(
        a.policy(spec), a.policy_params(params, env), env, jax.random.key(4), episodes, spec
    )
    return exp


def _fd_check(loss_of, params, key, n_dirs=3, eps=1e-5):
    """Directional derivatives of `loss_of` (float64) against autodiff."""
    g = jax.grad(loss_of)(params)
    leaves, tdef = jax.tree.flatten(params)
    for i in range(n_dirs):
        ks = jax.random.split(jax.random.fold_in(key, i), len(leaves))
        d = jax.tree.unflatten(
            tdef, [jax.random.normal(k, x.shape, x.dtype) for k, x in zip(ks, leaves, strict=True)]
        )
        plus = jax.tree.map(lambda p, u: p + eps * u, params, d)
        minus = jax.tree.map(lambda p, u: p - eps * u, params, d)
        fd = (loss_of(plus) - loss_of(minus)) / (2 * eps)
        ad = sum(
            jnp.vdot(a, b) for a, b in zip(jax.tree.leaves(g), jax.tree.leaves(d), strict=True)
        )
        assert float(fd) == pytest.approx(float(ad), rel=1e-6, abs=1e-9)


@pytest.mark.parametrize(
    "algo,mod",
    [
        ("vdrl", vdrl),
        pytest.param("iac", iac, marks=pytest.mark.slow),
        pytest.param("qmix", qmix, marks=pytest.mark.slow),
    ],
)
def test_gradients_match_finite_differences(algo, mod):
    with jax.enable_x64(True):
        cfg = load_config("paper", TINY)
        spec = net_spec(cfg)
        params = jax.tree.map(
            lambda x: x.astype(jnp.float64), mod.init_params(jax.random.key(5), spec)
        )
        params["actor"] = jax.tree.map(lambda x: 3.0 * x, params["actor"])
        exp = _experience(cfg, algo, jax.tree.map(lambda x: x.astype(jnp.float32), params), 3)
        exp = jax.tree.map(lambda x: x.astype(jnp.float64) if x.dtype == jnp.float32 else x, exp)
        loss = mod.ALGO.loss
        assert float(jnp.sum(exp.utility)) >= 0.0

        def critic_part(c):
            return loss({**params, "critic": c}, exp, spec, 0.9)[1]["critic_loss"]

        def actor_part(a):
            return loss({**params, "actor": a}, exp, spec, 0.9)[1]["actor_loss"]

        _fd_check(critic_part, params["critic"], jax.random.key(6))
        _fd_check(actor_part, params["actor"], jax.random.key(7))
        # the one gradient of the total loss splits into exactly these two parts
        g = jax.grad(lambda p: loss(p, exp, spec, 0.9)[0])(params)
        gc = jax.grad(critic_part)(params["critic"])
        ga = jax.grad(actor_part)(params["actor"])
        for a, b in zip(jax.tree.leaves(g["critic"]), jax.tree.leaves(gc), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-10)
        for a, b in zip(jax.tree.leaves(g["actor"]), jax.tree.leaves(ga), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-10)


def test_recomputed_log_probs_match_the_rollout():
    from uavmeta.algos.base import action_log_probs

    cfg = load_config("paper")
    spec = net_spec(cfg)
    for algo, mod in (("vdrl", vdrl), ("iac", iac)):
        params = mod.init_params(jax.random.key(8), spec)
        params["actor"] = jax.tree.map(lambda x: 20.0 * x, params["actor"])
        exp = _experience(cfg, algo, params, 4)
        logp, _ = action_log_probs(params["actor"], exp, spec, shared=(algo == "iac"))
        assert float(jnp.mean(jnp.abs(exp.logp))) > 0.1  # a non-trivial policy
        np.testing.assert_allclose(jnp.where(exp.valid, logp, 0.0), exp.logp, atol=1e-5)


def test_policy_never_stays_put_when_excluded():
    cfg = load_config("paper", ["network.exclude_stay=true"])
    spec = net_spec(cfg)
    params = vdrl.init_params(jax.random.key(9), spec)
    exp = _experience(cfg, "vdrl", params, 16)
    stay = (exp.action == exp.location) & (exp.location < spec.n_locations - 1) & exp.valid
    assert not bool(jnp.any(stay))
    mask = jnp.array([True, True, False, True])
    np.testing.assert_array_equal(policy_mask(mask, jnp.array(1)), [True, False, False, True])
    np.testing.assert_array_equal(policy_mask(mask, jnp.array(3)), mask)  # home stays


def test_vdrl_options_individual_td_and_learned_home_value():
    """The two VD-RL options (docs/learning.md) change exactly the terms they name."""
    cfg = load_config("paper", ["network.step_feature=true"])
    spec = net_spec(cfg)
    params = vdrl.init_params(jax.random.key(3), spec)
    exp = _experience(cfg, "vdrl", params, 4)
    base, aux0 = vdrl.vdrl_loss(params, exp, spec, 0.9)
    v = vdrl.drone_values(params["critic"], exp.obs, exp.valid, spec)
    team, indiv = vdrl.vdrl_terms(v, exp.reward, 0.9)
    with_w, aux1 = vdrl.vdrl_loss(params, exp, spec, 0.9, individual_weight=2.0)
    # the individual TD term adds w * mean_E sum_{n,k} A~^2 to the critic loss only
    expected = float(jnp.mean(jnp.sum(indiv**2, axis=(1, 2))))
    np.testing.assert_allclose(
        float(aux1["critic_loss"] - aux0["critic_loss"]), 2.0 * expected, rtol=1e-5
    )
    np.testing.assert_allclose(float(aux1["actor_loss"]), float(aux0["actor_loss"]), rtol=1e-6)
    # learned home value: valid steps keep their values, home steps get the critic's
    # value of the home state instead of 0
    v_home = vdrl.drone_values(params["critic"], exp.obs, exp.valid, spec, "learned")
    np.testing.assert_allclose(jnp.where(exp.valid, v_home, 0.0), v, rtol=1e-6)
    assert bool(jnp.any(~exp.valid)) and bool(jnp.all(jnp.where(exp.valid, True, v_home != 0)))
    with pytest.raises(ValueError, match="home_value"):
        vdrl.drone_values(params["critic"], exp.obs, exp.valid, spec, "maybe")


def test_team_return_after_by_hand():
    # Two drones, two steps (times in s). Drone 0 decides at 0, lands at 10 earning 0.2,
    # decides again at 15 and lands home at 30 (0). Drone 1 decides at 0, lands at 20
    # earning 0.3, decides at 20 and lands home at 40 (0).
    #   R[0,0] = own 0.2 + 0 + drone 1's arrivals after 0 s (0.3 at 20 s)        = 0.5
    #   R[0,1] = own 0 + drone 1's arrivals after 15 s (0.3 at 20 s)             = 0.3
    #   R[1,0] = own 0.3 + 0 + drone 0's arrivals after 0 s (0.2 at 10 s)        = 0.5
    #   R[1,1] = own 0 + drone 0's arrivals after 20 s (0 at 30 s)               = 0.0
    mu = jnp.array([[0.2, 0.0], [0.3, 0.0]])
    departure = jnp.array([[0.0, 15.0], [0.0, 20.0]])
    arrival = jnp.array([[10.0, 30.0], [20.0, 40.0]])
    np.testing.assert_allclose(
        team_return_after(mu, departure, arrival), [[0.5, 0.3], [0.5, 0.0]], atol=1e-7
    )
    # a leading episode axis is carried through
    batched = team_return_after(mu[None], departure[None], arrival[None])
    assert batched.shape == (1, 2, 2)


def test_vdrl_time_credit_regresses_critics_on_the_return():
    cfg = load_config("paper")
    spec = net_spec(cfg)
    params = vdrl.init_params(jax.random.key(5), spec)
    exp = _experience(cfg, "vdrl", params, 4)
    _, aux = vdrl.vdrl_loss(params, exp, spec, 0.9, team_credit="time")
    v = vdrl.drone_values(params["critic"], exp.obs, exp.valid, spec)
    ret = team_return_after(exp.mu, exp.departure, exp.arrival)
    # the first decision of every drone is credited with all of G (everything is after t=0)
    np.testing.assert_allclose(
        ret[:, :, 0], jnp.broadcast_to(exp.utility[:, None], (4, 5)), atol=1e-5
    )
    delta = jnp.where(exp.valid, ret - v, 0.0)
    np.testing.assert_allclose(
        float(aux["critic_loss"]), float(jnp.mean(jnp.sum(delta**2, axis=(1, 2)))), rtol=1e-5
    )
    with pytest.raises(ValueError, match="team_credit"):
        vdrl.vdrl_loss(params, exp, spec, 0.9, team_credit="blame")
