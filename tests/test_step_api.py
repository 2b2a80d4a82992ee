"""The Gymnax-style `reset` / `step` API against the scan rollout.

Driving `step` with the actions a policy picks gives the rollout's episode exactly
(every decision's drone, location, departure, mask and action, every flight's users
served, the served table, the landing times, G) on the engine-comparison worlds of
`_instances` (8 shape buckets, N 1..4, C 1..5, K 1..6), under both the open-loop plans
and the random feasible policy. The rest pins the API's contract: event order,
masked and out-of-range actions, rewards, done, jit and vmap.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import _instances as gen
from uavmeta.env import (
    DroneView,
    drone_state,
    instance_env_params,
    plans_array,
    reset,
    step,
)
from uavmeta.env.reference import plan_decider, simulate

PER_BUCKET = 60  # 8 buckets x 60 worlds x 2 policies = 960 episodes
KEY = jax.random.key(0)
jitted_step = jax.jit(step)  # one compilation per world shape, shared by the tests


def _drive(policy, policy_params, env, uniforms):
    """One episode through `step`, the policy choosing; N * K + 1 steps (the last ones
    after done must change nothing). Returns per-step records, each [S, ...]."""
    n_drones, n_steps = uniforms.shape
    obs, state = reset(KEY, env)

    def one(carry, _):
        obs, state, done = carry
        drone = jnp.minimum(obs["drone"], n_drones - 1)
        view = DroneView(drone, obs["location"], obs["departure"], obs["flights"], obs["visited"])
        u = uniforms[drone, jnp.minimum(obs["flights"], n_steps - 1)]
        action, _ = policy(policy_params, view, obs["action_mask"], u)
        obs_next, state_next, reward, done_next, info = step(KEY, state, action, env)
        record = {
            "acting": ~done,
            "drone": obs["drone"],
            "flights": obs["flights"],
            "location": obs["location"],
            "departure": obs["departure"],
            "mask": obs["action_mask"],
            "action": state_next.target[drone],
            "reward": reward,
            "n_served": info["n_served"],
            "next_drone": info["drone"],
            "next_flights": info["flights"],
            "time": info["time"],
            "done": done_next,
        }
        return (obs_next, state_next, done_next), record

    start = (obs, state, jnp.asarray(False))
    (_, state, _), records = jax.lax.scan(one, start, None, length=n_drones * n_steps + 1)
    return state, records


@functools.cache
def _batched_drive():
    return jax.jit(jax.vmap(functools.partial(_drive, gen.plan_or_random_policy)))


def _episode_from_steps(records, n_drones, n_steps, n_clusters):
    """The rollout's per-(drone, decision) arrays rebuilt from one episode's step records."""
    out = {
        "valid": np.zeros((n_drones, n_steps), bool),
        "location": np.full((n_drones, n_steps), n_clusters, np.int32),
        "departure": np.zeros((n_drones, n_steps), records["departure"].dtype),
        "mask": np.zeros((n_drones, n_steps, n_clusters + 1), bool),
        "action": np.full((n_drones, n_steps), n_clusters, np.int32),
        "n_served": np.zeros((n_drones, n_steps), np.int32),
    }
    for s in np.flatnonzero(records["acting"]):
        n, k = int(records["drone"][s]), int(records["flights"][s])
        assert not out["valid"][n, k], "a decision was asked twice"
        out["valid"][n, k] = True
        out["location"][n, k] = records["location"][s]
        out["departure"][n, k] = records["departure"][s]
        out["mask"][n, k] = records["mask"][s]
        out["action"][n, k] = records["action"][s]
        served = records["n_served"][s]
        for m in np.flatnonzero(served):  # earned on the arrival that ends flight k' - 1
            assert m == records["next_drone"][s], "service by a drone that does not act next"
            out["n_served"][m, int(records["next_flights"][s]) - 1] += served[m]
    return out


# Two shape buckets (the smallest and the largest) by default; all eight
# with ``pytest -m slow``: each bucket compiles anew.
DEFAULT_BUCKETS = (0, len(gen.BUCKETS) - 1)


@pytest.mark.parametrize(
    "bucket",
    [
        b if i in DEFAULT_BUCKETS else pytest.param(b, marks=pytest.mark.slow)
        for i, b in enumerate(gen.BUCKETS)
    ],
)
def test_driving_step_gives_the_rollout_episode(bucket):
    cases = gen.make_cases(bucket, PER_BUCKET)
    insts = [c.inst for c in cases]
    n, c, k, _ = bucket
    env = gen.stack_env_params(insts, jnp.float32)
    plans = jnp.asarray(np.stack([plans_array(i.plans, n, k + 2) for i in insts]))
    uniforms = jnp.asarray(np.stack([x.uniforms for x in cases]), jnp.float32)
    for use_plan in (True, False):
        flag = jnp.full((len(cases),), use_plan)
        ep, _ = gen.run_core(cases, jnp.float32, use_plan)
        state, rec = jax.tree.map(np.asarray, _batched_drive()((plans, flag), env, uniforms))
        for i in range(len(cases)):
            r = gen.index_tree(rec, i)
            got = _episode_from_steps(r, n, k, c)
            where = f"bucket {bucket} plans={use_plan} seed {cases[i].seed}"
            for name, want in got.items():
                np.testing.assert_array_equal(want, getattr(ep, name)[i], err_msg=f"{where} {name}")
            np.testing.assert_array_equal(state.served_by[i], ep.served_by[i], err_msg=where)
            np.testing.assert_array_equal(state.home_time[i], ep.home_time[i], err_msg=where)
            assert abs(r["reward"].sum() - ep.utility[i]) <= 1e-6, where
            # Done exactly when the decisions run out; the steps after it change nothing.
            last = int(r["acting"].sum())
            assert r["done"][last - 1] and not r["done"][: last - 1].any(), where
            assert not r["reward"][last:].any() and not r["n_served"][last:].any(), where
            # Event order: drones 0..N-1 decide at time 0 first, and time never runs back.
            assert list(r["drone"][:n]) == list(range(n)), where
            assert not r["departure"][:n].any(), where
            assert np.all(np.diff(r["time"][:last]) >= 0), where


def _tiny_world():
    return gen.make_cases((2, 4, 5, 3), 1, base_seed=7)[0].inst


def test_masked_and_out_of_range_actions_send_the_drone_home():
    inst = _tiny_world()
    env = instance_env_params(inst)
    n_c = inst.n_clusters
    jstep = jitted_step
    for bad in (-1, n_c + 1, 10**6):
        obs, state = reset(KEY, env)
        _, state, reward, done, info = jstep(KEY, state, bad, env)
        assert int(state.target[0]) == n_c and float(state.arrival[0]) == 0.0
        assert int(info["drone"]) == 1 and not bool(done) and not reward.any()
    # The cluster a drone is at is masked: picking it sends the drone home.
    obs, state = reset(KEY, env)
    reachable = int(np.flatnonzero(np.asarray(obs["action_mask"][:n_c]))[0])
    obs, state, *_ = jstep(KEY, state, reachable, env)  # drone 0 flies there
    obs, state, *_ = jstep(KEY, state, n_c, env)  # drone 1 stays home
    assert int(obs["drone"]) == 0 and int(obs["location"]) == reachable
    assert not bool(obs["action_mask"][reachable])
    departure = float(obs["departure"])
    obs, state, _, done, _ = jstep(KEY, state, reachable, env)
    assert int(state.target[0]) == n_c  # home, landed within the same step
    assert float(state.home_time[0]) == pytest.approx(
        departure + float(env.flight_time[reachable, n_c])
    )
    assert bool(done) and int(obs["drone"]) == inst.n_drones
    assert not np.asarray(obs["action_mask"][:n_c]).any() and bool(obs["action_mask"][n_c])
    # A float action (probabilities, a forgotten argmax) is refused, not truncated.
    obs, state = reset(KEY, env)
    with pytest.raises(TypeError, match="action: expected an integer.*got float32"):
        jstep(KEY, state, np.float32(1.7), env)
    # A config or an instance where the EnvParams belong is named, not an attribute.
    with pytest.raises(TypeError, match="params: expected an EnvParams .* got Instance"):
        reset(KEY, inst)
    with pytest.raises(TypeError, match="params: expected an EnvParams .* got dict"):
        jstep(KEY, state, 1, {"delay": env.delay})


def test_observation_is_the_drone_state_and_the_mask():
    inst = _tiny_world()
    env = instance_env_params(inst)
    obs, state = reset(KEY, env)
    n_c, big_k = inst.n_clusters, inst.max_steps
    assert obs["observation"].shape == (n_c + 3,) and obs["action_mask"].dtype == bool
    # At O at time 0: one_hot(C), tau / T = 1, k / K = 0.
    np.testing.assert_array_equal(obs["observation"], np.eye(n_c + 1)[n_c].tolist() + [1.0, 0.0])
    # After a flight, the state reads the new location, time left and k.
    target = int(np.flatnonzero(np.asarray(obs["action_mask"][:n_c]))[0])
    for _ in range(inst.n_drones):
        obs, state, *_ = jitted_step(KEY, state, target, env)
    want = drone_state(obs["location"], obs["departure"], 1, env.mission_time, n_c + 1, big_k)
    assert int(obs["flights"]) == 1 and int(obs["location"]) == target
    np.testing.assert_allclose(obs["observation"], want)
    assert float(obs["observation"][n_c + 2]) == pytest.approx(1 / big_k)
    # What a step-API or PettingZoo policy sees is, bit for bit, what the library's
    # learners are trained on.
    from uavmeta.algos.networks import NetSpec
    from uavmeta.algos.networks import drone_state as network_input

    spec = NetSpec(inst.n_drones, n_c + 1, (8,), (8,), "tanh", "orthogonal", 0.01, 1.0, 4, 4, big_k)
    learners = network_input(obs["location"], obs["departure"], 1, env.mission_time, spec)
    np.testing.assert_array_equal(obs["observation"], learners)


def test_python_loop_matches_the_reference():
    """The docs' loop, step by step from Python (jitted step), on a world with plans."""
    inst = _tiny_world()
    env = instance_env_params(inst)
    plans = inst.plans
    jstep = jitted_step
    obs, state = jax.jit(reset)(KEY, env)
    done, g, per_drone = False, 0.0, np.zeros(inst.n_drones)
    while not done:
        n, k = int(obs["drone"]), int(obs["flights"])
        action = plans[n][k] if k < len(plans[n]) else inst.n_clusters
        obs, state, reward, done, info = jstep(KEY, state, action, env)
        g += float(reward.sum())
        per_drone += np.asarray(reward)
    want = simulate(inst, plan_decider(plans))
    assert g == pytest.approx(want.utility, abs=1e-5)
    np.testing.assert_allclose(per_drone, [sum(d.mu) for d in want.drones], atol=1e-5)


def test_reset_and_step_vmap_over_worlds():
    cases = gen.make_cases((2, 4, 5, 3), 6, base_seed=3)
    insts = [c.inst for c in cases]
    env = gen.stack_env_params(insts, jnp.float32)
    keys = jax.random.split(KEY, len(insts))
    obs, state = jax.jit(jax.vmap(reset))(keys, env)
    assert obs["action_mask"].shape == (6, insts[0].n_clusters + 1)
    batched_step = jax.jit(jax.vmap(step))
    home = jnp.full((6,), insts[0].n_clusters)
    for _ in range(insts[0].n_drones):  # every drone stays home
        obs, state, reward, done, info = batched_step(keys, state, home, env)
    assert np.asarray(done).all() and not np.asarray(reward).any()
    np.testing.assert_array_equal(state.home_time, 0.0)
