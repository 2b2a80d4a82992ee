"""IPPO and MAPPO: each loss by hand, the minibatches, the update, the training loop."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from pydantic import ValidationError

from _instances import experience, seed_env
from uavmeta.algos import ppo
from uavmeta.algos.base import make_optimizer
from uavmeta.algos.networks import net_spec
from uavmeta.algos.ppo_losses import (
    clipped_surrogate_loss,
    gae_advantages,
    masked_mean,
    mean_policy_entropy,
    normalise_advantages,
    value_loss,
    window_team_reward,
)
from uavmeta.algos.train import ALGORITHMS, make_train, seed_keys
from uavmeta.config import IPPOConfig, MAPPOConfig, load_config

TINY = [
    "world.n_drones=2",
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "world.area_radius=3000.0",
    "network.actor_hidden=[16]",
    "network.critic_hidden=[16]",
    "train.iterations=20",
]


# ----------------------------------------------------------------------------- losses


def test_window_team_reward_by_hand():
    # Two drones, K = 3. Drone 0 decides at t = 0, 10, 30 (the last one: home), its
    # flights land at 5 (mu 0.1), 20 (0.2) and 40 (home, 0). Drone 1 decides at 0 and 15
    # (home); its flights land at 12 (0.3) and 25 (home); step 2 is not made. G = 0.6.
    # Drone 0: [0, 10] holds 5 -> 0.1; (10, 30] holds 12, 20 -> 0.5; (30, inf) holds 40 -> 0.
    # Drone 1: [0, 15] holds 5, 12 -> 0.4; (15, inf) holds 20, 25, 40 -> 0.2; step 2 -> 0.
    mu = jnp.array([[0.1, 0.2, 0.0], [0.3, 0.0, 0.0]])
    dep = jnp.array([[0.0, 10.0, 30.0], [0.0, 15.0, 0.0]])
    arr = jnp.array([[5.0, 20.0, 40.0], [12.0, 25.0, 0.0]])
    valid = jnp.array([[True, True, True], [True, True, False]])
    r = window_team_reward(mu, dep, arr, valid)
    np.testing.assert_allclose(r, [[0.1, 0.5, 0.0], [0.4, 0.2, 0.0]], atol=1e-6)
    # an arrival exactly at the next decision time belongs to the earlier window (closed right)
    r2 = window_team_reward(mu, dep, arr.at[1, 0].set(10.0), valid)
    np.testing.assert_allclose(r2[0], [0.4, 0.2, 0.0], atol=1e-6)


def test_gae_by_hand():
    # delta = [1, 2, 3]; gamma 0.9, lambda 0.5 (decay 0.45):
    #   A_2 = 3, A_1 = 2 + 0.45 * 3 = 3.35, A_0 = 1 + 0.45 * 3.35 = 2.5075
    d = jnp.array([[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(gae_advantages(d, 0.9, 0.5), [[2.5075, 3.35, 3.0]], atol=1e-6)
    np.testing.assert_allclose(gae_advantages(d, 0.9, 0.0), d)  # lambda 0: TD errors
    np.testing.assert_allclose(gae_advantages(d, 1.0, 1.0), [[6.0, 5.0, 3.0]])  # sums to the end


def test_clipped_surrogate_by_hand_and_zero_gradient_where_clipped():
    # clip 0.2; (ratio, A):
    #   (1.1,  2): inside,                   min(2.2, 2.2) =  2.2, d/dlogp = rho A =  2.2
    #   (1.5,  1): clipped at 1.2,           min(1.5, 1.2) =  1.2, gradient 0
    #   (0.5,  1): below, A > 0 not clipped, min(0.5, 0.8) =  0.5, gradient 0.5
    #   (0.5, -1): clipped at 0.8,           min(-.5, -.8) = -0.8, gradient 0
    #   (1.5, -1): above, A < 0 not clipped, min(-1.5,-1.2)= -1.5, gradient -1.5
    #   a 6th entry of weight 0 must not count.
    # loss = -(2.2 + 1.2 + 0.5 - 0.8 - 1.5) / 5 = -0.32; dloss/dlogp = -gradient / 5.
    ratio = jnp.array([1.1, 1.5, 0.5, 0.5, 1.5, 3.0])
    adv = jnp.array([2.0, 1.0, 1.0, -1.0, -1.0, 7.0])
    w = jnp.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0])
    logp_old = jnp.full(6, -1.0)
    logp = logp_old + jnp.log(ratio)
    loss, grad = jax.value_and_grad(clipped_surrogate_loss)(logp, logp_old, adv, w, 0.2)
    assert float(loss) == pytest.approx(-0.32, abs=1e-6)
    np.testing.assert_allclose(grad, [-0.44, 0.0, -0.1, 0.0, 0.3, 0.0], atol=1e-6)
    # neither the advantage nor the old log-probability is differentiated
    g_adv = jax.grad(clipped_surrogate_loss, argnums=(1, 2))(logp, logp_old, adv, w, 0.2)
    assert all(float(jnp.abs(g).max()) == 0.0 for g in g_adv)


def test_value_loss_by_hand_clipped_and_unclipped():
    # old values 0.8, returns 0, clip 0.1:
    #   V = 0.6: (0.6)^2 = 0.36 vs clipped V_c = 0.7: 0.49 -> 0.49, gradient 0 (clipped wins)
    #   V = 1.0: (1.0)^2 = 1.00 vs clipped V_c = 0.9: 0.81 -> 1.00, gradient 2 * 1.0 / 2 = 1.0
    # mean (0.49 + 1.0) / 2 = 0.745. Unclipped: (0.36 + 1.0) / 2 = 0.68, gradient [0.6, 1.0].
    v = jnp.array([0.6, 1.0])
    old = jnp.array([0.8, 0.8])
    ret = jnp.zeros(2)
    w = jnp.ones(2)
    loss, g = jax.value_and_grad(value_loss)(v, old, ret, w, 0.1)
    assert float(loss) == pytest.approx(0.745, abs=1e-6)
    np.testing.assert_allclose(g, [0.0, 1.0], atol=1e-6)
    loss, g = jax.value_and_grad(value_loss)(v, old, ret, w, None)
    assert float(loss) == pytest.approx(0.68, abs=1e-6)
    np.testing.assert_allclose(g, [0.6, 1.0], atol=1e-6)
    g_ret = jax.grad(value_loss, argnums=2)(v, old, ret, w, None)
    assert float(jnp.abs(g_ret).max()) == 0.0  # the target is held constant


def test_normalise_advantages_and_masked_mean_by_hand():
    # weighted entries 1, 2, 3: mean 2, population std sqrt(2/3) = 0.8165;
    # (A - 2) / 0.8165 = [-1.2247, 0, 1.2247]; the weight-0 entry (100) is ignored and 0.
    a = jnp.array([1.0, 2.0, 3.0, 100.0])
    w = jnp.array([1.0, 1.0, 1.0, 0.0])
    s = math.sqrt(1.5)
    np.testing.assert_allclose(normalise_advantages(a, w), [-s, 0.0, s, 0.0], atol=1e-5)
    assert float(masked_mean(a, w)) == pytest.approx(2.0)
    assert float(masked_mean(a, jnp.zeros(4))) == 0.0  # nothing weighted: 0, not NaN
    assert float(normalise_advantages(jnp.array([5.0]), jnp.array([1.0]))[0]) == 0.0


def test_policy_entropy_by_hand():
    # equal logits: two allowed actions -> ln 2, four -> ln 4; mean = 1.5 ln 2.
    logits = jnp.zeros((3, 4))
    support = jnp.array([[1, 1, 0, 0], [1, 1, 1, 1], [1, 0, 0, 0]], bool)
    w = jnp.array([1.0, 1.0, 0.0])
    assert float(mean_policy_entropy(logits, support, w)) == pytest.approx(
        1.5 * math.log(2), abs=1e-6
    )


# ------------------------------------------------------------------------ minibatches


@pytest.mark.parametrize("m,b", [(3, 3), (8, 4), (48, 4), (5, 4)])
def test_minibatches_cover_every_valid_decision_once_and_balance(m, b):
    valid = jax.random.uniform(jax.random.key(m), (3, m)) < 0.6
    valid = valid.at[:, 0].set(True)
    idx, w = ppo.minibatch_indices(jax.random.key(1), valid, b)
    size = -(-m // b)
    assert idx.shape == (b, 3, size) and w.shape == (b, 3, size)
    for n in range(3):
        chosen = np.asarray(idx[:, n][w[:, n] > 0])
        assert sorted(chosen.tolist()) == np.flatnonzero(np.asarray(valid[n])).tolist()
        per_mb = np.asarray(w[:, n].sum(-1))
        assert per_mb.max() - per_mb.min() <= 1
    idx2, _ = ppo.minibatch_indices(jax.random.key(2), valid, b)
    idx1, _ = ppo.minibatch_indices(jax.random.key(1), valid, b)
    np.testing.assert_array_equal(idx, idx1)  # a function of the key
    if m >= 8:
        assert not np.array_equal(np.asarray(idx), np.asarray(idx2))


# ---------------------------------------------------------------------------- updates


def _experience(cfg, algorithm, n_episodes, seed=0):
    spec = net_spec(cfg)
    key = seed_keys([seed])[0]
    _, _, env = seed_env(key, cfg)
    params = algorithm.init(jax.random.fold_in(key, 3), spec)
    pp = algorithm.policy_params(params, env)
    exp = experience(algorithm.policy(spec), pp, env, jax.random.key(7), n_episodes, spec)
    return spec, params, exp


def test_window_reward_sums_to_g_and_rollout_logp_is_the_policy():
    cfg = load_config("paper", TINY)
    spec, params, exp = _experience(cfg, ppo.IPPO, 16)
    r = jax.jit(window_team_reward)(exp.mu, exp.departure, exp.arrival, exp.valid)
    # every drone's windows partition time, so each drone's credits add up to G
    np.testing.assert_allclose(r.sum(-1), np.broadcast_to(exp.utility[:, None], (16, 2)), atol=1e-5)
    assert float(exp.utility.mean()) > 0  # the check is not vacuous
    # PPO's old log-probabilities are the rollout's: at the collecting parameters rho = 1
    _, aux = jax.jit(ppo.ppo_loss, static_argnums=2)(params, exp, spec, 1.0)  # as updates run it
    assert float(aux["approx_kl"]) == pytest.approx(0.0, abs=1e-6)
    assert float(aux["clip_fraction"]) == 0.0


@pytest.mark.parametrize(
    "name,episodes",
    [
        ("ippo", 1),
        ("mappo", 16),
        pytest.param("ippo", 16, marks=pytest.mark.slow),
        pytest.param("mappo", 1, marks=pytest.mark.slow),
    ],
)
def test_update_changes_every_network_and_is_deterministic(name, episodes):
    cfg = load_config(
        "paper", [*TINY, f"algo.name={name}", f"train.episodes_per_iteration={episodes}"]
    )
    algorithm = ALGORITHMS[name]
    spec, params, exp = _experience(cfg, algorithm, episodes)
    update = algorithm.updater(cfg, spec)
    apply = jax.jit(update.apply)
    new, _, aux = apply(params, update.init(params), exp, jax.random.key(3), jnp.int32(0))
    again, _, _ = apply(params, update.init(params), exp, jax.random.key(3), jnp.int32(0))
    for part in ("actor", "critic"):
        moved = [
            float(jnp.abs(a - b).max())
            for a, b in zip(*map(jax.tree.leaves, (new[part], params[part])), strict=True)
        ]
        assert max(moved) > 0, part
    jax.tree.map(np.testing.assert_array_equal, new, again)
    for k in ("critic_loss", "actor_loss", "entropy", "v0", "grad_norm", "approx_kl"):
        assert np.isfinite(float(aux[k])), k
    assert aux["v0_parts"].shape == (2,)


def test_a_decay_horizon_past_float32_after_scaling_by_the_steps_still_builds():
    # The horizon is scaled by epochs x minibatches: 2e38 validated, and its product
    # (past float32's range) must not be refused by the config's own check (trial 24).
    cfg = load_config("paper", [*TINY, "algo.name=ippo", "train.lr_decay_iterations=2e38"])
    spec = net_spec(cfg)
    assert ALGORITHMS["ippo"].updater(cfg, spec) is not None


def test_one_epoch_one_minibatch_is_a_gradient_step_on_the_loss():
    opts = IPPOConfig(epochs=1, minibatches=1, gamma=0.9, lam=0.8)
    algorithm = ppo.ppo_algorithm("ippo", opts)
    cfg = load_config("paper", [*TINY, "algo.name=ippo", "train.episodes_per_iteration=4"])
    spec, params, exp = _experience(cfg, algorithm, 4)
    update = algorithm.updater(cfg, spec)
    new, _, _ = update.apply(params, update.init(params), exp, jax.random.key(0), 0)
    grads = jax.grad(lambda p: algorithm.loss(p, exp, spec, 0.9, 0.0)[0])(params)
    expected = {}
    for part, lr in (("actor", cfg.train.actor_lr), ("critic", cfg.train.critic_lr)):
        opt = make_optimizer(lr, cfg.train)
        step, _ = opt.update(grads[part], opt.init(params[part]), params[part])
        expected[part] = optax.apply_updates(params[part], step)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, atol=1e-6), new, expected)


def test_mappo_critic_sees_the_other_drones_and_ippo_does_not():
    cfg = load_config("paper", [*TINY, "train.episodes_per_iteration=4"])
    spec, p_ippo, exp = _experience(cfg, ppo.IPPO, 4)
    p_mappo = ppo.MAPPO.init(jax.random.key(0), spec)
    other = dataclasses.replace(exp, obs=exp.obs.at[:, 1, 0].add(0.5))  # drone 1's first state
    for params, central, changes in ((p_ippo, False, False), (p_mappo, True, True)):
        v = ppo.decision_values(params["critic"], exp, spec, central)
        v2 = ppo.decision_values(params["critic"], other, spec, central)
        assert bool(jnp.any(jnp.abs(v[:, 0, 0] - v2[:, 0, 0]) > 1e-6)) == changes
    x = ppo.central_critic_input(exp.obs, exp.valid, 2)
    assert x.shape == (4, 2, 3, 2 * (spec.obs_dim + 1) + 2)
    np.testing.assert_array_equal(x[0, 0, 0, -2:], [1.0, 0.0])  # the acting drone's id
    np.testing.assert_array_equal(x[0, 1, 0, -2:], [0.0, 1.0])


# ----------------------------------------------------------------------- training loop


@pytest.mark.slow  # each learner compiles its whole training again
def test_train_jits_vmaps_over_seeds_and_is_deterministic():
    cfg = load_config("paper", [*TINY, "train.episodes_per_iteration=2"])
    train = make_train(cfg, "mappo")
    batched = jax.jit(jax.vmap(train))
    keys = seed_keys([0, 1])
    p1, m1 = batched(keys)
    p2, m2 = batched(keys)
    jax.tree.map(np.testing.assert_array_equal, (p1, m1), (p2, m2))
    assert m1["G"].shape == (2, 20) and int(np.asarray(m1["nonfinite"]).max()) == 0
    # a seed trains the same alone as beside another
    _, m_one = jax.jit(train)(keys[1])
    np.testing.assert_allclose(m_one["G"], m1["G"][1], atol=1e-6)
    np.testing.assert_allclose(m_one["critic_loss"], m1["critic_loss"][1], rtol=1e-4, atol=1e-6)


# ------------------------------------------------------------------------------ options


def test_options_defaults_validation_and_reading():
    o = IPPOConfig()
    assert (o.clip, o.epochs, o.minibatches, o.gamma, o.lam) == (0.2, 4, 4, 1.0, 0.95)
    assert o.value_clip is None and o.advantage_normalisation == "batch"
    with pytest.raises(ValidationError, match="clip"):
        IPPOConfig(clip=1.5)
    with pytest.raises(ValidationError, match="epochs"):
        MAPPOConfig(epochs=0)
    with pytest.raises(ValidationError):
        IPPOConfig(name="mappo")
    with pytest.raises(ValidationError):
        o.model_copy().__setattr__("clip", 0.3)  # frozen
    cfg = load_config("paper", [*TINY, "algo.name=mappo", "algo.epochs=2"])
    assert ppo.ppo_options(cfg, "mappo") == MAPPOConfig(epochs=2)
    with pytest.raises(ValueError, match="algo.name"):
        ppo.ppo_options(cfg, "ippo")
    with pytest.raises(ValueError, match="algo.name"):
        ppo.ppo_algorithm("ippo", MAPPOConfig())
    with pytest.raises(ValueError, match="unknown PPO"):
        ppo.ppo_algorithm("ppo")


# ------------------------------------------------------------------------- it learns


def _ppo_share_reaching_optimum(name, overrides=(), seeds=range(10)):
    from test_learn_runs import LEARN_WORLD, _brute_force_optimum
    from uavmeta.algos.train import evaluate_params, train_seeds

    cfg = load_config(
        "paper",
        [*LEARN_WORLD, *overrides],
    )
    seeds = list(seeds)
    params, _ = train_seeds(cfg, name, seeds)
    g, _ = evaluate_params(cfg, name, params, seeds, 64)
    learned = np.asarray(g).mean(axis=1)
    best = np.array([_brute_force_optimum(cfg, k) for k in seed_keys(seeds)])
    ratio = np.where(best > 1e-9, learned / np.maximum(best, 1e-9), 1.0)  # G = 0 world
    return int((ratio >= 0.95).sum()), learned, best


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ippo", "mappo"])
def test_ppo_learns_a_tiny_world(name):
    """95% of the brute-forced optimum (2 drones, 3 clusters, K = 3) for at least 9 of
    10 seeds, with the options' defaults and the tiny world's step sizes."""
    reached, learned, best = _ppo_share_reaching_optimum(name)
    print(name, reached, learned.round(3), best.round(3))
    assert reached >= 9, (learned, best)
