"""Scenario layer: layouts respect their radii, tasks and realizations their ranges, and
every sampler is a pure, vmappable function of its key."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavmeta.config import load_config
from uavmeta.scenario.layout import cluster_slots, sample_layout
from uavmeta.scenario.tasks import Task, sample_realization, sample_task

SMALL = ("world.n_drones=3", "world.n_clusters=4", "world.users_per_cluster=50")


@pytest.fixture(scope="module")
def cfg():
    return load_config("paper", SMALL)


def test_layout_shapes_radii_and_altitudes(cfg):
    w = cfg.world
    keys = jax.random.split(jax.random.key(0), 64)
    lay = jax.jit(jax.vmap(lambda k: sample_layout(k, w)))(keys)
    assert lay.clusters.shape == (64, 4, 2)
    assert lay.user_xy.shape == (64, 200, 2)
    assert lay.user_cluster.shape == (64, 200)
    # Centres within the area radius, users within d_r of their own centre.
    assert float(jnp.max(jnp.linalg.norm(lay.clusters, axis=-1))) <= w.area_radius * (1 + 1e-6)
    centre = jnp.take_along_axis(lay.clusters, lay.user_cluster[..., None], axis=1)
    offset = jnp.linalg.norm(lay.user_xy - centre, axis=-1)
    assert float(jnp.max(offset)) <= w.service_radius * (1 + 1e-5)
    # Uniform in the disc: P(r <= R / 2) = 1/4 (12800 users: 4 sigma ~ 0.015).
    assert abs(float(jnp.mean(offset <= w.service_radius / 2)) - 0.25) < 0.02
    # Users stored cluster by cluster; H_n = 200 + 20 n.
    assert np.array_equal(np.asarray(lay.user_cluster[0]), np.repeat(np.arange(4), 50))
    np.testing.assert_allclose(np.asarray(lay.altitudes[0]), [200.0, 220.0, 240.0])


def test_vmapped_layout_equals_one_at_a_time(cfg):
    keys = jax.random.split(jax.random.key(1), 3)
    batch = jax.jit(jax.vmap(lambda k: sample_layout(k, cfg.world)))(keys)
    for i in range(3):
        one = sample_layout(keys[i], cfg.world)
        np.testing.assert_allclose(
            np.asarray(batch.user_xy[i]), np.asarray(one.user_xy), rtol=1e-5, atol=1e-3
        )  # jit may fuse float ops
    # Pure in the key.
    a, b = sample_layout(keys[0], cfg.world), sample_layout(keys[0], cfg.world)
    assert np.array_equal(np.asarray(a.clusters), np.asarray(b.clusters))
    assert not np.array_equal(np.asarray(batch.clusters[0]), np.asarray(batch.clusters[1]))


def test_cluster_slots_by_hand():
    # Users of cluster 0: 1, 3; cluster 1: none; cluster 2: 0, 2, 4 -> width 3, pad -1.
    slots = cluster_slots(np.array([2, 0, 2, 0, 2]), 3)
    assert slots.dtype == np.int32
    assert slots.tolist() == [[1, 3, -1], [-1, -1, -1], [0, 2, 4]]
    # No users at all: one padding column.
    assert cluster_slots(np.array([], int), 2).tolist() == [[-1], [-1]]


def test_task_ranges_and_vmap(cfg):
    t = cfg.world.mission_time
    keys = jax.random.split(jax.random.key(2), 500)
    tasks = jax.jit(jax.vmap(lambda k: sample_task(k, cfg)))(keys)
    assert tasks.activity.shape == (500, 4)
    assert 0.5 <= float(tasks.activity.min()) and float(tasks.activity.max()) <= 1.0
    assert 0.0 <= float(tasks.peak.min()) and float(tasks.peak.max()) <= t
    assert 0.05 * t <= float(tasks.spread.min()) * (1 + 1e-6)
    assert float(tasks.spread.max()) <= 0.3 * t * (1 + 1e-6)
    # Uniform: means near the middle of each range (2000 draws).
    assert float(tasks.activity.mean()) == pytest.approx(0.75, abs=0.01)
    assert float(tasks.peak.mean()) == pytest.approx(0.5 * t, rel=0.03)


def test_realization_ranges(cfg):
    lay = sample_layout(jax.random.key(3), cfg.world)
    task = sample_task(jax.random.key(4), cfg)
    keys = jax.random.split(jax.random.key(5), 40)
    z = jax.jit(jax.vmap(lambda k: sample_realization(k, lay, task, cfg)))(keys)
    t = cfg.world.mission_time
    assert z.rate.shape == (40, 200, 3) and z.active.dtype == jnp.bool_
    assert 0.0 <= float(z.request_time.min()) and float(z.request_time.max()) <= t
    assert cfg.tasks.bits_min <= float(z.bits.min()) and float(z.bits.max()) <= cfg.tasks.bits_max
    assert bool(jnp.all(jnp.isfinite(z.rate))) and bool(jnp.all(z.rate > 0))
    # Activity follows p_c per cluster (40 realizations x 50 users = 2000 per cluster).
    frac = np.asarray(z.active).reshape(40, 4, 50).mean(axis=(0, 2))
    np.testing.assert_allclose(frac, np.asarray(task.activity), atol=0.05)
    # Fresh keys give fresh realizations (the resample mode), one key the same one.
    assert not np.array_equal(np.asarray(z.request_time[0]), np.asarray(z.request_time[1]))
    again = sample_realization(keys[0], lay, task, cfg)
    np.testing.assert_allclose(np.asarray(again.rate), np.asarray(z.rate[0]), rtol=1e-5)


def test_truncated_normal_request_times():
    # One cluster whose peak sits at 0 with a wide spread: half the untruncated mass lies
    # below 0, so a plain clip would pile ~50 % of users at t = 0; the truncated normal
    # puts (almost) none there. On [0, T] with m = 0, s = 600 the standardized bounds are
    # 0 and T / s = 2, and the mean is m + s (phi(0) - phi(2)) / (Phi(2) - Phi(0))
    # = 600 * (0.398942 - 0.053991) / (0.977250 - 0.5) = 600 * 0.722791 = 433.7 s.
    cfg = load_config(
        "paper", ("world.n_clusters=1", "world.users_per_cluster=4000", "world.n_drones=1")
    )
    lay = sample_layout(jax.random.key(6), cfg.world)
    task = Task(activity=jnp.array([1.0]), peak=jnp.array([0.0]), spread=jnp.array([600.0]))
    z = sample_realization(jax.random.key(7), lay, task, cfg)
    t = np.asarray(z.request_time)
    assert t.min() >= 0.0 and t.max() <= 1200.0
    assert np.mean(t == 0.0) < 0.01
    assert t.mean() == pytest.approx(433.7, abs=15.0)  # std error ~330 / sqrt(4000) = 5.2
    # Upper truncation too: peak at T.
    task = Task(activity=jnp.array([1.0]), peak=jnp.array([1200.0]), spread=jnp.array([600.0]))
    t = np.asarray(sample_realization(jax.random.key(8), lay, task, cfg).request_time)
    assert t.max() <= 1200.0 and np.mean(t == 1200.0) < 0.01
    assert t.mean() == pytest.approx(1200.0 - 433.7, abs=15.0)


def test_physical_convention_gives_lower_rates():
    # kappa = 10 halves nothing in dB but squares the linear path loss: rates drop.
    lay_cfg = load_config("paper", SMALL)
    phys_cfg = load_config("physical", SMALL)
    lay = sample_layout(jax.random.key(9), lay_cfg.world)
    task = sample_task(jax.random.key(10), lay_cfg)
    r_paper = sample_realization(jax.random.key(11), lay, task, lay_cfg).rate
    r_phys = sample_realization(jax.random.key(11), lay, task, phys_cfg).rate
    assert float(jnp.median(r_phys)) < float(jnp.median(r_paper))
