"""The jitted core against the plain-Python reference on >= 1000 random small worlds.

Instances come from `_instances.make_cases`: 8 shape buckets (N 1..4, C 1..5, K 1..6),
130 worlds each, every world run twice (its open-loop plans through `plan_policy`, and
`random_feasible_policy` with the uniforms that `uniform_feasible_decider` gets). Each
bucket is one jitted ``vmap(rollout)`` call.

- float32 (this process, the default): identical visits, served sets, masks and
  actions, G and r to 1e-5, times to 1e-2 s, on every episode whose decisions all sit
  clear of float32 precision (`_instances.analyse`); those must be >= 90 % of all.
- float64 (the core runs in a subprocess with JAX_ENABLE_X64=1, since x64 is
  process-global): every episode, times and G to 1e-6. The subprocess re-runs this very
  file with ``-k x64``: it runs the core only and leaves its episodes (and the float64
  env leaves) in a .npz file; this process compares them with the reference runs it
  already holds (the plain-Python reference is float64 anyway), and the
  float32-vs-float64 test reads the same file.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import _instances as gen
from _subproc import run_pytest
from uavmeta.env.core import instance_env_params, rollout
from uavmeta.env.policies import plan_policy
from uavmeta.env.reference import plan_decider, simulate
from uavmeta.scenario.instance import Instance

X64 = bool(jax.config.read("jax_enable_x64"))
PER_BUCKET = 130  # 8 buckets x 130 = 1040 worlds, 2080 episodes per precision
F64_OUT = "UAVMETA_TEST_F64_OUT"  # where the x64 subprocess writes its episodes
FIELDS = (
    "action",
    "valid",
    "mask",
    "n_served",
    "served_by",
    "arrival",
    "hover",
    "departure",
    "home_time",
    "utility",
    "reward",
)
POLICIES = (True, False)  # use_plan: plan_policy, random_feasible_policy

only_f32 = pytest.mark.skipif(X64, reason="float32 checks run in the default (x32) process")
only_x64 = pytest.mark.skipif(not X64, reason="runs in the JAX_ENABLE_X64=1 subprocess")


@functools.cache
def cases() -> dict:
    return {b: gen.make_cases(b, PER_BUCKET) for b in gen.BUCKETS}


@functools.cache
def reference_runs() -> dict:
    """(bucket, use_plan) -> list of (outcome, situations, float32 margin)."""
    out = {}
    for b, cs in cases().items():
        for use_plan in POLICIES:
            rows = []
            for c in cs:
                outcome = gen.run_reference(c, use_plan)
                found, margin = gen.analyse(c.inst, outcome, use_plan)
                rows.append((outcome, found, margin))
            out[b, use_plan] = rows
    return out


@functools.cache
def core_runs(dtype) -> dict:
    """(bucket, use_plan) -> (episode numpy tree [B, ...], env numpy tree [B, ...])."""
    return {(b, p): gen.run_core(cs, dtype, p) for b, cs in cases().items() for p in POLICIES}


def _mismatches(runs, time_atol, g_atol, robust_only):
    """Mismatches of `runs` (as `core_runs` gives them) against the reference runs."""
    bad, compared = [], 0
    for key, (ep, env) in runs.items():
        for i, (outcome, _, margin) in enumerate(reference_runs()[key]):
            if robust_only and margin < 1.0:
                continue
            compared += 1
            diff = gen.compare(
                gen.index_tree(ep, i),
                gen.index_tree(env, i),
                outcome,
                time_atol=time_atol,
                g_atol=g_atol,
            )
            if diff:
                seed = cases()[key[0]][i].seed
                bad.append(f"bucket {key[0]} plans={key[1]} seed {seed}: {diff[:3]}")
    return bad, compared


# ----------------------------------------------------------------------------- coverage


def test_generated_set_covers_every_situation():
    n_worlds = sum(len(cs) for cs in cases().values())
    assert n_worlds >= 1000
    counts = {p: collections.Counter() for p in POLICIES}
    for (_, use_plan), rows in reference_runs().items():
        for _, found, _ in rows:
            counts[use_plan].update(found)
    total = counts[True] + counts[False]
    missing = {s: total[s] for s in gen.SITUATIONS if total[s] < 20}
    assert not missing, f"situations too rare in the generated set: {missing}"
    # The plan-only situations must come from plan runs, and both policies must see
    # the hard cases on their own.
    for s in ("cut_by_mask", "cut_by_k", "cut_current"):
        assert counts[True][s] >= 20, s
    for s in ("equal_arrival_same_cluster", "partial_service", "revisit", "hover"):
        assert counts[True][s] >= 20 and counts[False][s] >= 20, s
    # Empty plans exist (a drone that stays home), and shapes span the brief's ranges.
    assert any(p == () for cs in cases().values() for c in cs for p in c.inst.plans)
    shapes = set(gen.BUCKETS)
    assert {n for n, _, _, _ in shapes} == {1, 2, 3, 4}
    assert {c for _, c, _, _ in shapes} == {1, 2, 3, 4, 5}
    assert min(k for _, _, k, _ in shapes) == 1 and max(k for _, _, k, _ in shapes) == 6


# ----------------------------------------------------------------------------- float32


@only_f32
def test_float32_core_matches_reference():
    bad, compared = _mismatches(
        core_runs(jnp.float32), time_atol=1e-2, g_atol=1e-5, robust_only=True
    )
    total = sum(len(r) for r in reference_runs().values())
    assert compared >= 0.9 * total, f"only {compared}/{total} episodes clear of float32 noise"
    assert not bad, f"{len(bad)} of {compared} episodes differ:\n" + "\n".join(bad[:10])


@only_f32
def test_batched_env_build_equals_instance_env_params():
    # The tests build EnvParams with a vmapped env_params_from_arrays; the public
    # per-instance conversion must give the same leaves.
    for (b, use_plan), (_, batched) in core_runs(jnp.float32).items():
        if not use_plan:
            continue
        for i, c in enumerate(cases()[b][:3]):
            one = instance_env_params(c.inst, jnp.float32)
            for name, x in vars(one).items():
                y = getattr(batched, name)
                if isinstance(x, int):
                    assert x == y, (b, name)
                else:
                    np.testing.assert_allclose(
                        np.asarray(x), np.asarray(y[i]), rtol=1e-6, err_msg=f"{b} {name}"
                    )


# ----------------------------------------------------------------------------- float64


ENV_PREFIX = "env|"  # npz keys of the float64 env leaves: env|bucket|policy|field


@only_x64
def test_x64_float64_core_runs():
    """(subprocess) The float64 core on every case; its episodes (every field, and the
    derived ones of FIELDS) and env leaves go to the .npz file that
    `test_float64_core_matches_reference` compares with the reference."""
    arrays = {}
    for (b, p), (ep, env) in core_runs(jnp.float64).items():
        assert ep.arrival.dtype == np.float64 and env.delay.dtype == np.float64
        for f in {*_fields(ep), *FIELDS}:
            arrays[f"{b}|{p}|{f}"] = np.asarray(getattr(ep, f))
        for f in _fields(env):
            arrays[f"{ENV_PREFIX}{b}|{p}|{f}"] = np.asarray(getattr(env, f))
    np.savez(os.environ[F64_OUT], **arrays)


def _fields(tree) -> list[str]:
    return [f.name for f in dataclasses.fields(tree)]


def float64_core_runs(path) -> dict:
    """The subprocess's float64 core runs, rebuilt as trees like `core_runs`' ones."""
    out = {}
    with np.load(path) as z:
        for (b, p), (ep32, env32) in core_runs(jnp.float32).items():
            out[b, p] = (
                _rebuild(ep32, z, f"{b}|{p}|"),
                _rebuild(env32, z, f"{ENV_PREFIX}{b}|{p}|"),
            )
    return out


def _rebuild(like, z, prefix: str):
    """`like` with every field read from `z[prefix + name]` (static ints as ints)."""
    vals = {f: z[prefix + f] for f in _fields(like)}
    vals = {f: (v.item() if v.ndim == 0 and v.dtype.kind == "i" else v) for f, v in vals.items()}
    return dataclasses.replace(like, **vals)


@pytest.fixture(scope="module")
def float64_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("x64") / "episodes.npz"
    env = dict(os.environ, JAX_ENABLE_X64="1", **{F64_OUT: str(out)})
    proc = run_pytest(__file__, "x64", env, timeout=600)
    return proc, out


@only_f32
def test_float64_core_matches_reference(float64_run):
    proc, out = float64_run
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "1 passed" in proc.stdout, proc.stdout[-2000:]
    assert out.is_file()
    runs = float64_core_runs(out)
    bad, compared = _mismatches(runs, time_atol=1e-6, g_atol=1e-6, robust_only=False)
    assert compared == sum(len(r) for r in reference_runs().values())
    assert not bad, f"{len(bad)} of {compared} episodes differ:\n" + "\n".join(bad[:10])


@only_f32
def test_float32_and_float64_core_agree(float64_run):
    proc, out = float64_run
    assert proc.returncode == 0 and out.is_file(), proc.stdout[-2000:]
    f64 = np.load(out)
    compared = 0
    for (b, p), (ep, _) in core_runs(jnp.float32).items():
        robust = np.array([m >= 1.0 for _, _, m in reference_runs()[b, p]])
        compared += int(robust.sum())
        for f in FIELDS:
            lo, hi = getattr(ep, f)[robust], f64[f"{b}|{p}|{f}"][robust]
            if f in ("arrival", "hover", "departure", "home_time"):
                np.testing.assert_allclose(lo, hi, atol=1e-2, err_msg=f"{b} {p} {f}")
            elif f in ("utility", "reward"):
                np.testing.assert_allclose(lo, hi, atol=1e-5, err_msg=f"{b} {p} {f}")
            else:
                np.testing.assert_array_equal(lo, hi, err_msg=f"{b} {p} {f}")
    assert compared >= 1800


# ----------------------------------------------------------------------------- by hand


# Cluster A at (300, 400) m, 500 m from O; cluster B at (150, 200) m, halfway between O
# and A: 250 m from each. With V = 10 m/s: O-A 50 s, O-B 25 s, A-B 25 s (all exact in
# float32, and flight(A, B) + flight(B, O) = flight(A, O) exactly).
CLUSTERS_AB = np.array([[300.0, 400.0], [150.0, 200.0]])


def _world(big_t, users, plans, max_steps, n_drones=2, clusters=CLUSTERS_AB[:1]) -> Instance:
    """V = 10 m/s, d_r = 50 m (pass time 2 * 50 / 10 = 10 s). users: (active, t_u,
    [D_u0, D_u1, ...]) or (active, t_u, [D...], cluster) (default cluster 0), with
    b = 1e9 bits and rate = b / D."""
    n_u = len(users)
    delays = np.array([u[2] for u in users], float).reshape(n_u, n_drones)
    where = np.array([u[3] if len(u) > 3 else 0 for u in users], int)
    return Instance(
        mission_time=big_t,
        max_steps=max_steps,
        speed=10.0,
        service_radius=50.0,
        origin=np.zeros(2),
        clusters=np.asarray(clusters, float),
        altitudes=200.0 + 20.0 * np.arange(n_drones),
        user_cluster=where,
        user_xy=np.asarray(clusters, float)[where],
        active=np.array([u[0] for u in users]),
        request_time=np.array([u[1] for u in users], float),
        bits=np.full(n_u, 1e9),
        rate=1e9 / delays,
        plans=plans,
    )


def _both_engines(inst: Instance):
    ref = simulate(inst, plan_decider(inst.plans))
    env = instance_env_params(inst, jnp.float32)
    plans = jnp.asarray(gen_plans(inst))
    ep = jax.jit(functools.partial(rollout, plan_policy))(
        plans, env, jnp.full((inst.n_drones, inst.max_steps), 0.5)
    )
    from uavmeta.env.core import episode_to_dict
    from uavmeta.env.reference import outcome_to_dict

    return outcome_to_dict(ref), episode_to_dict(ep, env)


def _assert_close(got, want, atol=1e-4, where="outcome"):
    """Nested dicts and lists equal, numbers to `atol`."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and got.keys() == want.keys(), where
        for k in want:
            _assert_close(got[k], want[k], atol, f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), (where, got, want)
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _assert_close(g, w, atol, f"{where}[{i}]")
    else:
        assert got == pytest.approx(want, abs=atol), (where, got, want)


def gen_plans(inst):
    from uavmeta.env.core import plans_array

    return plans_array(inst.plans, inst.n_drones, inst.max_steps + 1)


def test_hand_worked_tie_hover_revisit_and_refused_repick():
    # T = 1000 s, K = 4, clusters A (0) and B (1) as in CLUSTERS_AB. Users (active, t_u,
    # D for drones 0 and 1, cluster):
    #   u0 (yes, 0, 30/30, A), u1 (yes, 40, 70/70, A), u2 (yes, 60, 5/5, A),
    #   u3 inactive (t 0, A), u4 requests at 1100 > T (A), u5 (yes, 0, 5/5, B).
    #   A = 4 countable users (u0, u1, u2, u5).
    # Drone 0 plans [A, B, A], drone 1 plans [A, A]: both arrive at A at 50 s (a tie;
    # drone 0 first).
    #   drone 0 at A, 50: P = {u0, u1}, D* = max(30, 70) - 10 = 60, S = 1000 - 50 - 50 =
    #     900, D* <= S: serve both, hover 60, depart 110 for B (arrive 135).
    #   drone 1 at A, 50: nothing pending (u2 requests at 60), hover 0. Its plan names A
    #     again, the cluster it is at: the mask refuses it (mask [F, T, T]), so it flies
    #     home, landing at 50 + 50 = 100.
    #   drone 0 at B, 135: P = {u5}, D* = max(0, 5 - 10) = 0: serve u5, depart 135 for A
    #     (a revisit after another cluster is allowed), arrive 160: P = {u2}, serve it.
    #     Three flights made = K - 1: home at 160 + 50 = 210.
    # mu: drone 0 [2/4, 1/4, 1/4, 0], drone 1 zeros; r = [1/2, 1/4, 1/4, 0], G = 1.
    users = [
        (True, 0.0, [30, 30], 0),
        (True, 40.0, [70, 70], 0),
        (True, 60.0, [5, 5], 0),
        (False, 0.0, [1, 1], 0),
        (True, 1100.0, [1, 1], 0),
        (True, 0.0, [5, 5], 1),
    ]
    inst = _world(1000.0, users, ((0, 1, 0), (0, 0)), max_steps=4, clusters=CLUSTERS_AB)
    want = {
        "G": 1.0,
        "r": [0.5, 0.25, 0.25, 0.0],
        "drones": [
            {
                "visits": [
                    {"cluster": 0, "arrival": 50.0, "hover": 60.0, "served": [0, 1]},
                    {"cluster": 1, "arrival": 135.0, "hover": 0.0, "served": [5]},
                    {"cluster": 0, "arrival": 160.0, "hover": 0.0, "served": [2]},
                ],
                "home": 210.0,
            },
            {
                "visits": [{"cluster": 0, "arrival": 50.0, "hover": 0.0, "served": []}],
                "home": 100.0,
            },
        ],
    }
    for got in _both_engines(inst):
        _assert_close(got, want)
    ref = simulate(inst, plan_decider(inst.plans))
    assert ref.drones[1].decisions[1].mask == [False, True, True]
    assert ref.drones[0].decisions[1].mask == [False, True, True]
    assert ref.drones[0].decisions[2].mask == [True, False, True]


def test_hand_worked_partial_service_and_tolerance():
    # T = 200 s, K = 3, one drone with plan [A, B, A] (longer than K - 1 = 2), clusters
    # as in CLUSTERS_AB. Users of A: D = 50, 150, 300 s; of B: D = 5 s; all request at 0.
    # Pass time 10 s; A = 4 countable users.
    #   arrival at A, 50: S = 200 - 50 - 50 = 100, D* = 300 - 10 = 290 > S: hover S = 100
    #     and serve only D <= 100 + 10 = 110, i.e. u0; depart 150.
    #   decision 1 at 150: B needs 150 + 25 + 25 = 200 <= T (+ tol): allowed at the edge
    #     (A is refused: the drone is there).
    #   arrival at B, 175: S = max(0, 200 - 175 - 25) = 0, D* = max(0, 5 - 10) = 0 <= S:
    #     serve u3, hover 0. flights = 2 = K - 1: only home is allowed, the third plan
    #     entry is cut. Home at 175 + 25 = 200 = T.
    # r = [1/4, 1/4, 0], G = 1/2.
    users = [
        (True, 0.0, [50], 0),
        (True, 0.0, [150], 0),
        (True, 0.0, [300], 0),
        (True, 0.0, [5], 1),
    ]
    inst = _world(200.0, users, ((0, 1, 0),), max_steps=3, n_drones=1, clusters=CLUSTERS_AB)
    want = {
        "G": 0.5,
        "r": [0.25, 0.25, 0.0],
        "drones": [
            {
                "visits": [
                    {"cluster": 0, "arrival": 50.0, "hover": 100.0, "served": [0]},
                    {"cluster": 1, "arrival": 175.0, "hover": 0.0, "served": [3]},
                ],
                "home": 200.0,
            },
        ],
    }
    for got in _both_engines(inst):
        _assert_close(got, want)


def test_hand_worked_request_at_arrival_is_served_and_request_at_t_is_counted():
    # Exact ties, which the generated comparisons keep away from: cluster A is 50 s from
    # O, T = 200 s, K = 2, one drone with plan [A]. u0 requests at 50 s, the drone's
    # arrival: pending (t_u <= t), served at once (D = 5 <= pass time 10 s). u1 requests
    # at T = 200 s: countable (t_u <= T), so A = 2, but never servable (the drone is home
    # by T). r = [1/2, 0], G = 1/2; the oracle's optimum is the same plan and G.
    from uavmeta.oracle import oracle_utility

    users = [(True, 50.0, [5]), (True, 200.0, [5])]
    inst = _world(200.0, users, ((0,),), max_steps=2, n_drones=1)
    want = {
        "G": 0.5,
        "r": [0.5, 0.0],
        "drones": [
            {
                "visits": [{"cluster": 0, "arrival": 50.0, "hover": 0.0, "served": [0]}],
                "home": 100.0,
            }
        ],
    }
    for got in _both_engines(inst):
        _assert_close(got, want)
    best = oracle_utility(inst, time_limit=10.0)
    assert best.proven and best.utility == pytest.approx(0.5) and best.n_countable == 2


def test_hand_worked_current_cluster_is_never_re_picked():
    # One cluster (A, 50 s from O), T = 1000 s, K = 4, plan [A, A, A]. After landing at A
    # at 50 s (u0 served, D* = 0) the only cluster is the one the drone is at: the mask is
    # [F, T] although time and flights remain, so the drone flies home (landing at 100 s)
    # and u1, requesting at 60 s, is never served. r = [1/2, 0, 0, 0], G = 1/2.
    users = [(True, 0.0, [5]), (True, 60.0, [5])]
    inst = _world(1000.0, users, ((0, 0, 0),), max_steps=4, n_drones=1)
    want = {
        "G": 0.5,
        "r": [0.5, 0.0, 0.0, 0.0],
        "drones": [
            {
                "visits": [{"cluster": 0, "arrival": 50.0, "hover": 0.0, "served": [0]}],
                "home": 100.0,
            }
        ],
    }
    for got in _both_engines(inst):
        _assert_close(got, want)
    ref = simulate(inst, plan_decider(inst.plans))
    assert [d.mask for d in ref.drones[0].decisions] == [[True, True], [False, True]]


def test_hand_worked_unreachable_cluster_keeps_drone_home():
    # T = 99 s: the round trip O -> cluster -> O takes 100 s > 99 + 1e-3, so the mask
    # refuses the planned cluster at time 0 and the drone never leaves: home at 0, G = 0.
    inst = _world(99.0, [(True, 0.0, [1])], ((0,),), max_steps=3, n_drones=1)
    for got in _both_engines(inst):
        assert got == {"G": 0.0, "r": [0.0, 0.0, 0.0], "drones": [{"visits": [], "home": 0.0}]}


@only_f32
def test_comparison_detects_a_different_episode():
    # The comparator is not vacuous: core plan runs against reference random runs of the
    # same worlds must differ somewhere for most worlds of a bucket with C = 5.
    b = (4, 5, 6, 4)
    ep, env = core_runs(jnp.float32)[b, True]
    rows = reference_runs()[b, False]
    differ = sum(
        bool(
            gen.compare(
                gen.index_tree(ep, i), gen.index_tree(env, i), out, time_atol=1e-2, g_atol=1e-5
            )
        )
        for i, (out, _, _) in enumerate(rows)
    )
    assert differ >= 0.8 * len(rows)
