"""No retracing when only data changes (realizations, tasks, uniforms, policy weights).

A Python side effect inside a jitted function runs once per trace, so a counter in the
traced function counts compilations (Equinox's ``assert_max_traces`` idea). Positive
controls (a new K, a new batch size) show the counter does see real retraces.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uavmeta.algos.train import seed_env, seed_keys
from uavmeta.config import load_config
from uavmeta.env.core import make_env_params, rollout
from uavmeta.env.policies import masked_categorical, plan_policy, random_feasible_policy
from uavmeta.scenario.layout import sample_layout
from uavmeta.scenario.tasks import sample_realization, sample_task

SMALL = ("world.n_drones=2", "world.n_clusters=3", "world.users_per_cluster=4")


def table_policy(params, view, mask, u):
    """Logits looked up by location: params [L, L] (a stand-in for a network)."""
    return masked_categorical(params[view.location], mask, u)


def counted(policy):
    """A jitted batched rollout over (params, env [B], uniforms [B]) and its trace count."""
    traces = []

    def batched(params, env, uniforms):
        traces.append(1)
        return jax.vmap(functools.partial(rollout, policy), in_axes=(None, 0, 0))(
            params, env, uniforms
        )

    return jax.jit(batched), traces


def env_batch(cfg, seeds):
    """EnvParams [B] of the seeds' worlds, drawn as training draws them (one program)."""
    return jax.jit(jax.vmap(lambda key: seed_env(key, cfg)[2]))(seed_keys(seeds))


def uniforms(key, batch, cfg):
    return jax.random.uniform(key, (batch, cfg.world.n_drones, cfg.world.max_steps))


def test_new_realization_uniforms_and_weights_do_not_retrace():
    cfg = load_config("paper", SMALL)
    n_loc = cfg.world.n_clusters + 1
    run, traces = counted(table_policy)
    w0 = jnp.zeros((n_loc, n_loc))
    env_a, env_b = env_batch(cfg, [0, 1, 2, 3]), env_batch(cfg, [4, 5, 6, 7])
    u_a, u_b = uniforms(jax.random.key(0), 4, cfg), uniforms(jax.random.key(1), 4, cfg)
    ep_a = run(w0, env_a, u_a)
    assert len(traces) == 1
    ep_b = run(w0, env_b, u_a)  # another realization, same shapes
    run(w0, env_a, u_b)  # other uniforms
    w1 = jax.random.normal(jax.random.key(2), (n_loc, n_loc))
    ep_w = run(w1, env_a, u_a)  # other policy weights
    jax.block_until_ready(ep_w)
    assert len(traces) == 1
    # The data did reach the computation (so "no retrace" is not "no effect").
    assert not np.array_equal(np.asarray(ep_a.arrival), np.asarray(ep_b.arrival))
    assert not np.array_equal(np.asarray(ep_a.logp), np.asarray(ep_w.logp))
    # Positive controls: a new batch size or a new K (static) must retrace.
    run(w0, env_batch(cfg, [0, 1]), u_a[:2])
    assert len(traces) == 2
    cfg_k = load_config("paper", (*SMALL, "world.max_steps=5"))
    run(w0, env_batch(cfg_k, [0, 1]), uniforms(jax.random.key(0), 2, cfg_k))
    assert len(traces) == 3


@pytest.mark.slow  # the first test covers the default suite; these add other policies and modes
def test_new_plans_and_random_policy_do_not_retrace():
    cfg = load_config("paper", SMALL)
    env = env_batch(cfg, [0, 1, 2])
    u = uniforms(jax.random.key(0), 3, cfg)
    run, traces = counted(plan_policy)
    run(jnp.zeros((2, 8), jnp.int32), env, u)
    ep = run(
        jnp.array([[1, 2, 0, -1, -1, -1, -1, -1], [2, 2, -1, -1, -1, -1, -1, -1]], jnp.int32),
        env,
        u,
    )
    assert len(traces) == 1
    assert int(ep.action[0, 0, 0]) in (1, 3)  # planned cluster 1, or home if masked
    run_r, traces_r = counted(random_feasible_policy)
    run_r(None, env, u)
    run_r(None, env_batch(cfg, [7, 8, 9]), uniforms(jax.random.key(3), 3, cfg))
    assert len(traces_r) == 1


@pytest.mark.slow  # the first test covers the default suite; these add other policies and modes
def test_resample_mode_with_new_keys_does_not_retrace():
    # Realizations (and their channel draws) sampled inside the jitted function.
    cfg = load_config("paper", SMALL)
    layout = sample_layout(jax.random.key(0), cfg.world)
    task = sample_task(jax.random.key(1), cfg)
    traces = []

    @jax.jit
    def episode(key):
        traces.append(1)
        k_z, k_u = jax.random.split(key)
        env = make_env_params(layout, sample_realization(k_z, layout, task, cfg), cfg)
        u = jax.random.uniform(k_u, (cfg.world.n_drones, cfg.world.max_steps))
        return rollout(random_feasible_policy, None, env, u)

    g = [float(episode(jax.random.key(s)).utility) for s in range(4)]
    assert len(traces) == 1
    assert all(0.0 <= x <= 1.0 for x in g)
    arrivals = {tuple(np.asarray(episode(jax.random.key(s)).arrival).ravel()) for s in range(4)}
    assert len(arrivals) > 1  # the keys did change the episodes
    assert len(traces) == 1
