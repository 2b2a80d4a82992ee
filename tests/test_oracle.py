"""The oracle: exact branch and bound against brute force, honest bounds, plan round
trips through both engines, the anytime search against the heuristics, the command."""

from __future__ import annotations

import functools
import itertools
import json
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import _instances
from uavmeta.env.plans import random_feasible_plans
from uavmeta.oracle import (
    anytime_search,
    branch_and_bound,
    greedy_plans,
    oracle_utility,
    plan_served,
    relative_gap,
    root_upper_bound,
)
from uavmeta.scenario.instance import Instance, save_instance


def tight_world(seed: int, n_drones: int, n_clusters: int, max_steps: int, per: int = 4):
    """A small world where time binds: clusters up to 3 km out, T = 600 s, requests over
    [0, 1.1 T] (some after T), delays 4-400 s (the return slack often binds)."""
    rng = np.random.default_rng(seed)
    clusters = rng.uniform(-3000.0, 3000.0, (n_clusters, 2))
    u = n_clusters * per
    uc = np.repeat(np.arange(n_clusters), per)
    return Instance(
        mission_time=600.0,
        max_steps=max_steps,
        speed=30.0,
        service_radius=300.0,
        origin=np.zeros(2),
        clusters=clusters,
        altitudes=200.0 + 20.0 * np.arange(n_drones),
        user_cluster=uc,
        user_xy=clusters[uc],
        active=rng.random(u) < 0.8,
        request_time=rng.uniform(0.0, 660.0, u),
        bits=rng.uniform(0.2e9, 2e9, u),
        rate=rng.uniform(5e6, 5e7, (u, n_drones)),
    )


def brute_force(inst: Instance) -> int:
    """Most users any joint plan serves: every cluster sequence of length <= K-1 per drone
    (masked entries send a drone home, so this covers every feasible joint plan)."""
    seqs = [
        s
        for length in range(inst.max_steps)
        for s in itertools.product(range(inst.n_clusters), repeat=length)
    ]
    return max(
        plan_served(inst, joint)[1] for joint in itertools.product(seqs, repeat=inst.n_drones)
    )


def random_world(kind: int, seed: int, n_drones: int, n_clusters: int, max_steps: int):
    if kind == 0:
        return tight_world(seed, n_drones, n_clusters, max_steps)
    inst = _instances.random_instance(
        np.random.default_rng(seed), n_drones, n_clusters, max_steps, 3
    )
    return inst.with_plans([()] * n_drones)


# Sizes whose brute force stays well under a second: (N, C, K).
SIZES = [(1, 3, 4), (1, 4, 3), (2, 2, 3), (2, 3, 3), (2, 2, 4), (3, 2, 3), (2, 3, 1), (3, 1, 2)]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.integers(0, 1), seed=st.integers(0, 10**6), size=st.sampled_from(SIZES))
def test_branch_and_bound_matches_brute_force(kind, seed, size):
    inst = random_world(kind, seed, *size)
    best = brute_force(inst)
    res = branch_and_bound(inst, time_limit=None)
    assert res.proven
    assert res.served == best
    assert res.upper_bound == pytest.approx(res.utility)
    # The root bound is admissible: never below the optimum.
    assert root_upper_bound(inst) * max(1, res.n_countable) >= best - 1e-9
    # The reported plan is the one that achieves it.
    assert plan_served(inst, res.plans) == (res.utility, res.served)


# Sizes past brute force where the pure-Python search still ends in well under a second.
BIGGER = [(2, 4, 4), (3, 3, 3), (2, 5, 3), (1, 6, 5), (1, 2, 6)]


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.integers(0, 1), seed=st.integers(0, 10**6), size=st.sampled_from(BIGGER))
def test_compiled_kernel_matches_python_search(kind, seed, size):
    """The numba kernel and the pure-Python search prove the same optimum (their plans may
    differ among equally good ones), and the kernel's plan achieves it."""
    inst = random_world(kind, seed, *size)
    fast = branch_and_bound(inst, time_limit=None)
    slow = branch_and_bound(inst, time_limit=None, compiled=False)
    assert fast.proven and slow.proven
    assert fast.served == slow.served
    assert plan_served(inst, fast.plans) == (fast.utility, fast.served)
    assert fast.nodes > 0


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), limit=st.integers(1, 30))
def test_stopped_search_is_honest(seed, limit):
    """Cut off after a few nodes, the search's plan is feasible and no better than the
    optimum, and its upper bound is no lower than the optimum."""
    inst = tight_world(seed, 2, 3, 3)
    best = brute_force(inst)
    res = branch_and_bound(inst, time_limit=None, node_limit=limit)
    assert res.served <= best <= res.upper_bound * max(1, res.n_countable) + 1e-9
    assert res.gap == pytest.approx(relative_gap(res.utility, res.upper_bound))
    if res.proven:
        assert res.served == best


def test_relative_gap_is_a_share_of_the_bound():
    assert relative_gap(0.5, 0.6) == pytest.approx(1 / 6)  # not 0.2, a share of G
    assert relative_gap(0.0, 0.4) == 1.0  # nothing found: the whole bound is the gap
    assert relative_gap(0.3, 0.0) == 0.0 and relative_gap(0.6, 0.5) == 0.0


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.integers(0, 1),
    seed=st.integers(0, 10**6),
    size=st.sampled_from(BIGGER),
    limit=st.integers(1, 600),
)
def test_stopped_kernel_bound_is_honest(kind, seed, size, limit):
    """The kernel stopped mid-tree reports the largest bound of its open subtrees: never
    below the optimum (proven by the full search), never above the root bound."""
    inst = random_world(kind, seed, *size)
    best = branch_and_bound(inst, time_limit=None).served
    res = branch_and_bound(inst, time_limit=None, node_limit=limit)
    a = max(1, res.n_countable)
    assert res.served <= best <= round(res.upper_bound * a)
    assert res.upper_bound <= root_upper_bound(inst) + 1e-12
    assert res.proven == (res.served == round(res.upper_bound * a))
    if res.proven:
        assert res.served == best


def test_search_beats_greedy_on_a_hand_checked_world():
    """Drone 0 alone, clusters at 1500 m east (users request at 100 s) and west (at
    0 s). T = 400 s, K = 3: two visits at most. East first arrives at 50 s, before
    the request, so greedy-by-distance (east, then west) misses the east users;
    the optimum flies west first (arrive 50 s, serve), then east (arrive 150 s, serve,
    home at 200 s): both clusters, all 4 users."""
    clusters = np.array([[1500.0, 0.0], [-1500.0 - 1e-3, 0.0]])
    inst = Instance(
        mission_time=400.0,
        max_steps=3,
        speed=30.0,
        service_radius=300.0,
        origin=np.zeros(2),
        clusters=clusters,
        altitudes=np.array([200.0]),
        user_cluster=np.array([0, 0, 1, 1]),
        user_xy=clusters[[0, 0, 1, 1]],
        active=np.ones(4, bool),
        request_time=np.array([100.0, 100.0, 0.0, 0.0]),
        bits=np.full(4, 1e8),
        rate=np.full((4, 1), 1e8),
    )
    assert plan_served(inst, greedy_plans(inst))[1] == 2
    res = branch_and_bound(inst)
    assert res.proven and res.served == 4 and res.plans == ((1, 0),)
    assert res.utility == pytest.approx(1.0)


@pytest.mark.parametrize("seed", [3, 11])
def test_plans_round_trip_through_both_engines(seed, tmp_path):
    from uavmeta.env.plans import simulate_instance
    from uavmeta.scenario.instance import load_instance

    inst = tight_world(seed, 2, 3, 4)
    res = branch_and_bound(inst)
    path = tmp_path / "world.json"
    save_instance(inst.with_plans(res.plans), path)
    back = load_instance(path)
    assert back.plans == res.plans
    ref = simulate_instance(back, "reference")
    core = simulate_instance(back, "jax")
    assert ref["G"] == pytest.approx(res.utility, abs=1e-12)
    assert core["G"] == pytest.approx(res.utility, abs=1e-9)
    visits = [[v["cluster"] for v in d["visits"]] for d in ref["drones"]]
    assert tuple(map(tuple, visits)) == res.plans  # every planned cluster is flown


@pytest.fixture(scope="module")
def anytime_worlds():
    """Three worlds of one shape (one jit compilation) with their exact optima."""
    worlds = [tight_world(s, 2, 3, 4) for s in (5, 6, 7)]
    return [(w, branch_and_bound(w, time_limit=None)) for w in worlds]


def test_anytime_never_below_heuristics_nor_above_optimum(anytime_worlds):
    import jax

    from uavmeta.algos.heuristics import greedy_policy, random_feasible_policy
    from uavmeta.env.core import instance_env_params, rollout

    for inst, exact in anytime_worlds:
        res = anytime_search(inst, time_limit=3.0, batch=256, seed=1)
        greedy = plan_served(inst, greedy_plans(inst))[1]
        randoms = random_feasible_plans(inst, np.random.default_rng(99), 20)
        best_random = max(plan_served(inst, p)[1] for p in randoms)
        assert res.served >= max(greedy, best_random)
        # ... and the heuristics as the jitted core runs them (float32).
        env = instance_env_params(inst)
        shape = (inst.n_drones, inst.max_steps)
        g_greedy = rollout(greedy_policy, env.flight_time, env, jax.numpy.zeros(shape)).utility
        u = jax.random.uniform(jax.random.key(5), (20, *shape))
        g_random = jax.vmap(functools.partial(rollout, random_feasible_policy, None, env))(u)
        g_random = g_random.utility
        assert res.utility >= max(float(g_greedy), float(g_random.max())) - 1e-6
        assert res.served <= exact.served
        assert res.upper_bound * res.n_countable >= exact.served - 1e-9
        assert plan_served(inst, res.plans) == (res.utility, res.served)
        if res.proven:
            assert res.served == exact.served


def test_oracle_utility_proves_small_worlds(anytime_worlds):
    inst, exact = anytime_worlds[0]
    res = oracle_utility(inst, time_limit=20.0)
    assert res.proven and res.served == exact.served and res.gap == 0.0
    with pytest.raises(ValueError, match="time_limit"):
        oracle_utility(inst, time_limit=0.0)


def test_a_node_limit_makes_the_oracle_independent_of_the_clock():
    """Stopped by its node limit, not by the clock, every search returns the same plan
    whatever its time limit, and says what stopped it."""
    inst = tight_world(12, 3, 6, 5)  # the anytime search does not reach the bound here
    runs = [
        anytime_search(inst, time_limit=t, batch=256, seed=2, node_limit=1024) for t in (20, 60)
    ]
    assert [r.stopped_by for r in runs] == ["nodes", "nodes"]
    assert runs[0].nodes == runs[1].nodes == 1024
    assert runs[0].plans == runs[1].plans and runs[0].utility == runs[1].utility
    assert anytime_search(inst, time_limit=1e-6, batch=256, seed=2).stopped_by == "time"
    exact = branch_and_bound(inst, time_limit=None)
    assert exact.stopped_by == "proof" and exact.proven
    cut = branch_and_bound(inst, time_limit=None, node_limit=200)
    assert cut.stopped_by == "nodes" and not cut.proven and cut.nodes >= 200
    both = [oracle_utility(inst, time_limit=t, node_limit=200) for t in (20.0, 60.0)]
    assert [r.stopped_by for r in both] == ["nodes", "nodes"]
    assert both[0].plans == both[1].plans and both[0].upper_bound == both[1].upper_bound
    assert both[0].to_dict()["stopped_by"] == "nodes"
    # cut by its node limit, yet the anytime search met the bound: the answer is proven
    met = oracle_utility(tight_world(1, 2, 3, 3), time_limit=20.0, node_limit=3)
    assert met.method == "branch_and_bound+anytime" and met.proven
    assert met.stopped_by == "proof" and met.gap == 0.0
    with pytest.raises(ValueError, match="node_limit"):
        oracle_utility(inst, node_limit=0)


def test_oracle_lines_are_cached_under_both_limits(tmp_path):
    """The adaptation study's oracle cache keeps a node-limited search apart from a
    time-limited one of the same instance, and says what stopped each."""
    from uavmeta.meta.adapt import oracle_lines

    inst = tight_world(12, 3, 6, 5)
    first = oracle_lines([inst], 20.0, cache_dir=tmp_path, node_limit=200)[0]
    assert (first["stopped_by"], first["node_limit"], first["cached"]) == ("nodes", 200, False)
    again = oracle_lines([inst], 20.0, cache_dir=tmp_path, node_limit=200)[0]
    assert again["cached"] and again["utility"] == first["utility"]
    timed = oracle_lines([inst], 20.0, cache_dir=tmp_path)[0]
    assert not timed["cached"] and timed["node_limit"] is None
    assert len(list(tmp_path.glob("*.json"))) == 2


def test_studies_sharing_the_oracle_cache_at_once_compute_each_entry_once(tmp_path, monkeypatch):
    """Two adaptation studies run at once into one cache both searched every task, so
    their oracle lines differed (the second write won) and adapt-compare refused them
    (trial 32). Each entry is now computed under a lock: the second waits, then reads."""
    import threading
    import time

    from uavmeta import oracle
    from uavmeta.meta.adapt import oracle_lines

    searched = []
    real = oracle.oracle_utility

    def slow(inst, **kw):
        searched.append(1)
        time.sleep(0.5)  # the first study is still searching when the second asks
        return real(inst, **kw)

    monkeypatch.setattr(oracle, "oracle_utility", slow)
    inst = tight_world(12, 3, 6, 5)
    lines = [None, None]

    def study(k):  # into a cache folder that does not exist yet
        lines[k] = oracle_lines([inst], 20.0, cache_dir=tmp_path / "c", node_limit=200)[0]

    threads = [threading.Thread(target=study, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert len(searched) == 1, searched
    assert sorted(line["cached"] for line in lines) == [False, True]
    assert lines[0]["utility"] == lines[1]["utility"]


# -- the command ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


def _app():
    from uavmeta.cli import app

    return app


def test_cli_json_and_write_plan_replays(runner, tmp_path):
    path = tmp_path / "w.json"
    inst = tight_world(3, 2, 3, 4)
    save_instance(inst, path)
    res = runner.invoke(
        _app(), ["oracle", str(path), "--json", "--write-plan", "--time-limit", "20"]
    )
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout.strip().splitlines()[-1])
    assert {"plans", "G", "upper_bound", "gap", "proven", "seconds"} <= doc.keys()
    assert doc["proven"] is True and doc["gap"] == 0.0
    exact = branch_and_bound(inst)
    assert doc["G"] == pytest.approx(exact.utility)
    written = json.loads(path.read_text())
    assert written["plans"] == doc["plans"]
    replay = runner.invoke(_app(), ["simulate", str(path)])
    assert replay.exit_code == 0, replay.output
    assert json.loads(replay.stdout)["G"] == pytest.approx(doc["G"], abs=1e-9)
    text = runner.invoke(_app(), ["oracle", str(path), "--time-limit", "20"])
    assert text.exit_code == 0 and "proven optimal" in text.stdout
    assert doc["stopped_by"] == "proof" and "ran to its end" in text.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["--preset", "paper"], "--seed"),
        ([], "FILE"),
        (["FILEPATH", "--preset", "paper", "--seed", "1"], "FILE"),
        (["FILEPATH", "--time-limit", "0"], "--time-limit"),
        (["FILEPATH", "--node-limit", "0"], "--node-limit"),
        (["FILEPATH", "--set", "world.n_drones=2"], "--set"),
        (["--preset", "paper", "--seed", "1", "--write-plan"], "--write-plan"),
        (["--preset", "paper", "--seed", "1", "--set", "world.n_drones=0"], "world.n_drones"),
        (["BADFILE", "--write-plan"], "K"),
    ],
)
def test_cli_bad_input_exits_2_and_writes_nothing(runner, tmp_path, args, message):
    good, bad = tmp_path / "good.json", tmp_path / "bad.json"
    save_instance(tight_world(1, 2, 2, 3), good)
    doc = json.loads(good.read_text())
    del doc["K"]
    bad.write_text(json.dumps(doc))
    before = {p: p.read_bytes() for p in (good, bad)}
    argv = [str(good) if a == "FILEPATH" else str(bad) if a == "BADFILE" else a for a in args]
    res = runner.invoke(_app(), ["oracle", *argv])
    assert res.exit_code == 2, res.output
    assert message in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert {p: p.read_bytes() for p in (good, bad)} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json", "good.json"]


@pytest.mark.slow
def test_paper_world_anytime_has_an_honest_gap(paper_config):
    from uavmeta.scenario.instance import generate_instance

    inst = generate_instance(paper_config, 0)
    res = anytime_search(inst, time_limit=20.0)
    assert res.utility <= res.upper_bound + 1e-12
    assert res.served >= plan_served(inst, greedy_plans(inst))[1]
    assert 0.0 <= res.gap < 1.0


@pytest.mark.parametrize("search", ["kernel", "python", "anytime", "oracle_utility"])
def test_a_stop_request_ends_the_search_with_its_best_plan_and_an_honest_bound(search):
    inst = tight_world(12, 3, 6, 5)
    optimum = branch_and_bound(inst, time_limit=None).served
    calls = []

    def stop() -> bool:
        calls.append(1)
        return True

    res = {
        "kernel": lambda: branch_and_bound(inst, time_limit=None, should_stop=stop),
        "python": lambda: branch_and_bound(inst, time_limit=None, compiled=False, should_stop=stop),
        "anytime": lambda: anytime_search(inst, time_limit=60, batch=256, should_stop=stop),
        "oracle_utility": lambda: oracle_utility(inst, time_limit=60, should_stop=stop),
    }[search]()
    assert calls and res.stopped_by == "interrupt" and res.to_dict()["stopped_by"] == "interrupt"
    assert not res.proven and res.served < optimum <= round(res.upper_bound * res.n_countable)
    assert plan_served(inst, res.plans) == (res.utility, res.served)
    assert res.served >= plan_served(inst, greedy_plans(inst))[1]


def _latest_offset_by_loops(w) -> list:
    """_World.latest_offset written as the loops of its comment (the code until
    2026-12-21, minutes on a 50-drone world): the reference for the NumPy tables."""
    out, n_c = [], w.n_clusters
    for n in range(w.n_drones):
        hover = [max([0.0] + [x - w.pass_time for x in w.delay[c][n]]) for c in range(n_c)]
        hover.append(0.0)
        reach = [
            [0.0 if c == d else hover[d] + w.flight[d][c] for c in range(n_c)]
            for d in range(n_c + 1)
        ]
        tables = [[[-math.inf] * n_c for _ in range(n_c + 1)], reach]
        step = [[-math.inf if c == d else reach[d][c] for c in range(n_c)] for d in range(n_c + 1)]
        for _ in range(2, w.K):
            step = [
                [
                    max(
                        (step[d][o] + hover[o] + w.flight[o][c] for o in range(n_c) if o != c),
                        default=-math.inf,
                    )
                    for c in range(n_c)
                ]
                for d in range(n_c + 1)
            ]
            tables.append(
                [
                    [max(a, b) for a, b in zip(tables[-1][d], step[d], strict=True)]
                    for d in range(n_c + 1)
                ]
            )
        out.append(tables)
    return out


@pytest.mark.parametrize(
    ("kind", "seed", "size"),
    [(0, 1, (2, 4, 5)), (1, 2, (3, 6, 7)), (0, 3, (2, 1, 4)), (1, 4, (3, 5, 2))],
)
def test_the_latest_offset_tables_equal_their_loops_bit_for_bit(kind, seed, size):
    from uavmeta.oracle.search import _World

    w = _World(random_world(kind, seed, *size))
    assert w.latest_offset == _latest_offset_by_loops(w)


@pytest.mark.parametrize(
    ("kind", "seed", "size"),
    [(0, 0, (1, 3, 4)), (0, 12, (2, 2, 4)), (1, 3, (2, 2, 4)), (1, 16, (1, 3, 4))],
)
def test_a_link_of_rate_zero_keeps_the_bound_admissible(kind, seed, size):
    # a user the drone cannot serve: an endless hover (inf); a cluster not reachable
    # (-inf) must stay so, not -inf + inf = NaN, which once "proved" a worse plan
    import dataclasses

    from uavmeta.oracle.search import _World

    inst = random_world(kind, seed, *size)
    rate = np.array(inst.rate, dtype=float)
    rate[np.random.default_rng(seed).random(rate.shape) < 0.3] = 0.0
    inst = dataclasses.replace(inst, rate=rate)
    with np.errstate(divide="ignore"):
        assert not np.isnan(np.array(_World(inst).latest_offset)).any()
        res = branch_and_bound(inst, time_limit=None)
    assert res.proven and res.served == brute_force(inst)


def test_a_stop_is_reported_even_when_the_clock_ran_out_as_well():
    inst = tight_world(12, 3, 6, 5)
    res = anytime_search(inst, time_limit=1e-9, batch=64, should_stop=lambda: True)
    assert res.stopped_by == "interrupt"


def test_ctrl_c_in_the_oracle_command_prints_the_best_plan_so_far(tmp_path):
    import signal
    import subprocess
    import sys

    argv = [sys.executable, "-m", "uavmeta", "oracle", "--preset", "paper", "--seed", "3"]
    proc = subprocess.Popen(
        [*argv, "--time-limit", "300", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        lines = []  # until the search has begun (its handler is then in place)
        while not lines or "searching" not in lines[-1]:
            lines.append(proc.stderr.readline())
            assert lines[-1], "".join(lines)  # the command ended before its search
        assert "Ctrl-C" in lines[-1]
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    doc = json.loads(out.strip().splitlines()[-1])
    assert doc["stopped_by"] == "interrupt" and doc["proven"] is False
    assert len(doc["plans"]) == 5 and 0 < doc["G"] <= doc["upper_bound"]
    assert "SIGINT: stopped after" in err and "best found so far" in err
    assert not list(tmp_path.iterdir())  # nothing written
