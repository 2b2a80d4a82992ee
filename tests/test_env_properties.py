"""Invariants of docs/model.md section 4, checked by hypothesis on both engines.

Each example is a random small world (`_instances.random_instance`, seeded by
hypothesis) in one of two fixed shapes, so the jitted core compiles once per shape;
the policy is either the world's open-loop plans or the random feasible policy with
arbitrary uniforms drawn by hypothesis (not the grid of the comparison tests).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import _instances as gen
from uavmeta.env.core import episode_to_dict, instance_env_params, plans_array, rollout
from uavmeta.env.reference import (
    outcome_to_dict,
    plan_decider,
    simulate,
    time_tolerance,
    uniform_feasible_decider,
)

SHAPES = ((3, 4, 5, 3), (2, 2, 6, 4))  # (N, C, K, M)
PROPERTY = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@functools.cache
def _jitted():
    return jax.jit(functools.partial(rollout, gen.plan_or_random_policy))


@st.composite
def episodes(draw):
    n, c, k, m = draw(st.sampled_from(SHAPES))
    seed = draw(st.integers(0, 2**32 - 1))
    inst = gen.random_instance(np.random.default_rng(seed), n, c, k, m)
    use_plan = draw(st.booleans())
    u = draw(
        st.lists(st.floats(0.0, 1.0, exclude_max=True, width=32), min_size=n * k, max_size=n * k)
    )
    return inst, use_plan, np.asarray(u, np.float64).reshape(n, k)


def _run_core(inst, use_plan, uniforms):
    env = instance_env_params(inst, jnp.float32)
    plans = jnp.asarray(plans_array(inst.plans, inst.n_drones, inst.max_steps + 2))
    ep = _jitted()((plans, jnp.asarray(use_plan)), env, jnp.asarray(uniforms, jnp.float32))
    return jax.tree.map(np.asarray, ep), jax.tree.map(np.asarray, env)


def _run_reference(inst, use_plan, uniforms):
    decide = plan_decider(inst.plans) if use_plan else uniform_feasible_decider(uniforms.tolist())
    return simulate(inst, decide)


def _check_outcome_doc(doc, inst, slack_time=0.0):
    """Invariants readable from an outcome document (either engine)."""
    big_t = inst.mission_time
    tol = time_tolerance(big_t)
    countable = inst.active & (inst.request_time <= big_t)
    n_countable = int(countable.sum())
    seen = []
    for d in doc["drones"]:
        assert d["home"] <= big_t + tol  # every drone home by T
        assert len(d["visits"]) <= inst.max_steps - 1
        prev = 0.0
        for v in d["visits"]:
            assert v["arrival"] >= prev - slack_time  # time runs forward
            assert v["hover"] >= 0.0
            prev = v["arrival"] + v["hover"]
            for u in v["served"]:
                assert inst.user_cluster[u] == v["cluster"]  # served where it stands
                assert countable[u]  # active and requesting within the mission
                assert inst.request_time[u] <= v["arrival"] + slack_time  # not before t_u
            seen.extend(v["served"])
        assert d["home"] >= prev - slack_time
    assert len(seen) == len(set(seen))  # no user served twice
    g, r = doc["G"], doc["r"]
    assert 0.0 <= g <= 1.0 + 1e-6
    assert abs(sum(r) - g) <= 1e-5
    assert len(r) == inst.max_steps
    assert abs(g - len(seen) / max(1, n_countable)) <= 1e-5


@PROPERTY
@given(episodes())
def test_core_invariants(case):
    inst, use_plan, uniforms = case
    ep, env = _run_core(inst, use_plan, uniforms)
    n_c = inst.n_clusters
    valid = ep.valid
    # A masked action is never taken, returning home is always allowed, and after
    # K - 1 flights only home is.
    taken = np.take_along_axis(ep.mask, ep.action[..., None], axis=-1)[..., 0]
    assert np.all(taken[valid])
    assert np.all(ep.mask[valid][:, n_c])
    assert not ep.mask[:, -1, :n_c][valid[:, -1]].any()
    # Each drone's decisions are a prefix of its K slots and end with a flight home.
    for n in range(inst.n_drones):
        k = int(valid[n].sum())
        assert 1 <= k and valid[n, :k].all()
        assert ep.action[n, k - 1] == n_c
        assert np.all(ep.action[n, : k - 1] < n_c)
    # Served users: each at most once (served_by holds one flight code), served by a
    # flight that arrived no earlier than its request time, in the core's own numbers.
    served = ep.served_by >= 0
    assert np.all(np.isfinite(env.request_time[served]))  # countable users only
    codes = ep.served_by[served]
    drone, step = codes // inst.max_steps, codes % inst.max_steps
    assert np.all(env.request_time[served] <= ep.arrival[drone, step])
    counts = np.bincount(codes, minlength=inst.n_drones * inst.max_steps)
    assert np.array_equal(counts.reshape(ep.n_served.shape), ep.n_served)
    # Rewards: mu = n_served / max(1, A), r_k = sum_n mu, G = sum_k r_k in [0, 1].
    a = max(1.0, float(env.n_countable))
    np.testing.assert_allclose(ep.mu, ep.n_served / a, rtol=1e-6)
    np.testing.assert_allclose(ep.reward, ep.mu.sum(axis=0), atol=1e-6)
    assert abs(float(ep.reward.sum()) - float(ep.utility)) <= 1e-6
    assert 0.0 <= float(ep.utility) <= 1.0 + 1e-6
    # Every drone lands by T (+ tolerance), after its last departure.
    assert np.all(ep.home_time <= inst.mission_time + time_tolerance(inst.mission_time))
    _check_outcome_doc(episode_to_dict(ep, env), inst, slack_time=1e-3)


@PROPERTY
@given(episodes())
def test_reference_invariants(case):
    inst, use_plan, uniforms = case
    outcome = _run_reference(inst, use_plan, uniforms)
    for d in outcome.drones:
        assert d.decisions[-1].action == inst.n_clusters
        for dec in d.decisions:
            assert dec.mask[dec.action]  # a masked action is never taken
            assert dec.mask[-1]
            if dec.flights >= inst.max_steps - 1:
                assert not any(dec.mask[:-1])
    _check_outcome_doc(outcome_to_dict(outcome), inst)


@PROPERTY
@given(episodes())
def test_random_policy_goes_home_only_when_nothing_is_allowed(case):
    inst, _, uniforms = case
    ep, _ = _run_core(inst, False, uniforms)
    n_c = inst.n_clusters
    any_cluster = ep.mask[..., :n_c].any(axis=-1)
    went_home = ep.action == n_c
    assert not np.any(ep.valid & any_cluster & went_home)
