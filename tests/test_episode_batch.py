"""Training, evaluation and the trajectory map build a batch's worlds and episodes with
one function (`uavmeta.algos.train.episode_batch` on the world of `seed_env`): rebuilt
by hand from a seed's key, each of the three gives the same worlds and episodes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavmeta.algos.networks import net_spec
from uavmeta.algos.train import (
    episode_batch,
    evaluation_keys,
    get_algorithm,
    iteration_keys,
    make_trainer,
    seed_env,
    seed_keys,
)
from uavmeta.config import load_config
from uavmeta.runner import plots
from uavmeta.runner.runs import Run, evaluate_run

TINY = [
    "world.n_drones=2",
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "world.area_radius=3000.0",
    "train.episodes_per_iteration=4",
]
SEEDS = (3, 4)
EPISODES = 4


def _by_hand(cfg):
    """``by_hand(seed keys [S], k_roll [S], k_real [S]) -> (worlds, batches)``, leaves
    [S, ...]: the seed's world and the random heuristic's batch under those keys, built
    directly from `seed_env` and `episode_batch` (jitted once per config)."""
    algorithm = get_algorithm("random")
    spec = net_spec(cfg)
    policy = algorithm.policy(spec)

    def one(key, k_roll, k_real):
        world = seed_env(key, cfg)
        pparams = algorithm.policy_params({}, world[2])
        return world, episode_batch(cfg, world, policy, pparams, k_real, k_roll, EPISODES, spec)

    return jax.jit(jax.vmap(one))


def _assert_same_tree(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-6)


def _seed(tree, s):
    return jax.tree.map(lambda x: x[s], tree)


@pytest.fixture(scope="module", params=["fixed", "resample"])
def cfg(request):
    return load_config("paper", [*TINY, f"tasks.mode={request.param}"])


@pytest.fixture(scope="module")
def by_hand(cfg):
    return _by_hand(cfg)  # both tests call it with two seeds: one compilation per mode


def test_training_iterations_are_episode_batches_of_the_seed_world(cfg, by_hand):
    key = seed_keys(SEEDS[:1])[0]
    trainer = make_trainer(cfg, "random")
    _, metrics = jax.jit(trainer.run, static_argnums=1)(trainer.init(key), 2)
    k_roll, k_real, _ = jax.vmap(iteration_keys, in_axes=(None, 0))(key, jnp.arange(2))
    _, batch = by_hand(jnp.stack([key, key]), k_roll, k_real)
    exp = batch.experience
    np.testing.assert_allclose(metrics["G"], jnp.mean(exp.utility, axis=1), atol=1e-6)
    served = jnp.mean(jnp.sum(exp.mu, axis=-1), axis=1)
    np.testing.assert_allclose(metrics["served"], served, atol=1e-6)
    # The two iterations drew different episodes (else the check above proves little).
    assert float(metrics["G"][0]) != float(metrics["G"][1])


def test_evaluation_and_the_map_use_the_same_worlds_and_episodes(
    cfg, by_hand, monkeypatch, tmp_path
):
    keys = seed_keys(SEEDS)
    k_roll, k_real = jax.vmap(evaluation_keys)(keys)
    worlds, batch = by_hand(keys, k_roll, k_real)
    if cfg.tasks.mode == "resample":  # every episode has its own realization
        rt = np.asarray(batch.envs.request_time[0])
        assert not np.array_equal(rt[0], rt[1])
    drawn = {}

    def capture(episode, layout, path, title="", user_index=None):
        drawn.update(episode=episode, layout=layout, user_index=user_index)

    monkeypatch.setattr(plots, "plot_trajectories", capture)
    run = Run(tmp_path, cfg, "random", SEEDS, {}, None, {})
    doc = evaluate_run(run, EPISODES, map_path=tmp_path / "map.png")
    per_seed = np.asarray(batch.experience.utility).mean(axis=1)
    assert doc["G_mean"] == pytest.approx(float(per_seed.mean()), abs=1e-6)
    # The map: the first episode of the first seed, on that seed's world (the one
    # training uses, `seed_env`).
    layout, _, env0 = _seed(worlds, 0)
    _assert_same_tree(drawn["layout"], layout)
    np.testing.assert_array_equal(drawn["user_index"], env0.user_index)
    first = jax.tree.map(lambda x: x[0, 0], batch.episodes)
    np.testing.assert_array_equal(drawn["episode"].action, first.action)
    _assert_same_tree(drawn["episode"], first)
