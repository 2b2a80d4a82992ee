"""The PettingZoo AEC adapter: PettingZoo's own API and seed tests, and the same G as the
JAX core for the same realization and actions."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import api_test, seed_test  # noqa: E402

from uavmeta.env.core import plans_array, rollout  # noqa: E402
from uavmeta.env.pettingzoo import env, raw_env  # noqa: E402
from uavmeta.env.policies import plan_policy  # noqa: E402

TINY = ["world.n_drones=3", "world.n_clusters=4", "world.users_per_cluster=5", "world.max_steps=4"]


def test_pettingzoo_api_test():
    api_test(env(overrides=TINY, seed=3), num_cycles=60)


def test_pettingzoo_seed_test():
    seed_test(lambda: env(overrides=TINY, seed=1), num_cycles=60)


def _drive(e, seed: int, rng) -> float:
    """Random masked actions until every drone is done; returns the summed rewards."""
    e.reset(seed=seed)
    total = 0.0
    for _agent in e.agent_iter():
        obs, reward, term, trunc, _ = e.last()
        total += reward
        if term or trunc:
            e.step(None)
            continue
        assert obs["action_mask"].dtype == np.int8 and obs["action_mask"][-1] == 1
        e.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
    return total


@pytest.mark.parametrize("seed", [0, 1, 2, 5])
def test_random_masked_actions_give_the_cores_G(seed):
    e = raw_env(overrides=TINY, seed=seed, reward="individual")
    g_aec = _drive(e, seed, np.random.default_rng(seed))
    # Replay the same choices as open-loop plans through the scan rollout.
    n_clusters = e.n_clusters
    plans = [[c for c in e._routes[a] if c < n_clusters] for a in e.possible_agents]
    width = e.cfg.world.max_steps
    arr = jnp.asarray(plans_array(plans, len(plans), width))
    u = jnp.zeros((len(plans), width))
    episode = jax.jit(lambda p: rollout(plan_policy, p, e.params, u))(arr)
    assert g_aec == pytest.approx(float(episode.utility), abs=1e-6)
    assert 0.0 <= g_aec <= 1.0


def test_a_reset_builds_the_world_once_per_seed_and_compiles_it_once():
    # Every reset drew the world op by op (a dozen compilations, 0.5 s: trial 36).
    from uavmeta.env.core import make_env_params
    from uavmeta.env.pettingzoo import _world_builder
    from uavmeta.scenario import sample_layout, sample_realization, sample_task

    e = raw_env(overrides=TINY, seed=3)
    e.reset(seed=3)
    first = e.params
    e.reset()
    assert e.params is first  # fixed mode: the seed's one realization, kept
    e.reset(seed=4)
    assert e.params is not first
    r = raw_env(overrides=[*TINY, "tasks.mode=resample"], seed=3)
    r.reset(seed=3)
    before = r.params
    r.reset()
    assert not np.array_equal(np.asarray(before.delay), np.asarray(r.params.delay))
    assert _world_builder(r.cfg)._cache_size() == 1  # one program for every reset
    # the same world as drawn op by op: layout, then task, then realization 2
    key = jax.random.key(4)
    layout = sample_layout(jax.random.fold_in(key, 0), e.cfg.world)
    task = sample_task(jax.random.fold_in(key, 1), e.cfg)
    real = sample_realization(jax.random.fold_in(key, 2), layout, task, e.cfg)
    eager = make_env_params(layout, real, e.cfg)
    for name in ("flight_time", "request_time", "delay", "user_index", "n_countable"):
        np.testing.assert_allclose(
            np.asarray(getattr(e.params, name)), np.asarray(getattr(eager, name)), rtol=1e-5
        )


def test_team_rewards_and_rendering():
    e = raw_env(overrides=TINY, seed=4, reward="team", render_mode="rgb_array")
    e.reset(seed=4)
    seen_team = []
    rng = np.random.default_rng(0)
    for _agent in e.agent_iter():
        obs, reward, term, trunc, _ = e.last()
        if term or trunc:
            e.step(None)
            continue
        e.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
        seen_team.append(dict(e.rewards))
    # team mode: every drone still in the game sees the same reward at each step
    for rewards in seen_team:
        assert len(set(rewards.values())) <= 1
    image = e.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[-1] == 3
    assert image.std() > 0


def test_bad_arguments_are_refused():
    from uavmeta.config import ConfigError

    with pytest.raises(ValueError, match="reward"):
        raw_env(overrides=TINY, reward="selfish")
    with pytest.raises(ConfigError, match="world.n_drone"):
        raw_env(overrides=["world.n_drone=3"])
    # One string is one override, not one per character.
    assert raw_env(overrides="world.n_drones=2").possible_agents == ["drone_0", "drone_1"]
    with pytest.raises(TypeError, match="overrides"):
        raw_env(overrides=3)
    with pytest.raises(TypeError, match="overrides"):
        raw_env(overrides=["world.n_drones=2", 3])
    # A seed is an integer world in 0..2**32-1, here and in reset.
    for bad in (1.5, -1, 2**32, True, "1"):
        with pytest.raises(ValueError, match="seed"):
            raw_env(overrides=TINY, seed=bad)
    assert raw_env(overrides=TINY, seed=np.int64(2**32 - 1))._world_seed == 2**32 - 1
    e = env(overrides=TINY)
    with pytest.raises(ValueError, match="seed"):
        e.reset(seed=2.5)


def test_an_action_is_an_integer_and_none_is_for_the_dead_step():
    # A float from a continuous head or a bool from a mask must not pass as a cluster.
    e = raw_env(overrides=TINY, seed=7)
    e.reset(seed=7)
    first = e.agent_selection
    for bad in (2.5, "1", True, np.float32(1.0), np.array([1])):
        with pytest.raises(TypeError, match=r"an action of Discrete\(5\) is an integer"):
            e.step(bad)
    with pytest.raises(ValueError, match="still flying; None is for a terminated drone"):
        e.step(None)
    assert e.agent_selection == first  # nothing was applied
    legal = int(np.flatnonzero(e.observe(first)["action_mask"][:4])[0])
    e.step(np.int64(legal))
    assert e.agent_selection != first
    e.step(jnp.asarray(4, jnp.int32))  # a 0-d integer array, JAX's too: home
