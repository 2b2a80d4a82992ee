"""Big worlds: the memory estimate from array shapes, the refusal before a run that
would not fit, the big world within the config's bounds, the scale figure."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from typer.testing import CliRunner

from uavmeta.algos import vdrl
from uavmeta.algos.networks import net_spec
from uavmeta.algos.rollout import collect
from uavmeta.algos.train import episode_envs, seed_env
from uavmeta.cli import app
from uavmeta.config import load_config
from uavmeta.runner.scale import (
    BIG_WORLD,
    MemoryRefusal,
    _with_world,
    available_memory,
    check_memory,
    estimate_memory,
    memory_parts,
    metrics_row_bytes,
    plot_scale,
    scale_points,
)

TINY = ["world.n_drones=2", "world.n_clusters=3", "world.users_per_cluster=4",
        "world.max_steps=3"]  # fmt: skip


def _nbytes(tree) -> int:
    return sum(int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree))


@pytest.mark.parametrize("mode", ["fixed", "resample"])
def test_estimate_counts_the_arrays_training_builds(mode):
    cfg = load_config("paper", [*TINY, f"tasks.mode={mode}"])
    spec = net_spec(cfg)
    key = jax.random.key(0)

    def build(key):
        layout, task, env0 = seed_env(key, cfg)
        env_i = episode_envs(key, cfg, layout, task, env0, 5)
        params = vdrl.ALGO.init(key, spec)
        pp = vdrl.ALGO.policy_params(params, env0)
        exp, ep = collect(vdrl.ALGO.policy(spec), pp, env_i, key, 5, spec,
                          batched_env=mode == "resample")  # fmt: skip
        return env_i, ep, exp, params

    env, ep, exp, params = jax.eval_shape(build, key)  # the shapes, nothing computed
    parts = memory_parts(cfg, 3, 5)
    assert parts["env"] == 3 * _nbytes(env)
    assert parts["episodes"] == 3 * _nbytes(ep) and parts["experience"] == 3 * _nbytes(exp)
    assert parts["networks"] == 3 * 8 * _nbytes(params)  # state twice, gradient, update
    n, k = 2, 3
    assert parts["credit"] == 3 * 9 * 5 * (n * k) ** 2
    assert estimate_memory(cfg, 3, 5) == sum(parts.values())
    # linear in seeds; heuristics hold no networks
    assert estimate_memory(cfg, 6, 5) == 2 * estimate_memory(cfg, 3, 5)
    assert parts["metrics"] == 3 * cfg.train.iterations * metrics_row_bytes(n)
    greedy = memory_parts(cfg, 3, 5, algo="greedy")
    assert greedy["networks"] == greedy["credit"] == greedy["activations"] == 0
    assert greedy["metrics"] == parts["metrics"]  # a heuristic's run records them too


def test_a_run_whose_metrics_would_not_fit_is_refused_naming_iterations(tmp_path, monkeypatch):
    """A run keeps its metrics until it ends, then builds its table from them: 10^7
    iterations of 10 seeds passed the check (it counted one iteration's arrays) and
    would have run out of memory after all its training, and on every --resume (trial
    31)."""
    from uavmeta.runner import scale

    monkeypatch.setattr(scale, "available_memory", lambda: 16 * 2**30)
    res = CliRunner().invoke(
        app, ["train", "--seeds", 10, "--iterations", 10**7, "--out", tmp_path / "run"]
    )
    assert res.exit_code == 2 and not (tmp_path / "run").exists(), res.output
    assert "for the metrics of its 10000000 iterations, held until it ends" in res.stderr
    assert res.stderr.rstrip().endswith("use fewer --seeds or --iterations"), res.stderr
    cfg = load_config("paper", ["train.iterations=2000"])
    assert check_memory(cfg, 10) < 2**30  # the paper's runs are far from it
    rows = 10 * 60_000  # trial 31: a peak of 843 MB, 461 MB of it before the metrics grew
    assert 0.9 * (843 - 461) * 2**20 / rows < metrics_row_bytes(5) < 1.5 * 843 * 2**20 / rows


def test_available_memory_is_positive_and_below_physical():
    import os

    avail = available_memory()
    total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    assert 0 < avail <= total


def test_a_run_that_would_not_fit_is_refused_before_it_starts(tmp_path):
    cfg = load_config("paper", TINY)
    assert check_memory(cfg, 1, 1) == estimate_memory(cfg, 1, 1)
    with pytest.raises(MemoryRefusal, match=r"needs about .* GiB \(estimate\) and .* available"):
        check_memory(cfg, 10**6, 65536)
    res = CliRunner().invoke(
        app,
        ["train", "--seeds", 100000, "--set", "train.episodes_per_iteration=65536",
         "--out", tmp_path / "run", *[a for t in TINY for a in ("--set", t)]],
    )  # fmt: skip
    assert res.exit_code == 2 and res.stderr.startswith("error: memory: vdrl on 100000 seed(s)")
    assert len(res.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()
    # bench scale sets train.episodes_per_iteration at every point: its bound, up front
    # (past it, the first point raised the config's error as a traceback; trial 24).
    res = CliRunner().invoke(app, ["bench", "scale", "--quick", "--episodes", "70000"])
    assert res.exit_code == 2 and "error: --episodes: must be in 1..65536, got 70000" in res.stderr


def test_the_check_keeps_a_tenth_of_the_memory_free(monkeypatch):
    from uavmeta.runner import scale

    cfg = load_config("paper", TINY)
    need = estimate_memory(cfg, 100)
    run = need + scale.RUN_ALLOWANCE  # the arrays, and what compiling and running add
    monkeypatch.setattr(scale, "available_memory", lambda: int(need / 0.85))
    with pytest.raises(MemoryRefusal, match=r"and 0.50 GiB more to compile and run"):
        check_memory(cfg, 100)  # the arrays alone would fit in 90%, the whole run not
    monkeypatch.setattr(scale, "available_memory", lambda: int(run / 0.95))
    with pytest.raises(MemoryRefusal, match=r"more than 90% of the .* available; use fewer "):
        check_memory(cfg, 100)  # fits in what is available, but not in 90% of it
    with pytest.raises(MemoryRefusal, match=r"use fewer seeds \(the grid's seeds:\) or"):
        check_memory(cfg, 100, seeds_name="seeds (the grid's seeds:)")
    with pytest.raises(MemoryRefusal, match=r"use fewer --seeds \(the budget's\)$"):
        check_memory(
            cfg, 100, seeds_name="--seeds (the budget's)", episodes_name=None, iterations_name=None
        )
    monkeypatch.setattr(scale, "available_memory", lambda: int(run / 0.85))
    assert check_memory(cfg, 100) == need
    monkeypatch.setattr(scale, "available_memory", lambda: 0)  # unknown: no refusal
    assert check_memory(cfg, 100) == need


def test_an_evaluation_counts_its_episodes_and_no_update(tmp_path, monkeypatch):
    from uavmeta.runner import scale

    cfg = load_config("paper", TINY)
    train = memory_parts(cfg, 3, 64)
    evaluation = memory_parts(cfg, 3, 64, evaluation=True)
    for part in ("env", "episodes", "experience"):
        assert evaluation[part] == train[part] > 0
    assert evaluation["networks"] == train["networks"] // 8  # the parameters, once
    assert evaluation["activations"] == evaluation["credit"] == 0 < train["credit"]
    assert evaluation["metrics"] == 0 < train["metrics"]
    res = CliRunner().invoke(
        app,
        ["train", "--algo", "vdrl", "--seeds", 2, "--set", "train.iterations=2", "--quiet",
         "--out", tmp_path / "run", *[a for t in TINY for a in ("--set", t)]],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    need = scale.estimate_memory(cfg, 2, 1000, evaluation=True) + scale.RUN_ALLOWANCE
    monkeypatch.setattr(scale, "available_memory", lambda: int(need / scale.MEMORY_HEADROOM) + 1)
    res = CliRunner().invoke(app, ["evaluate", str(tmp_path / "run"), "--episodes", "1000"])
    assert res.exit_code == 0, res.output
    (tmp_path / "run" / "trajectories.png").unlink()  # the refused one below writes none
    res = CliRunner().invoke(app, ["evaluate", str(tmp_path / "run"), "--episodes", "10000"])
    assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
    assert res.stderr.startswith("error: memory: evaluating vdrl on 2 seed(s) x 10000 episode")
    assert res.stderr.rstrip().endswith("use fewer --episodes"), res.stderr
    assert not (tmp_path / "run" / "trajectories.png").exists()


def test_the_big_world_is_within_the_config_bounds_and_every_axis_reaches_it():
    cfg = load_config("paper")
    big = _with_world(cfg, **BIG_WORLD)
    w = big.world
    assert (w.n_drones, w.n_clusters, w.n_clusters * w.users_per_cluster, w.max_steps) == (
        50, 100, 10_000, 20)  # fmt: skip
    points = scale_points(cfg)
    for axis, target in BIG_WORLD.items():
        assert max(v for a, v, _ in points if a == axis) == target
    # C varies with U held at the preset's 300 users
    c100 = _with_world(cfg, n_clusters=100).world
    assert c100.n_clusters * c100.users_per_cluster == 300
    assert points[0][0] == "base" and points[-1][0] == "big world"


def test_plot_scale_draws_every_axis(tmp_path):
    rows = [{"axis": "base", "world": "N=5, C=10, U=300, K=8", "episodes_per_s": 100.0,
             "estimate_bytes": 2e6, "xla_bytes": 2.1e6}]  # fmt: skip
    for axis, key in (("n_drones", "N"), ("n_clusters", "C"), ("users", "U"), ("max_steps", "K")):
        world = {"N": 5, "C": 10, "U": 300, "K": 8, key: 50}
        rows.append({"axis": axis, "world": ", ".join(f"{k}={v}" for k, v in world.items()),
                     "episodes_per_s": 10.0, "estimate_bytes": 9e6, "xla_bytes": 8e6})  # fmt: skip
    rows.append({"axis": "n_drones", "world": "N=64, C=10, U=300, K=8", "skipped": "too big",
                 "estimate_bytes": 1e12})  # fmt: skip
    plot_scale(rows, tmp_path / "scale.png")
    assert (tmp_path / "scale.png").stat().st_size > 5000
