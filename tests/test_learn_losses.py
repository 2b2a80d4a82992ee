"""Losses and advantages of every learner: hand-worked cases, the wall-time credit, GAE,
the mixer, gradients vs finite differences, and averaging over episodes."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _instances import experience, seed_env
from uavmeta.algos import iac, qmix, vdrl
from uavmeta.algos.losses import (
    gae,
    lambda_return_loss,
    next_values,
    policy_gradient_loss,
    qmix_mix,
    squared_loss,
    td_error,
    window_return,
)
from uavmeta.algos.networks import net_spec, policy_mask
from uavmeta.algos.train import configured_algorithm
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

# Every learner variant the config can select, as overrides of `paper`.
VARIANTS = {
    "vdrl": ["algo.name=vdrl"],
    "vdrl_step": ["algo.name=vdrl", "algo.credit=step"],
    "vdrl_step_team_share": [
        "algo.name=vdrl",
        "algo.credit=step",
        "algo.actor_advantage=team_share",
    ],
    "iac": ["algo.name=iac"],
    "iac_separate_gae": ["algo.name=iac", "algo.shared_network=false", "algo.estimator=gae"],
    "qmix": ["algo.name=qmix"],
}


# ----------------------------------------------------------------- the building blocks


def test_step_credit_two_drones_two_steps_by_hand():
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
    team, indiv = vdrl.step_credit_terms(v, r, 0.5)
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


def test_window_return_by_hand():
    # Two drones, K = 3 (times in s).
    #   Drone 0 decides at 0, lands at 10 (mu 0.2); decides at 15, lands at 30 (0.1);
    #     decides at 30 to fly home, lands at 50 (0).
    #   Drone 1 decides at 0, lands at 15 (0.3); decides at 20 to fly home, lands at 40
    #     (0); its third decision is never made (invalid, arrival 0, mu 0).
    # Windows of drone 0: [0, 15], (15, 30], (30, inf)
    #   R[0,0] = 0.2 (own, 10 s) + 0.3 (drone 1 at 15 s: the window is closed on the
    #            right, so an arrival at the very time of the next decision counts) = 0.5
    #   R[0,1] = 0.1 (own, 30 s)                                                  = 0.1
    #   R[0,2] = the flights home at 50 s and 40 s earn 0                         = 0.0
    # Windows of drone 1: [0, 20], (20, inf)
    #   R[1,0] = 0.2 (drone 0 at 10 s) + 0.3 (own, 15 s)                          = 0.5
    #   R[1,1] = 0.1 (drone 0 at 30 s)                                            = 0.1
    #   R[1,2] = invalid decision                                                 = 0.0
    # Every row sums to G = 0.2 + 0.1 + 0.3 = 0.6.
    mu = jnp.array([[0.2, 0.1, 0.0], [0.3, 0.0, 0.0]])
    arrival = jnp.array([[10.0, 30.0, 50.0], [15.0, 40.0, 0.0]])
    departure = jnp.array([[0.0, 15.0, 30.0], [0.0, 20.0, 0.0]])
    valid = jnp.array([[True, True, True], [True, True, False]])
    r = window_return(mu, arrival, departure, valid)
    np.testing.assert_allclose(r, [[0.5, 0.1, 0.0], [0.5, 0.1, 0.0]], atol=1e-7)
    np.testing.assert_allclose(r.sum(-1), [0.6, 0.6], atol=1e-7)
    # a leading episode axis is carried through
    rb = window_return(mu[None], arrival[None], departure[None], valid[None])
    np.testing.assert_allclose(rb[0], r)
    # a drone that stays home (one decision at 0) is credited with all of G
    stay = window_return(
        mu.at[1].set(0.0),
        arrival.at[1].set(0.0),
        departure.at[1].set(0.0),
        valid.at[1].set(jnp.array([True, False, False])),
    )
    np.testing.assert_allclose(stay[1], [0.3, 0.0, 0.0], atol=1e-7)


def test_window_returns_sum_to_G_for_every_drone_of_real_episodes():
    exp = _shared_experience((), 16)
    r = window_return(exp.mu, exp.arrival, exp.departure, exp.valid)
    assert float(jnp.min(exp.utility)) > 0.0
    np.testing.assert_allclose(
        r.sum(-1), jnp.broadcast_to(exp.utility[:, None], (16, 5)), atol=1e-5
    )
    assert bool(jnp.all(jnp.where(exp.valid, True, r == 0.0)))


def test_gae_by_hand():
    # rewards [1, 0, 2], values [0.5, 1.0, 1.5] (value 0 after the last step), gamma 0.5.
    #   d_0 = 1 + 0.5*1.0 - 0.5 = 1.0,  d_1 = 0 + 0.5*1.5 - 1.0 = -0.25,  d_2 = 2 - 1.5 = 0.5
    # lam = 0.5 (gamma lam = 0.25):
    #   A_2 = 0.5,  A_1 = -0.25 + 0.25*0.5 = -0.125,  A_0 = 1.0 + 0.25*(-0.125) = 0.96875
    # lam = 0: A = d.  lam = 1: discounted returns [1.5, 1.0, 2.0] minus V = [1.0, 0.0, 0.5]
    r = jnp.array([1.0, 0.0, 2.0])
    v = jnp.array([0.5, 1.0, 1.5])
    np.testing.assert_allclose(gae(r, v, 0.5, 0.5), [0.96875, -0.125, 0.5], atol=1e-7)
    np.testing.assert_allclose(gae(r, v, 0.5, 0.0), [1.0, -0.25, 0.5], atol=1e-7)
    np.testing.assert_allclose(gae(r, v, 0.5, 1.0), [1.0, 0.0, 0.5], atol=1e-7)
    # leading axes, and trailing invalid steps (reward 0, value 0) contribute nothing
    r2 = jnp.stack([jnp.append(r, 0.0), jnp.array([1.0, 0.0, 0.0, 0.0])])
    v2 = jnp.stack([jnp.append(v, 0.0), jnp.array([0.25, 0.0, 0.0, 0.0])])
    out = gae(r2, v2, 0.5, 0.5)
    np.testing.assert_allclose(out[0], [0.96875, -0.125, 0.5, 0.0], atol=1e-7)
    np.testing.assert_allclose(out[1], [0.75, 0.0, 0.0, 0.0], atol=1e-7)


def test_lambda_return_loss_holds_the_target_constant():
    # A = [1, -0.25], V = [0.5, 1.0]: target = A + V = [1.5, 0.75],
    #   loss = 1.0^2 + 0.25^2 = 1.0625; d loss / d V = -2 (target - V) = -2 A = [-2, 0.5].
    a = jnp.array([[[1.0, -0.25]]])
    v = jnp.array([[[0.5, 1.0]]])
    valid = jnp.array([[[True, True]]])
    assert float(lambda_return_loss(a, v, valid)) == pytest.approx(1.0625)
    np.testing.assert_allclose(
        jax.grad(lambda x: lambda_return_loss(a, x, valid))(v), [[[-2.0, 0.5]]], atol=1e-7
    )
    # also when the advantage itself is computed from the values (as in every learner)
    r = jnp.array([[[1.0, 0.0, 2.0]]])
    v3 = jnp.array([[[0.5, 1.0, 1.5]]])
    ok = jnp.ones((1, 1, 3), bool)
    grad = jax.grad(lambda x: lambda_return_loss(gae(r, x, 0.5, 0.5), x, ok))(v3)
    np.testing.assert_allclose(grad, -2.0 * gae(r, v3, 0.5, 0.5), atol=1e-6)
    # invalid decisions do not count
    half = jnp.array([[[True, False]]])
    assert float(lambda_return_loss(a, v, half)) == pytest.approx(1.0)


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
    exp = _shared_experience(tuple(TINY), 3)

    def total(scale):
        crit = params["critic"]
        agents = jax.tree.map(lambda x: x, crit["agents"])
        agents[-1] = {**agents[-1], "b": agents[-1]["b"] + scale}
        return jnp.sum(qmix.mixed_values({**crit, "agents": agents}, exp.obs, exp.valid, spec)[0])

    assert float(jax.jit(jax.grad(total))(0.0)) >= 0.0  # one program, not op by op


# ----------------------------------------------------------------- the assembled losses


def _experience(cfg, params, episodes):
    """Episodes of `params`' policy under the config's algorithm, in seed 3's world."""
    spec = net_spec(cfg)
    a = configured_algorithm(cfg)
    _, _, env = seed_env(jax.random.key(3), cfg)
    pp = a.policy_params(params, env)
    return experience(a.policy(spec), pp, env, jax.random.key(4), episodes, spec)


@functools.cache
def _shared_experience(world: tuple[str, ...], episodes: int):
    """Episodes of one fixed VD-RL policy (every loss is a function of any experience),
    built once per world: each rollout costs seconds of XLA compile time."""
    cfg = load_config("paper", list(world))
    params = vdrl.init_params(jax.random.key(11), net_spec(cfg))
    params["actor"] = jax.tree.map(lambda x: 10.0 * x, params["actor"])  # varied plans
    return _experience(cfg, params, episodes)


def _loss_of(cfg):
    """(algorithm, loss(params, exp) -> (loss, aux)) under the config's algo section."""
    a = configured_algorithm(cfg)
    spec = net_spec(cfg)
    opts = a.loss_options(cfg.algo)
    return a, lambda p, exp: a.loss(p, exp, spec, cfg.algo.gamma, 0.0, **opts)


def test_default_vdrl_loss_is_gae_of_the_window_return():
    cfg = load_config("paper", ["algo.gamma=0.9", "algo.lam=0.7"])
    spec = net_spec(cfg)
    a, loss = _loss_of(cfg)
    params = a.init(jax.random.key(5), spec)
    exp = _shared_experience((), 16)
    _, aux = loss(params, exp)
    v = vdrl.drone_values(params["critic"], exp.obs, exp.valid, spec)
    adv = gae(window_return(exp.mu, exp.arrival, exp.departure, exp.valid), v, 0.9, 0.7)
    assert float(aux["critic_loss"]) == pytest.approx(
        float(lambda_return_loss(adv, v, exp.valid)), rel=1e-5
    )
    from uavmeta.algos.base import action_log_probs

    logp, _ = action_log_probs(params["actor"], exp, spec)
    assert float(aux["actor_loss"]) == pytest.approx(
        float(policy_gradient_loss(adv, logp, exp.valid)), rel=1e-5
    )
    # the first decision of every drone is credited with G plus what follows within it
    np.testing.assert_allclose(aux["v0_parts"], jnp.mean(v[:, :, 0], axis=0), rtol=1e-6)


def test_the_losses_take_their_options_from_the_config_alone():
    # No second set of defaults: the credit must be named, and its option given.
    cfg = load_config("paper", [])
    spec = net_spec(cfg)
    params = vdrl.init_params(jax.random.key(5), spec)
    exp = _shared_experience((), 16)
    with pytest.raises(TypeError, match="credit"):
        vdrl.vdrl_loss(params, exp, spec, 1.0)
    with pytest.raises(ValueError, match="algo.lam: wall_time credit needs"):
        vdrl.vdrl_loss(params, exp, spec, 1.0, credit="wall_time")
    with pytest.raises(ValueError, match="algo.actor_advantage: unknown value None"):
        vdrl.vdrl_loss(params, exp, spec, 1.0, credit="step")
    from uavmeta.algos import iac

    with pytest.raises(TypeError, match="estimator"):
        iac.iac_loss(params, exp, spec, 1.0, shared=False)
    with pytest.raises(ValueError, match="algo.lam: the gae estimator needs"):
        iac.iac_loss(params, exp, spec, 1.0, shared=False, estimator="gae")


def test_step_credit_team_share_gives_every_actor_a_over_n():
    cfg = load_config("paper", VARIANTS["vdrl_step_team_share"] + ["algo.gamma=0.9"])
    spec = net_spec(cfg)
    a, loss = _loss_of(cfg)
    params = a.init(jax.random.key(6), spec)
    exp = _shared_experience((), 16)
    _, aux = loss(params, exp)
    v = vdrl.drone_values(params["critic"], exp.obs, exp.valid, spec)
    team, _ = vdrl.step_credit_terms(v, exp.reward, 0.9)
    from uavmeta.algos.base import action_log_probs

    logp, _ = action_log_probs(params["actor"], exp, spec)
    share = jnp.broadcast_to(team[:, None, :] / 5, logp.shape)
    assert float(aux["actor_loss"]) == pytest.approx(
        float(policy_gradient_loss(share, logp, exp.valid)), rel=1e-5
    )
    assert float(aux["critic_loss"]) == pytest.approx(float(squared_loss(team)), rel=1e-5)


def test_iac_options_select_networks_and_estimator():
    cfg = load_config("paper", VARIANTS["iac_separate_gae"] + ["algo.lam=0.5"])
    spec = net_spec(cfg)
    a, loss = _loss_of(cfg)
    params = a.init(jax.random.key(7), spec)
    assert params["actor"][0]["w"].shape == (5, spec.obs_dim, 64)  # one per drone, no id
    shared = configured_algorithm(load_config("paper", ["algo.name=iac"]))
    assert shared.init(jax.random.key(7), spec)["actor"][0]["w"].shape == (
        spec.obs_dim + 5,
        64,
    )
    exp = _shared_experience((), 16)
    _, aux = loss(params, exp)
    v = vdrl.drone_values(params["critic"], exp.obs, exp.valid, spec)
    adv = gae(exp.mu, v, 1.0, 0.5)  # the drone's own service, not the team's
    assert float(aux["critic_loss"]) == pytest.approx(
        float(lambda_return_loss(adv, v, exp.valid)), rel=1e-5
    )


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_losses_average_over_episodes(variant):
    """E episodes counted twice give the loss of E episodes: losses are episode means."""
    cfg = load_config("paper", TINY + VARIANTS[variant])
    spec = net_spec(cfg)
    a, loss = _loss_of(cfg)
    params = a.init(jax.random.key(8), spec)
    exp = _shared_experience(tuple(TINY), 3)
    twice = jax.tree.map(lambda x: jnp.concatenate([x, x]), exp)
    _, aux1 = loss(params, exp)
    _, aux2 = loss(params, twice)
    for k in ("critic_loss", "actor_loss", "v0"):
        assert float(aux2[k]) == pytest.approx(float(aux1[k]), rel=1e-5, abs=1e-7), k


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


# Losses whose critic term is a plain function of the critic (full gradient): checked
# against finite differences. The lambda-return critics hold their target constant, so
# their gradient is checked as -2 A dV instead.
FULL_GRADIENT_CRITIC = {"vdrl_step", "vdrl_step_team_share", "iac", "qmix"}


@pytest.mark.parametrize(
    "variant",
    [
        "vdrl",
        "vdrl_step",
        pytest.param("vdrl_step_team_share", marks=pytest.mark.slow),
        pytest.param("iac", marks=pytest.mark.slow),
        pytest.param("iac_separate_gae", marks=pytest.mark.slow),
        pytest.param("qmix", marks=pytest.mark.slow),
    ],
)
def test_gradients_match_finite_differences(variant):
    with jax.enable_x64(True):
        cfg = load_config("paper", TINY + VARIANTS[variant] + ["algo.gamma=0.9"])
        spec = net_spec(cfg)
        a, loss = _loss_of(cfg)
        params = jax.tree.map(lambda x: x.astype(jnp.float64), a.init(jax.random.key(5), spec))
        params["actor"] = jax.tree.map(lambda x: 3.0 * x, params["actor"])
        exp = _shared_experience(tuple(TINY), 3)
        exp = jax.tree.map(lambda x: x.astype(jnp.float64) if x.dtype == jnp.float32 else x, exp)
        assert float(jnp.sum(exp.utility)) >= 0.0

        def critic_part(c):
            return loss({**params, "critic": c}, exp)[1]["critic_loss"]

        def actor_part(p):
            return loss({**params, "actor": p}, exp)[1]["actor_loss"]

        if variant in FULL_GRADIENT_CRITIC:
            _fd_check(critic_part, params["critic"], jax.random.key(6))
        else:  # semi-gradient: d loss = -2/E sum A dV, the target held constant

            def values(c):
                if a.loss_options(cfg.algo).get("shared", False):
                    return iac.shared_values(c, exp.obs, exp.valid, spec)
                return vdrl.drone_values(c, exp.obs, exp.valid, spec)

            v, pullback = jax.vjp(values, params["critic"])
            if variant == "vdrl":
                reward = window_return(exp.mu, exp.arrival, exp.departure, exp.valid)
            else:
                reward = exp.mu
            adv = gae(reward, v, 0.9, cfg.algo.lam)
            (expected,) = pullback(-2.0 * jnp.where(exp.valid, adv, 0.0) / exp.obs.shape[0])
            got = jax.grad(critic_part)(params["critic"])
            for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(expected), strict=True):
                np.testing.assert_allclose(x, y, atol=1e-10)
        _fd_check(actor_part, params["actor"], jax.random.key(7))
        # the one gradient of the total loss splits into exactly these two parts
        g = jax.grad(lambda p: loss(p, exp)[0])(params)
        gc = jax.grad(critic_part)(params["critic"])
        ga = jax.grad(actor_part)(params["actor"])
        for x, y in zip(jax.tree.leaves(g["critic"]), jax.tree.leaves(gc), strict=True):
            np.testing.assert_allclose(x, y, atol=1e-10)
        for x, y in zip(jax.tree.leaves(g["actor"]), jax.tree.leaves(ga), strict=True):
            np.testing.assert_allclose(x, y, atol=1e-10)


def test_recomputed_log_probs_match_the_rollout():
    from uavmeta.algos.base import action_log_probs

    for variant, shared in (("vdrl", False), ("iac", True)):
        cfg = load_config("paper", VARIANTS[variant])
        spec = net_spec(cfg)
        a = configured_algorithm(cfg)
        params = a.init(jax.random.key(8), spec)
        params["actor"] = jax.tree.map(lambda x: 20.0 * x, params["actor"])
        exp = _experience(cfg, params, 4)
        logp, _ = action_log_probs(params["actor"], exp, spec, shared=shared)
        assert float(jnp.mean(jnp.abs(exp.logp))) > 0.1  # a non-trivial policy
        np.testing.assert_allclose(jnp.where(exp.valid, logp, 0.0), exp.logp, atol=1e-5)


def test_policy_never_picks_the_cluster_it_is_at():
    spec = net_spec(load_config("paper"))
    exp = _shared_experience((), 16)
    stay = (exp.action == exp.location) & (exp.location < spec.n_locations - 1) & exp.valid
    assert not bool(jnp.any(stay))
    mask = jnp.array([True, True, False, True])
    np.testing.assert_array_equal(policy_mask(mask, jnp.array(1)), [True, False, False, True])
    np.testing.assert_array_equal(policy_mask(mask, jnp.array(3)), mask)  # home stays


def test_state_carries_the_flights_made():
    spec = net_spec(load_config("paper"))
    exp = _shared_experience((), 16)
    assert exp.obs.shape[-1] == spec.obs_dim == 10 + 1 + 2
    k_over_K = jnp.arange(8) / 8
    np.testing.assert_allclose(
        jnp.where(exp.valid, exp.obs[..., -1], 0.0),
        jnp.where(exp.valid, k_over_K, 0.0),
        atol=1e-7,
    )
