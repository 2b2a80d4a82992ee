"""Big worlds: the memory estimate from array shapes, the refusal before a run that
would not fit, the big world within the config's bounds, the scale figure."""

from __future__ import annotations

import re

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


GIB = 2**30


def _tree(root, files: dict) -> str:
    """Write `files` (path under `root` -> text; a None text: a folder, unreadable as a
    file) and return `root` as a string, a fake / for `uavmeta._host.memory_limits`."""
    for path, text in files.items():
        target = root / path.lstrip("/")
        if text is None:
            target.mkdir(parents=True, exist_ok=True)
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(text)
    return str(root)


@pytest.fixture
def no_ulimit(monkeypatch):
    """RLIMIT_AS unlimited whatever the test machine sets; returns a setter of it."""
    import resource

    real = resource.getrlimit

    def set_limit(soft):
        monkeypatch.setattr(
            resource,
            "getrlimit",
            lambda which: (
                (soft, resource.RLIM_INFINITY) if which == resource.RLIMIT_AS else real(which)
            ),
        )

    set_limit(resource.RLIM_INFINITY)
    return set_limit


MEMINFO = f"MemTotal: {32 * 2**20} kB\nMemFree: 1000 kB\nMemAvailable: {20 * 2**20} kB\n"


def test_a_slurm_job_s_cgroup_v2_limit_is_found_on_its_own_path(tmp_path, no_ulimit):
    """Without a cgroup namespace the job's limit is not in /sys/fs/cgroup/memory.max
    but on its own path, or an ancestor's (trial 39): the tightest bound wins."""
    from uavmeta._host import memory_left, memory_limits

    job = "/sys/fs/cgroup/system.slice/slurmstepd.scope/job_7"
    root = _tree(
        tmp_path,
        {
            "/proc/meminfo": MEMINFO,
            "/proc/self/cgroup": "0::/system.slice/slurmstepd.scope/job_7/step_0/user/task_0\n",
            "/sys/fs/cgroup/memory.max": "max",  # a namespace's root: no limit
            "/sys/fs/cgroup/memory.current": "5",
            f"{job}/memory.max": str(8 * GIB),
            f"{job}/memory.current": str(2 * GIB),
            f"{job}/step_0/memory.max": str(5 * GIB),  # a tighter step within the job
            f"{job}/step_0/memory.current": str(1 * GIB),
            f"{job}/step_0/user/memory.max": "max",
            f"{job}/step_0/user/memory.current": str(GIB),
            f"{job}/step_0/user/task_0/memory.max": str(GIB),
            f"{job}/step_0/user/task_0/memory.current": None,  # unreadable: not a bound
        },
    )
    left = memory_left(root)
    assert left == 4 * GIB, [(int(m), m.limit) for m in memory_limits(root)]
    assert left.limit == (
        f"the cgroup {job}/step_0: memory.max less memory.current less inactive_file"
    )
    assert sorted(memory_limits(root)) == [4 * GIB, 6 * GIB, 20 * GIB]
    (tmp_path / job.lstrip("/") / "step_0" / "memory.max").write_text("max")
    assert memory_left(root) == 6 * GIB and memory_left(root).limit.endswith(
        "job_7: memory.max less memory.current less inactive_file"
    )
    (tmp_path / job.lstrip("/") / "memory.max").write_text("a lot")  # malformed: skipped
    assert memory_left(root) == 20 * GIB
    assert memory_left(root).limit == "MemAvailable of /proc/meminfo"
    # a container with a cgroup namespace: its own limit is the root file
    (tmp_path / "sys/fs/cgroup/memory.max").write_text(str(3 * GIB))
    assert memory_left(root) == 3 * GIB - 5
    assert memory_left(root).limit == (
        "the cgroup /sys/fs/cgroup: memory.max less memory.current less inactive_file"
    )
    # the page cache it counts is given back under pressure: a job that has read a few
    # GB would otherwise be refused a run that fits
    (tmp_path / "sys/fs/cgroup/memory.current").write_text(str(2 * GIB))
    stat = "anon 1000\nfile 1600000000\ninactive_file 1500000000\nactive_file 100000000\n"
    (tmp_path / "sys/fs/cgroup/memory.stat").write_text(stat)
    assert memory_left(root) == GIB + 1_500_000_000


def test_a_cgroup_v1_limit_bounds_the_memory_left(tmp_path, no_ulimit):
    """This project's machine is cgroup v1: memory.limit_in_bytes less
    memory.usage_in_bytes, along the process's memory path; "no limit" is a huge
    number, not a bound."""
    from uavmeta._host import memory_left, memory_limits

    unlimited = "9223372036854771712"
    root = _tree(
        tmp_path,
        {
            "/proc/meminfo": MEMINFO,
            "/proc/self/cgroup": "9:pids:/\n4:memory:/process_api/16f6\n1:cpu:/\n0::/\n",
            "/sys/fs/cgroup/memory/memory.limit_in_bytes": unlimited,
            "/sys/fs/cgroup/memory/memory.usage_in_bytes": str(4 * GIB),
            "/sys/fs/cgroup/memory/process_api/memory.limit_in_bytes": unlimited,
            "/sys/fs/cgroup/memory/process_api/memory.usage_in_bytes": str(4 * GIB),
            "/sys/fs/cgroup/memory/process_api/16f6/memory.limit_in_bytes": str(3 * GIB),
            "/sys/fs/cgroup/memory/process_api/16f6/memory.usage_in_bytes": str(GIB),
        },
    )
    left = memory_left(root)
    assert left == 2 * GIB and left.limit == (
        "the cgroup /sys/fs/cgroup/memory/process_api/16f6: "
        "memory.limit_in_bytes less memory.usage_in_bytes less total_inactive_file"
    )
    assert sorted(memory_limits(root)) == [2 * GIB, 20 * GIB]
    over = "/sys/fs/cgroup/memory/process_api/16f6/memory.usage_in_bytes"
    (tmp_path / over.lstrip("/")).write_text(str(4 * GIB))  # over its limit: none left
    assert memory_left(root) == 0 and memory_left(root).limit.startswith("the cgroup")
    # its reclaimable page cache counts as free (this machine: 2.3 of 4.2 GB used)
    stat = "cache 100\ninactive_file 7\ntotal_cache 3000000000\ntotal_inactive_file 2000000000\n"
    (tmp_path / "sys/fs/cgroup/memory/process_api/16f6/memory.stat").write_text(stat)
    assert memory_left(root) == 2_000_000_000 - GIB  # 3 GiB - 4 GiB + 2 GB


def test_ulimit_v_bounds_the_memory_left_by_the_address_space_not_taken(
    tmp_path, no_ulimit, monkeypatch
):
    """``ulimit -v`` (RLIMIT_AS) was ignored: under 2.9 GiB the check counted 21.3 GiB
    (trial 39). The limit less the process's VmSize, less what XLA takes to start while
    it has not; no bound where the process's size cannot be read."""
    from uavmeta import _host

    root = _tree(
        tmp_path,
        {"/proc/meminfo": MEMINFO, "/proc/self/status": f"Name: x\nVmSize:\t{2**20} kB\n"},
    )
    no_ulimit(4 * GIB)
    left = _host.memory_left(root, xla_started=True)
    assert left == 3 * GIB and left.address_space == (4 * GIB, GIB, 0)
    assert left.limit == "ulimit -v: 4.00 GiB of address space, less the 1.00 GiB taken"
    monkeypatch.setenv("XLA_FLAGS", "--xla_foo=1 --xla_force_host_platform_device_count=4")
    xla = _host.XLA_START_ADDRESS_SPACE + 4 * _host.XLA_DEVICE_ADDRESS_SPACE
    left = _host.memory_left(root, xla_started=False)
    assert left == 3 * GIB - xla and left.address_space == (4 * GIB, GIB, xla)
    assert left.limit.endswith(f"taken and {xla / GIB:.2f} GiB for XLA to start")
    no_ulimit(GIB // 2)  # below what the process holds already: none left
    assert _host.memory_left(root, xla_started=True) == 0
    no_ulimit(64 * GIB)  # a generous limit: MemAvailable is the bound
    assert _host.memory_left(root).limit == "MemAvailable of /proc/meminfo"
    (tmp_path / "proc/self/status").write_text("Name: x\n")  # no VmSize: no bound
    no_ulimit(GIB)
    assert _host.memory_left(root) == 20 * GIB


def test_where_no_source_is_readable_the_check_is_skipped(tmp_path, no_ulimit, monkeypatch):
    """macOS has no /proc and no cgroups (and `os.sysconf` no free page count): no
    bound, 0 with no limit named, and no run refused."""
    from uavmeta import _host
    from uavmeta.runner import scale

    left = _host.memory_left(str(tmp_path))
    assert left == 0 and left.limit is None and left.address_space is None
    monkeypatch.setattr(scale, "available_memory", lambda: _host.memory_left(str(tmp_path)))
    cfg = load_config("paper", TINY)
    assert check_memory(cfg, 10**6, 65536) == estimate_memory(cfg, 10**6, 65536)


def test_the_refusal_names_the_bound_and_ulimit_v_is_refused_before_xla_starts(tmp_path, no_ulimit):
    """Small ``ulimit -v`` limits killed runs inside C++ (std::bad_alloc, exit 134; no
    memory for thread-local data, exit 127, run.json left ``running``; trial 39): one
    ``error:`` line names the limit and the least that would do, exit 2, nothing
    written. A real limit, in a fresh process that has not started XLA."""
    import resource
    import subprocess
    import sys

    from uavmeta import _host

    sets = [a for t in TINY for a in ("--set", t)]
    jax.devices()  # XLA up in this process, whichever tests ran before (trial 40)
    status = _host._read("/", "/proc/self/status") or ""
    if "VmSize:" not in status:
        pytest.skip("no /proc/self/status here")
    taken = int(status.split("VmSize:")[1].split()[0]) * 1024
    no_ulimit(taken + 10 * 2**20)  # this process, XLA up, has 10 MiB more address space
    res = CliRunner().invoke(app, ["train", "--seeds", 1, "--out", tmp_path / "run", *sets])
    assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
    assert res.stderr.startswith("error: memory: ulimit -v limits this process to "), res.stderr
    assert "(RLIMIT_AS), less than any run needs: " in res.stderr
    assert " to compile and run, within 90% of what is left; raise it to at least " in res.stderr
    assert "for XLA to start" not in res.stderr  # this process has started it
    assert not (tmp_path / "run").exists()
    no_ulimit(taken + 3 * GIB // 2)  # room for a tiny run, not for 10^5 seeds: the bound named
    res = CliRunner().invoke(app, ["train", "--seeds", 100000, "--out", tmp_path / "run", *sets])
    assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
    assert re.search(
        r"of the \S+ GiB available \(ulimit -v: \S+ GiB of address space, "
        r"less the \S+ GiB taken\); use fewer --seeds",
        res.stderr,
    ), res.stderr
    no_ulimit(resource.RLIM_INFINITY)

    proc = subprocess.run(  # ulimit -v 1048576 (1 GiB) in the shell, before Python starts
        ["bash", "-c", 'ulimit -v 1048576 && exec "$0" "$@"', sys.executable, "-m", "uavmeta",
         "train", "--seeds", "1", "--out", str(tmp_path / "run"), *sets],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(
        "error: memory: ulimit -v limits this process to 1.00 GiB of address space (RLIMIT_AS)"
    ), proc.stderr
    assert "GiB more for XLA to start" in proc.stderr and not (tmp_path / "run").exists()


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
