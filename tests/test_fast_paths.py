"""The fast paths of the rollout against their plain references.

- `uavmeta.algos.networks.actor_policy` (all drones' later layers at once) against
  `actor_policy_reference` (the deciding drone's network indexed out);
- `uavmeta._random` against `jax.random`: the same bits, the same uniforms, normals
  within float rounding, and the shadowing draws with the right moments and shape.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.special
import scipy.stats

from _instances import experience, seed_env
from uavmeta import _random
from uavmeta.algos import vdrl
from uavmeta.algos.networks import (
    actor_policy,
    actor_policy_reference,
    apply_stacked,
    apply_stacked_reference,
    drone_logits,
    drone_table,
    init_stacked,
    mlp_apply,
    net_spec,
)
from uavmeta.config import channel_constants, load_config
from uavmeta.scenario import sample_layout, sample_realization, sample_shadowing, sample_task

SMALL = ["world.n_drones=3", "world.n_clusters=4", "world.users_per_cluster=5"]


@pytest.mark.parametrize("hidden", [(), (8,), (8, 6)])
def test_drone_logits_equal_the_indexed_network(hidden):
    key = jax.random.key(0)
    actor = init_stacked(key, 4, (5, *hidden, 7), "lecun_normal", out_scale=3.0)
    obs = jax.random.normal(jax.random.fold_in(key, 1), (64, 5))
    drones = jnp.arange(64) % 4  # a batch whose rows belong to different drones

    fast = jax.jit(jax.vmap(lambda x, n: drone_logits(drone_table(actor), x, n)))(obs, drones)
    plain = jax.vmap(lambda x, n: mlp_apply(jax.tree.map(lambda p: p[n], actor), x))(obs, drones)
    np.testing.assert_allclose(fast, plain, rtol=1e-5, atol=1e-5)
    assert float(jnp.std(plain)) > 0.5  # the drones' networks differ


def test_drone_logits_with_a_seed_axis_on_the_weights():
    # Training vmaps over seeds, so the table is built from weights [S, N, ...]; each
    # seed must still get its own networks.
    key = jax.random.key(5)
    actors = jax.vmap(lambda k: init_stacked(k, 3, (4, 6, 5), "lecun_normal", 2.0))(
        jax.random.split(key, 2)
    )
    obs = jax.random.normal(jax.random.fold_in(key, 1), (2, 9, 4))  # [S, E, D]
    drones = jnp.arange(9) % 3

    def fast_seed(actor, x):
        table = drone_table(actor)
        return jax.vmap(lambda xe, n: drone_logits(table, xe, n))(x, drones)

    def plain_seed(actor, x):
        return jax.vmap(lambda xe, n: mlp_apply(jax.tree.map(lambda p: p[n], actor), xe))(x, drones)

    fast = jax.jit(jax.vmap(fast_seed))(actors, obs)
    plain = jax.vmap(plain_seed)(actors, obs)
    np.testing.assert_allclose(fast, plain, rtol=1e-5, atol=1e-5)
    assert float(jnp.max(jnp.abs(plain[0] - plain[1]))) > 0.1  # the seeds' networks differ


@pytest.mark.parametrize(("shape", "agent_axis"), [((6, 3, 4, 5), 1), ((3, 7, 5), 0), ((3, 5), 0)])
def test_stacked_networks_equal_the_reference_in_values_and_gradients(shape, agent_axis):
    """apply_stacked flattens each drone's rows; values and the gradients of a loss of
    them (weights and inputs) are the plain vmap's, for the agent axis inside or first."""
    key = jax.random.key(9)
    layers = init_stacked(key, 3, (5, 8, 8, 2), "lecun_normal", out_scale=2.0)
    x = jax.random.normal(jax.random.fold_in(key, 1), shape)  # 3 drones, D_in 5
    w = jax.random.normal(jax.random.fold_in(key, 2), (*x.shape[:-1], 2))

    def loss(apply, layers, x):
        return jnp.sum(jnp.tanh(apply(layers, x, "tanh", agent_axis)) * w)

    fast = jax.jit(jax.value_and_grad(partial(loss, apply_stacked), argnums=(0, 1)))
    plain = jax.value_and_grad(partial(loss, apply_stacked_reference), argnums=(0, 1))
    (v_f, g_f), (v_p, g_p) = fast(layers, x), plain(layers, x)
    assert apply_stacked(layers, x, "tanh", agent_axis).shape == (*x.shape[:-1], 2)
    np.testing.assert_allclose(v_f, v_p, rtol=1e-5)
    for a, b in zip(jax.tree.leaves(g_f), jax.tree.leaves(g_p), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
    # the drones' networks differ: swapping two drones' inputs changes the output
    swapped = jnp.flip(x, axis=agent_axis)
    assert float(jnp.max(jnp.abs(fast(layers, swapped)[0] - v_f))) > 1e-3


def test_actor_policy_rollout_equals_reference():
    cfg = load_config("paper", SMALL)
    spec = net_spec(cfg)
    params = vdrl.init_params(jax.random.key(1), spec)
    actor = jax.tree.map(lambda x: 30.0 * x, params["actor"])  # a far-from-uniform policy
    _, _, env = seed_env(jax.random.key(2), cfg)

    def run(policy, pp):
        return experience(partial(policy, (spec, False)), pp, env, jax.random.key(3), 32, spec)

    fast = run(actor_policy, (drone_table(actor), env.mission_time))
    ref = run(actor_policy_reference, (actor, env.mission_time))
    np.testing.assert_array_equal(fast.action, ref.action)
    np.testing.assert_allclose(fast.logp, ref.logp, atol=1e-5)
    assert float(jnp.mean(jnp.abs(ref.logp))) > 0.1  # non-trivial log-probabilities
    assert len(np.unique(np.asarray(ref.action[:, :, 0]))) > 1  # the drones choose apart


@pytest.mark.parametrize("shape", [(1,), (7,), (3, 5), (2, 30, 5), (0,)])
def test_random_bits_and_uniforms_are_jax_randoms(shape):
    key = jax.random.key(11)
    np.testing.assert_array_equal(
        jax.jit(lambda k: _random.random_bits(k, shape))(key), jax.random.bits(key, shape)
    )
    lo, hi = 2e8, 2e9
    np.testing.assert_array_equal(
        jax.jit(lambda k: _random.uniform(k, shape, minval=lo, maxval=hi))(key),
        jax.jit(lambda k: jax.random.uniform(k, shape, minval=lo, maxval=hi))(key),
    )


def test_normals_are_jax_normals_up_to_rounding():
    keys = jax.random.split(jax.random.key(12), 16)
    mine = jax.jit(jax.vmap(lambda k: _random.normal(k, (2, 30, 5))))(keys)
    theirs = jax.jit(jax.vmap(lambda k: jax.random.normal(k, (2, 30, 5))))(keys)
    np.testing.assert_allclose(mine, theirs, rtol=2e-5, atol=1e-6)

    # Bounds of the request times: one side far out (erf rounds to -1), one near 0.
    lower = jnp.linspace(-20.0, 0.5, 300)
    upper = lower + jnp.linspace(0.1, 6.0, 300)
    t_mine = jax.jit(lambda k: _random.truncated_normal(k, lower, upper, (300,)))(keys[0])
    t_jax = jax.jit(lambda k: jax.random.truncated_normal(k, lower, upper, (300,)))(keys[0])
    assert bool(jnp.all((t_mine > lower) & (t_mine < upper)))
    # erf near +-1 amplifies an ulp of the uniform; jax's own jitted and eager draws
    # differ by as much (4e-5 at these bounds).
    np.testing.assert_allclose(t_mine, t_jax, rtol=1e-4, atol=1e-4)


def test_other_generators_and_dtypes_fall_back_to_jax_random():
    rbg = jax.random.key(3, impl="rbg")
    np.testing.assert_array_equal(_random.normal(rbg, (11,)), jax.random.normal(rbg, (11,)))
    np.testing.assert_array_equal(_random.uniform(rbg, (11,)), jax.random.uniform(rbg, (11,)))
    raw = jax.random.PRNGKey(3)  # raw uint32 data takes the fast path
    np.testing.assert_array_equal(_random.random_bits(raw, (9,)), jax.random.bits(raw, (9,)))
    with jax.enable_x64(True):
        k = jax.random.key(4)
        np.testing.assert_array_equal(
            _random.normal(k, (5,), jnp.float64), jax.random.normal(k, (5,), jnp.float64)
        )


def test_erf_inv_against_scipy():
    x = np.linspace(-1.0, 1.0, 400_001, dtype=np.float32)
    got = np.asarray(jax.jit(_random.erf_inv)(x), np.float64)
    exact = scipy.special.erfinv(x.astype(np.float64))
    inner = np.abs(x) < 1.0
    rel = np.abs(got[inner] - exact[inner]) / np.maximum(np.abs(exact[inner]), 1e-30)
    assert rel.max() < 2e-6  # Giles' single-precision fit (XLA's own: about 6e-6)
    assert got[0] == -np.inf and got[-1] == np.inf


def test_shadowing_draws_have_the_configured_distribution():
    channel = load_config("paper").channel
    k = channel_constants(channel)
    keys = jax.random.split(jax.random.key(13), 200)
    s_los, s_nlos = jax.jit(jax.vmap(lambda kk: sample_shadowing(kk, (300, 5), channel)))(keys)
    for s, mu, sigma in (
        (s_los, channel.mu_los_db, k["sigma_los_db"]),
        (s_nlos, channel.mu_nlos_db, k["sigma_nlos_db"]),
    ):
        z = (np.asarray(s, np.float64).ravel() - mu) / sigma  # 300 000 draws
        n = z.size
        assert abs(z.mean()) < 4.0 / np.sqrt(n)
        assert abs(z.var() - 1.0) < 4.0 * np.sqrt(2.0 / n)
        assert abs(scipy.stats.skew(z)) < 4.0 * np.sqrt(6.0 / n)
        assert scipy.stats.kstest(z, "norm").pvalue > 1e-3
    # LoS and NLoS terms are independent
    assert abs(np.corrcoef(np.ravel(s_los), np.ravel(s_nlos))[0, 1]) < 4.0 / np.sqrt(s_los.size)


def test_realizations_match_those_drawn_by_jax_random():
    cfg = load_config("paper", SMALL)
    key = jax.random.key(14)
    layout = sample_layout(jax.random.fold_in(key, 0), cfg.world)
    task = sample_task(jax.random.fold_in(key, 1), cfg)
    keys = jax.random.split(jax.random.fold_in(key, 2), 8)

    def draw(rng):
        return jax.jit(jax.vmap(lambda k: sample_realization(k, layout, task, cfg, rng)))(keys)

    fast, ref = draw(_random), draw(jax.random)
    np.testing.assert_array_equal(fast.active, ref.active)
    np.testing.assert_array_equal(fast.bits, ref.bits)
    np.testing.assert_allclose(fast.request_time, ref.request_time, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(fast.rate, ref.rate, rtol=1e-4)
