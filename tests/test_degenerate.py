"""Degenerate but valid worlds: both engines answer each one identically, without error.

No users, one cluster, one drone, K = 1, T too short to reach any cluster, every user
inactive, clusters without users, and all of it at once. Each is run with its plans
(through `uavmeta simulate`, both engines, and the functions behind it) and with the
random feasible policy, checked against outcomes worked out by hand, and given to the
oracle. Worlds that are invalid per the instance format are refused with one line
naming the key and exit code 2.
"""

from __future__ import annotations

import copy
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

from uavmeta.cli import app
from uavmeta.env import reset, step
from uavmeta.env.core import episode_to_dict, instance_env_params, rollout
from uavmeta.env.policies import random_feasible_policy
from uavmeta.env.reference import outcome_to_dict, simulate, uniform_feasible_decider
from uavmeta.oracle import branch_and_bound, oracle_utility
from uavmeta.scenario.instance import parse_instance

# Three clusters 3000, 4000 and 2828 m from O (100, 133.3 and 94.3 s at 30 m/s); two
# drones; users only in clusters 0 and 1 (cluster 2 has none), requesting at 0..30 s,
# each served on arrival (D = 10 or 5 s, below the pass time 2 * 300 / 30 = 20 s).
BASE = {
    "T": 1200.0,
    "K": 4,
    "V": 30.0,
    "d_r": 300.0,
    "origin": [0.0, 0.0],
    "clusters": [[3000.0, 0.0], [0.0, 4000.0], [-2000.0, -2000.0]],
    "altitudes": [200.0, 220.0],
    "users": [
        {
            "cluster": c,
            "xy": [[3000.0, 0.0], [0.0, 4000.0]][c],  # at the centre: within d_r
            "active": True,
            "t": 10.0 * i,
            "b": 1e9,
            "rate": [1e8, 2e8],
        }
        for i, c in enumerate([0, 0, 1, 1])
    ],  # fmt: skip
    "plans": [[0, 1, 2], [1, 0]],
}


def _world(**changes) -> dict:
    doc = copy.deepcopy(BASE)
    for key, value in changes.items():
        doc[key] = value(doc) if callable(value) else value
    return doc


def _one_drone(doc):
    for u in doc["users"]:
        u["rate"] = u["rate"][:1]
    return [200.0]


def _inactive(doc):
    for u in doc["users"]:
        u["active"] = False
    return doc["users"]


# name -> (document, G, visits per drone as cluster lists, home time per drone in s)
WORLDS = {
    # Drone 0: cluster 0 at 100 s, 1 at 100 + 5000/30 = 266.7 s, 2 at 477.5 s, home
    # 571.8 s. Drone 1: cluster 1 at 133.3 s, 0 at 300 s, home 400 s. Nobody to serve.
    "no_users": (_world(users=[]), 0.0, [[0, 1, 2], [1, 0]], [571.766, 400.0]),
    # Same flights; every user inactive, so A = 0 and G = 0.
    "all_inactive": (_world(users=_inactive), 0.0, [[0, 1, 2], [1, 0]], [571.766, 400.0]),
    # Same flights; drone 0 serves u0, u1 at cluster 0 (100 s), drone 1 u2, u3 at
    # cluster 1 (133.3 s); cluster 2 has no users. G = 1.
    "cluster_without_users": (_world(), 1.0, [[0, 1, 2], [1, 0]], [571.766, 400.0]),
    # One cluster: drone 0 plans [0, 0], the second 0 is the cluster it is at (refused,
    # home at 200 s); drone 1 arrives at 100 s too and finds nothing pending. G = 1.
    "one_cluster": (
        _world(
            clusters=[[3000.0, 0.0]],
            users=lambda d: [u for u in d["users"] if u["cluster"] == 0],
            plans=[[0, 0], [0]],
        ),
        1.0,
        [[0], [0]],
        [200.0, 200.0],
    ),
    # One drone flies 0, 1, 2 and serves everyone. G = 1.
    "one_drone": (
        _world(altitudes=_one_drone, plans=[[0, 1, 2]]),
        1.0,
        [[0, 1, 2]],
        [571.766],
    ),
    # K = 1: the only flight is the flight home, so nobody leaves O. G = 0.
    "one_step": (_world(K=1), 0.0, [[], []], [0.0, 0.0]),
    # T = 100 s: the nearest round trip takes 188.6 s, so nobody leaves O. G = 0.
    "too_short": (_world(T=100.0), 0.0, [[], []], [0.0, 0.0]),
    # All at once: one cluster, one drone, K = 1, no users.
    "minimal": (
        _world(clusters=[[3000.0, 0.0]], altitudes=[200.0], K=1, users=[], plans=[[0]]),
        0.0,
        [[]],
        [0.0],
    ),
}


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


def _simulate_cli(runner, path, engine):
    res = runner.invoke(app, ["simulate", str(path), "--engine", engine])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def _close(a, b, tol):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], tol) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_close(x, y, tol) for x, y in zip(a, b, strict=True))
    if isinstance(a, float):
        return abs(a - b) <= tol
    return a == b


@pytest.mark.parametrize("name", WORLDS)
def test_both_engines_answer_the_plans_alike(runner, tmp_path, name):
    doc, g, visits, home = WORLDS[name]
    path = tmp_path / "w.json"
    path.write_text(json.dumps(doc))
    out = {e: _simulate_cli(runner, path, e) for e in ("reference", "jax")}
    assert _close(out["jax"], out["reference"], 1e-6), out
    inst = parse_instance(doc)
    for got in out.values():
        assert got["G"] == pytest.approx(g, abs=1e-12)
        assert len(got["r"]) == inst.max_steps and sum(got["r"]) == pytest.approx(g)
        assert [[v["cluster"] for v in d["visits"]] for d in got["drones"]] == visits
        assert [d["home"] for d in got["drones"]] == pytest.approx(home, abs=1e-3)


@functools.cache
def _random_rollout():
    return jax.jit(functools.partial(rollout, random_feasible_policy, None))


@pytest.mark.parametrize("name", WORLDS)
def test_both_engines_agree_under_the_random_policy(name):
    inst = parse_instance(WORLDS[name][0])
    uniforms = (np.arange(inst.n_drones * inst.max_steps).reshape(-1, inst.max_steps) % 7 + 0.5) / 7
    want = outcome_to_dict(simulate(inst, uniform_feasible_decider(uniforms.tolist())))
    with jax.enable_x64(True):
        env = instance_env_params(inst, jnp.float64)
        ep = _random_rollout()(env, jnp.asarray(uniforms, jnp.float64))
        got = episode_to_dict(ep, env)
    assert _close(got, want, 1e-6), (got, want)
    assert 0.0 <= got["G"] <= 1.0


@pytest.mark.parametrize("name", WORLDS)
def test_step_api_answers_every_degenerate_world(name):
    doc, g, visits, home = WORLDS[name]
    inst = parse_instance(doc)
    env = instance_env_params(inst)
    key = jax.random.key(0)
    obs, state = reset(key, env)
    total, done, decisions = 0.0, False, 0
    while not done:
        n, k = int(obs["drone"]), int(obs["flights"])
        plan = inst.plans[n]
        action = plan[k] if k < len(plan) else inst.n_clusters
        obs, state, reward, done, _ = _step(key, state, action, env)
        total += float(reward.sum())
        decisions += 1
        assert decisions <= inst.n_drones * inst.max_steps
    assert total == pytest.approx(g, abs=1e-6)
    np.testing.assert_allclose(np.asarray(state.home_time), home, atol=1e-2)
    assert int(obs["drone"]) == inst.n_drones  # nobody left to act


_step = jax.jit(step)


@pytest.mark.parametrize("name", WORLDS)
def test_oracle_proves_every_degenerate_world(name):
    doc, g_plans, _, _ = WORLDS[name]
    inst = parse_instance(doc)
    res = branch_and_bound(inst, time_limit=None)
    assert res.proven and res.gap == 0.0
    assert res.utility == pytest.approx(g_plans)  # every hand plan above is optimal


@pytest.mark.parametrize("name", ["no_users", "minimal", "too_short"])
def test_anytime_oracle_on_degenerate_worlds(name):
    inst = parse_instance(WORLDS[name][0])
    res = oracle_utility(inst, time_limit=30.0, exact=False)
    assert res.proven and res.utility == 0.0 and res.upper_bound == 0.0


def test_oracle_command_on_a_world_without_users(runner, tmp_path):
    path = tmp_path / "w.json"
    path.write_text(json.dumps(WORLDS["no_users"][0]))
    res = runner.invoke(app, ["oracle", str(path), "--json", "--time-limit", "10"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout.strip().splitlines()[-1])
    assert doc["G"] == 0.0 and doc["proven"] is True and doc["n_countable"] == 0


@pytest.mark.parametrize(
    "changes, key",
    [
        ({"clusters": []}, "clusters"),
        ({"altitudes": []}, "altitudes"),
        ({"K": 0}, "K"),
        ({"T": 0.0}, "T"),
        ({"V": 0.0}, "V"),
        (
            {
                "users": [
                    {"cluster": 0, "xy": [3000, 0], "active": True, "t": 0.0, "b": 1e9, "rate": []}
                ]
            },
            "users[0].rate",
        ),  # fmt: skip
    ],
)
def test_invalid_degenerate_worlds_are_refused(runner, tmp_path, changes, key):
    path = tmp_path / "w.json"
    path.write_text(json.dumps(_world(**changes)))
    for engine in ("jax", "reference"):
        res = runner.invoke(app, ["simulate", str(path), "--engine", engine])
        assert res.exit_code == 2, res.output
        assert res.stdout == ""
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and key in lines[0], res.stderr
