"""Meta-learning runs a user can trust: the tasks each command sees, resume after
SIGKILL bit for bit (TensorBoard logs included), Ctrl-C, and refusals of bad input.

The subprocess tests run the real commands on a tiny world with a checkpoint after every
chunk; they share one persistent XLA compilation cache, so each program compiles once.
"""

from __future__ import annotations

import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pandas as pd
import pytest

from uavmeta.config import load_config
from uavmeta.meta.runs import load_init
from uavmeta.meta.tasks import (
    check_unseen,
    run_key,
    sample_training_tasks,
    sample_unseen_tasks,
    task_fingerprint,
    unseen_task_keys,
)
from uavmeta.runner.jobs import RunError

TINY = [
    "world.n_drones=2",
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "world.area_radius=3000.0",
    "network.actor_hidden=[8]",
    "network.critic_hidden=[8]",
]
CHUNKED = ["run.chunk_iterations=5", "run.checkpoint_seconds=0"]
J, M = 2, 120  # tasks per meta-iteration, meta-iterations
SEED = 4
T, S, I = 2, 2, 40  # unseen tasks, seeds, adaptation iterations (4 chunks of 10)


def _env(cache: Path) -> dict:
    return {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(cache), "PYTHONUNBUFFERED": "1"}


def _sets(extra=()) -> list[str]:
    out = []
    for s in [*TINY, *CHUNKED, *extra]:
        out += ["--set", s]
    return out


def _meta_argv(out: Path, command: str = "meta-train", m: int = M) -> list[str]:
    argv = [sys.executable, "-m", "uavmeta", command, "--tasks", str(J)]
    argv += ["--meta-iterations", str(m), "--seed", str(SEED), "--out", str(out), "--quiet"]
    return argv + _sets()


def _adapt_argv(init: str, out: Path, cache: Path) -> list[str]:
    argv = [sys.executable, "-m", "uavmeta", "adapt", "--init", init, "--out", str(out)]
    argv += ["--unseen-tasks", str(T), "--seeds", str(S), "--iterations", str(I)]
    argv += ["--oracle-seconds", "5", "--oracle-cache", str(cache), "--quiet", "--json"]
    argv += ["--set", "run.chunk_iterations=10", "--set", "run.checkpoint_seconds=0"]
    return argv


@pytest.fixture(scope="module")
def xla_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("xla-cache")


@pytest.fixture(scope="module")
def reference_runs(tmp_path_factory, xla_cache):
    """Uninterrupted meta-train, pretrain (--meta) and adapt (from meta) runs, each with
    --tensorboard NAME-tb beside its run directory NAME."""
    base = tmp_path_factory.mktemp("ref")
    env = _env(xla_cache)
    pre_argv = [sys.executable, "-m", "uavmeta", "pretrain", "--meta", str(base / "meta")]
    pre_argv += ["--out", str(base / "pre"), "--quiet"]
    for name, argv in (
        ("meta", _meta_argv(base / "meta")),
        ("pre", pre_argv),
        ("adapt", _adapt_argv(str(base / "meta"), base / "adapt", base / "oracle")),
    ):
        argv = [*argv, "--tensorboard", str(base / f"{name}-tb")]
        res = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900)
        assert res.returncode == 0, res.stderr[-3000:]
    return base


def _same_files(a: Path, b: Path, names) -> None:
    for name in names:
        if name.endswith(".parquet"):
            pd.testing.assert_frame_equal(
                pd.read_parquet(a / name), pd.read_parquet(b / name), check_exact=True
            )
        elif name.endswith(".npz"):
            with np.load(a / name) as za, np.load(b / name) as zb:
                assert sorted(za.files) == sorted(zb.files), name
                for k in za.files:
                    np.testing.assert_array_equal(za[k], zb[k], err_msg=f"{name} {k}")
        elif name == "run.json":
            sa = json.loads((a / name).read_text())["summary"]
            sb = json.loads((b / name).read_text())["summary"]
            assert sa == sb


def _kill_then_resume(argv: list[str], out: Path, env: dict, seed: int) -> None:
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    while not (out / "checkpoint.npz").exists() and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    time.sleep(random.Random(seed).uniform(0.0, 0.3))
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    doc = json.loads((out / "run.json").read_text())  # whatever is on disk is consistent
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temp dirs
    if doc["status"] != "complete":
        # A kill inside `finish` may leave final files written before run.json says
        # complete; until it is resumed, the run's readers refuse it.
        if doc["kind"] == "adapt":
            res = _cli(["adapt-compare", out, out])
            assert res.exit_code == 2 and "not complete" in res.output, res.output
        else:
            with pytest.raises(RunError, match="--resume"):
                load_init(out)
        res = subprocess.run([*argv, "--resume"], env=env, capture_output=True, text=True)
        assert res.returncode == 0, res.stderr[-3000:]


# ------------------------------------------------------------------------- the tasks


def test_pretraining_sees_exactly_the_meta_training_tasks(reference_runs):
    """The same tasks in the same order and the same number of experiences: pretrain's
    update k trains on meta-iteration k // (J (inner+1))'s task (k // (inner+1)) % J, as
    recorded inside both jitted loops, and those are `sample_training_tasks`' tasks."""
    meta, pre = reference_runs / "meta", reference_runs / "pre"
    with np.load(meta / "tasks.npz") as zm, np.load(pre / "tasks.npz") as zp:
        np.testing.assert_array_equal(zm["keys"], zp["keys"])
        np.testing.assert_array_equal(zm["fingerprints"], zp["fingerprints"])
        meta_prints = zm["fingerprints"]
    assert meta_prints.shape == (M, J)
    steps = 2  # inner_steps + 1 experiences per task
    table = pd.read_parquet(pre / "metrics.parquet")
    assert len(table) == M * J * steps  # as many experiences as meta-training spent
    seq = table["task_fingerprint"].to_numpy().astype(np.uint32).reshape(M, J, steps)
    np.testing.assert_array_equal(seq, np.repeat(meta_prints[:, :, None], steps, axis=2))
    meta_doc = json.loads((meta / "run.json").read_text())
    assert meta_doc["summary"]["experiences"] == len(table)
    # ... and they are the tasks the public sampler gives, for every meta-iteration
    cfg = load_config("paper", TINY + [f"meta.tasks={J}", f"meta.meta_iterations={M}"])
    tasks = sample_training_tasks(cfg, run_key(SEED), 0, M)
    want = jax.vmap(jax.vmap(task_fingerprint))(tasks)
    np.testing.assert_array_equal(np.asarray(want), meta_prints)
    assert len(np.unique(meta_prints)) == M * J  # every task is a fresh draw


def test_unseen_tasks_never_appear_in_training(reference_runs):
    cfg = load_config("paper", TINY + [f"meta.tasks={J}", f"meta.meta_iterations={M}"])
    key = run_key(SEED)
    n_unseen = 20
    unseen = sample_unseen_tasks(cfg, key, n_unseen)
    trained = sample_training_tasks(cfg, key, 0, M)
    # no unseen realization equals any training realization, array by array
    u_req = np.asarray(unseen.env.request_time).reshape(n_unseen, -1)
    t_req = np.asarray(trained.env.request_time).reshape(M * J, -1)
    u_act = np.asarray(unseen.pattern.activity).reshape(n_unseen, -1)
    t_act = np.asarray(trained.pattern.activity).reshape(M * J, -1)
    same_req = (u_req[:, None, :] == t_req[None, :, :]).all(-1)
    same_pattern = (u_act[:, None, :] == t_act[None, :, :]).all(-1)
    assert not same_req.any() and not same_pattern.any()
    # the guard the adaptation study runs, on the run's own record ...
    with np.load(reference_runs / "meta" / "tasks.npz") as z:
        rec_keys, rec_prints = z["keys"], z["fingerprints"]
    u_keys = np.asarray(jax.random.key_data(unseen_task_keys(key, n_unseen)))
    u_prints = np.asarray(jax.vmap(task_fingerprint)(unseen))
    check_unseen(u_keys, u_prints, rec_keys, rec_prints)
    assert not np.isin(u_prints, rec_prints).any()
    # ... which does refuse a task that was trained on (positive controls)
    leaked = u_keys.copy()
    leaked[3] = rec_keys[7, 1]
    with pytest.raises(ValueError, match="unseen task 3: it was used in training"):
        check_unseen(leaked, u_prints, rec_keys, rec_prints)
    prints = u_prints.copy()
    prints[5] = rec_prints[2, 0]
    with pytest.raises(ValueError, match="unseen task 5"):
        check_unseen(u_keys, prints, rec_keys, rec_prints)


def test_adaptation_summary_and_json_line(reference_runs):
    out = reference_runs / "adapt"
    doc = json.loads((out / "run.json").read_text())
    s = doc["summary"]
    assert s["tasks"] == T and s["seeds"] == S and s["iterations"] == I and s["init"] == "meta"
    table = pd.read_parquet(out / "metrics.parquet")
    assert len(table) == T * S * I
    oracle = json.loads((out / "oracle.json").read_text())
    assert len(oracle) == T and all(o["proven"] for o in oracle)  # tiny worlds: exact
    # the summary is the curves' (recomputed here from the table)
    from uavmeta.meta.adapt import adaptation_summary

    curves = table.sort_values(["task", "seed", "iteration"])["G"].to_numpy()
    again = adaptation_summary(
        curves.reshape(T, S, I), np.array([o["utility"] for o in oracle]), "meta"
    )
    assert again == s
    assert 0 <= s["converged"] <= T * S
    assert all(1 <= c <= I for c in s["per_curve"]["convergence_iteration"])
    for f in ("curves.png", "config.yaml", "checkpoint.npz"):
        assert (out / f).is_file(), f


# ----------------------------------------------------------------------- TensorBoard


def _scalars_match_the_table(tb: Path, run: Path, columns) -> dict:
    """Every metric column of run/metrics.parquet is a tag of the event files in `tb`,
    logged once per iteration with the mean over that iteration's rows; returns the
    scalars."""
    from uavmeta.runner.tensorboard import read_scalars

    scalars = read_scalars(tb)
    table = pd.read_parquet(run / "metrics.parquet")
    assert sorted(scalars) == sorted(columns)
    means = table.groupby("iteration")[list(columns)].mean()
    for col in columns:
        steps = [step for step, _ in scalars[col]]
        assert sorted(steps) == list(means.index), col  # every iteration, each once
        got = dict(scalars[col])
        np.testing.assert_allclose(
            [got[i] for i in means.index], means[col].to_numpy(), rtol=1e-6, err_msg=col
        )
    return scalars


META_COLUMNS = ("meta_loss", "G_inner", "G_outer", "critic_loss", "actor_loss")
META_COLUMNS += ("entropy", "v0", "grad_norm")
UPDATE_COLUMNS = ("G", "critic_loss", "actor_loss", "entropy", "v0", "grad_norm")


def test_tensorboard_logs_mirror_the_metrics_tables(reference_runs):
    """Tags are the metric columns, steps the table's iterations (the meta-iteration,
    pretrain's VD-RL update, adapt's iteration with the mean over tasks x seeds)."""
    base = reference_runs
    meta = _scalars_match_the_table(base / "meta-tb", base / "meta", META_COLUMNS)
    assert len(meta["G_outer"]) == M
    pre = _scalars_match_the_table(base / "pre-tb", base / "pre", UPDATE_COLUMNS)
    assert len(pre["G"]) == M * J * 2
    adapt = _scalars_match_the_table(base / "adapt-tb", base / "adapt", UPDATE_COLUMNS)
    assert len(adapt["G"]) == I


@pytest.mark.parametrize(
    "args",
    [
        ["meta-train", "--tasks", "2"],
        ["pretrain", "--tasks", "2"],
        ["adapt", "--init", "random"],
        ["train", "--algo", "random"],
    ],
)
def test_a_tensorboard_path_that_is_a_file_is_refused(tmp_path, args):
    (tmp_path / "tb").write_text("not a folder")
    out = tmp_path / "run"
    res = _cli([*args, "--out", out, "--tensorboard", tmp_path / "tb", *_sets()])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "--tensorboard" in lines[0] and "is a file" in lines[0], lines
    assert not out.exists() and (tmp_path / "tb").read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tb"]


def test_folders_inside_a_new_run_directory_come_with_the_run(tmp_path):
    """--tensorboard out/tb (or --oracle-cache out/cache) of a new run: making the
    folder's parent before the run would make --out exist, and the run refuse it."""
    from uavmeta.cli._app import added_folder

    out = tmp_path / "run"
    assert added_folder(out / "cache", "--oracle-cache", out) == out / "cache"
    assert not out.exists()  # nothing made yet: the run directory comes first
    added_folder(tmp_path / "beside" / "cache", "--oracle-cache", out)
    assert (tmp_path / "beside").is_dir()  # outside the run: its parent is made at once
    args = ["train", "--algo", "random", "--seeds", "1", "--iterations", "2", *_sets()]
    res = _cli([*args, "--out", out, "--tensorboard", out / "tb", "--quiet"])
    assert res.exit_code == 0, res.output
    assert (out / "run.json").is_file() and any((out / "tb").iterdir())


# ---------------------------------------------------------------- resume after SIGKILL


def test_meta_train_resumes_bit_identically_after_sigkill(reference_runs, tmp_path, xla_cache):
    """... and its TensorBoard log holds every meta-iteration once: the chunks run after
    the last checkpoint, logged before the kill, are not logged again on --resume."""
    out, tb = tmp_path / "meta", tmp_path / "meta-tb"
    _kill_then_resume([*_meta_argv(out), "--tensorboard", str(tb)], out, _env(xla_cache), 0)
    _same_files(
        reference_runs / "meta",
        out,
        ["metrics.parquet", "init.npz", "tasks.npz", "run.json"],
    )
    _scalars_match_the_table(tb, out, META_COLUMNS)


@pytest.mark.slow  # meta-train's kill test covers the shared driver in the default suite
def test_pretrain_resumes_bit_identically_after_sigkill(reference_runs, tmp_path, xla_cache):
    out, tb = tmp_path / "pre", tmp_path / "pre-tb"
    # from flags this time (the same as the meta run's): the same tasks, the same run
    argv = [*_meta_argv(out, "pretrain"), "--tensorboard", str(tb)]
    _kill_then_resume(argv, out, _env(xla_cache), 1)
    _same_files(
        reference_runs / "pre", out, ["metrics.parquet", "init.npz", "tasks.npz", "run.json"]
    )
    _scalars_match_the_table(tb, out, UPDATE_COLUMNS)


@pytest.mark.slow  # meta-train's kill test covers the shared driver in the default suite
def test_adapt_resumes_bit_identically_after_sigkill(reference_runs, tmp_path, xla_cache):
    out, tb = tmp_path / "adapt", tmp_path / "adapt-tb"
    argv = _adapt_argv(str(reference_runs / "meta"), out, reference_runs / "oracle")
    _kill_then_resume([*argv, "--tensorboard", str(tb)], out, _env(xla_cache), 2)
    _same_files(reference_runs / "adapt", out, ["metrics.parquet", "run.json"])
    _scalars_match_the_table(tb, out, UPDATE_COLUMNS)


def test_adapt_from_three_initialisations_share_tasks_and_episode_keys(
    reference_runs, tmp_path, xla_cache
):
    """random and pre start elsewhere but train on the same unseen tasks; a run started
    from the meta initialisation's parameters is the meta study again, bit for bit."""
    env = _env(xla_cache)
    out = tmp_path / "random"
    argv = _adapt_argv("random", out, reference_runs / "oracle")
    argv += ["--like", str(reference_runs / "meta")]
    res = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    last = json.loads(res.stdout.strip().splitlines()[-1])
    for k in (
        "init",
        "convergence_iteration_mean",
        "convergence_iteration_ci95",
        "converged",
        "iterations_to_95pct_oracle_mean",
        "final_G_mean",
        "final_G_ci95",
        "G_over_oracle_mean",
        "tasks",
        "seeds",
    ):
        assert k in last, k
    assert last["init"] == "random" and last["tasks"] == T and last["seeds"] == S
    ref = json.loads((reference_runs / "adapt" / "oracle.json").read_text())
    assert json.loads((out / "oracle.json").read_text()) == [
        {**o, "cached": True} for o in ref
    ]  # the same unseen tasks, served from the cache
    g_meta = pd.read_parquet(reference_runs / "adapt" / "metrics.parquet")["G"]
    g_rand = pd.read_parquet(out / "metrics.parquet")["G"]
    assert not np.array_equal(g_meta.to_numpy(), g_rand.to_numpy())


def test_sigint_checkpoints_and_prints_the_resume_command(tmp_path, xla_cache):
    out = tmp_path / "meta"
    # one compiled program serves every M (the limit is an argument), so this long run
    # starts from the cache the reference run filled
    argv = [a for a in _meta_argv(out, m=100_000) if a != "--quiet"]
    proc = subprocess.Popen(argv, env=_env(xla_cache), stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 600
    while not (out / "checkpoint.npz").exists():
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    time.sleep(0.3)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert time.monotonic() - t0 < 10.0
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("SIGINT: stopped, checkpoint at iteration "), last
    assert last.endswith("--resume") and "uavmeta meta-train" in last, last
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"


# ------------------------------------------------------------------------ bad input


# A stand-in for a uavmeta process that runs a directory: it holds the .lock's flock.
HOLD_LOCK = (
    "import fcntl, os, sys, time\n"
    "fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)\n"
    "fcntl.flock(fd, fcntl.LOCK_EX)\n"
    "print('locked', flush=True)\n"
    "time.sleep(120)\n"
)


def _cli(args):
    from typer.testing import CliRunner

    from uavmeta.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["meta-train", "--tasks", "0"], "--tasks"),
        (["meta-train", "--meta-iterations", "-3"], "--meta-iterations"),
        (["meta-train", "--set", "meta.correction=dice"], "meta.correction"),
        (["meta-train", "--tasks", "1", "--set", "meta.correction=score"], "meta.tasks >= 2"),
        (["meta-train", "--set", "meta.alpha_a=-1"], "meta.alpha_a"),
        (["meta-train", "--set", "meta.inner_steps=0"], "meta.inner_steps"),
        (["meta-train", "--seed", "-1"], "--seed"),
        (["meta-train", "--set", "algo.name=iac"], "algo.name"),
        (["pretrain", "--set", "meta.first_order=maybe"], "meta.first_order"),
        (["adapt", "--init", "nowhere"], "--init"),
        (["adapt", "--init", "Random", "--like", "nowhere"], "--init: 'Random' is neither"),
        (["adapt", "--init", "random", "--unseen-tasks", "0"], "--unseen-tasks"),
        (["adapt", "--init", "random", "--seeds", "0"], "--seeds"),
        (["adapt", "--init", "random", "--seeds", "10000000000000"], "--unseen-tasks x --seeds"),
        (["adapt", "--init", "random", "--oracle-seconds", "0"], "--oracle-seconds"),
        (["adapt", "--init", "random", "--oracle-nodes", "0"], "--oracle-nodes"),
    ],
)
def test_bad_input_is_refused_with_one_line_naming_the_field(tmp_path, args, field):
    out = tmp_path / "run"
    res = _cli([*args, "--out", out])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and field in lines[0], res.output
    assert not out.exists()


def test_the_first_ten_percent_counts_as_many_iterations_as_the_last():
    from uavmeta.meta.runs import head_mean
    from uavmeta.runner.metrics import tail_mean

    x = np.arange(55.0)  # 10% of 55 is 6 iterations at either end (docs/model.md 5.12)
    assert head_mean(x) == np.mean(x[:6]) and tail_mean(x) == np.mean(x[-6:])
    assert head_mean([3.0]) == 3.0


def test_a_score_correction_with_one_task_is_refused_from_python_too(tmp_path):
    # The rule of new runs lives in the meta layer, not only in the CLI: from Python the
    # same run would have used a zero baseline, another estimator.
    from uavmeta.meta.runs import meta_train_run

    cfg = load_config("paper", TINY + ["meta.tasks=1", "meta.correction=score"])
    with pytest.raises(RunError, match=r"'score' needs meta.tasks >= 2"):
        meta_train_run(cfg, 0, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_an_initialisation_folder_that_is_no_meta_run_is_refused_naming_it(tmp_path):
    from uavmeta.meta.runs import read_run_json

    with pytest.raises(RunError, match="not a run directory"):
        read_run_json(tmp_path / "nowhere")
    (tmp_path / "run.json").write_text("{not json")
    with pytest.raises(RunError, match="run.json.*unreadable"):
        read_run_json(tmp_path)
    (tmp_path / "run.json").write_text(json.dumps({"status": "complete"}))
    with pytest.raises(RunError, match="not a meta-learning run"):
        read_run_json(tmp_path)
    (tmp_path / "run.json").write_text(json.dumps({"status": "complete", "kind": "train"}))
    with pytest.raises(RunError, match="is a train run; expected meta-train or pretrain"):
        read_run_json(tmp_path, kinds=("meta-train", "pretrain"))
    assert read_run_json(tmp_path)["kind"] == "train"


def test_refusals_that_need_a_run_directory(reference_runs, tmp_path):
    meta = reference_runs / "meta"
    res = _cli(
        ["adapt", "--init", meta, "--out", tmp_path / "a", "--set", "network.actor_hidden=[4]"]
    )
    assert res.exit_code == 2 and "network.actor_hidden" in res.output, res.output
    res = _cli(["adapt", "--init", meta, "--out", tmp_path / "a", "--seed", "3"])
    assert res.exit_code == 2 and "--seed" in res.output, res.output
    res = _cli(["adapt", "--init", reference_runs / "adapt", "--out", tmp_path / "a"])
    assert res.exit_code == 2 and "adapt run" in res.output, res.output
    res = _cli(["pretrain", "--meta", meta, "--tasks", "3", "--out", tmp_path / "p"])
    assert res.exit_code == 2 and "--tasks" in res.output, res.output
    stopped = tmp_path / "stopped-meta"  # an interrupted meta-train run, as --init has it
    stopped.mkdir()
    (stopped / "config.yaml").write_bytes((meta / "config.yaml").read_bytes())
    doc = json.loads((meta / "run.json").read_text())
    (stopped / "run.json").write_text(json.dumps({**doc, "status": "interrupted"}))
    res = _cli(["pretrain", "--meta", stopped, "--out", tmp_path / "p"])
    assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
    assert "--meta: " in res.stderr and "is not complete (status interrupted)" in res.stderr
    assert f"--out {stopped} " in res.stderr and res.stderr.rstrip().endswith("--resume")
    assert not (tmp_path / "p").exists()
    # A meta-train run whose config.yaml was edited is refused by pretrain --meta (it
    # would pre-train on other tasks), adapt --init and adapt --like alike: run.json's
    # digest of the file as written no longer matches.
    edited = tmp_path / "edited-meta"
    shutil.copytree(meta, edited)
    text = (edited / "config.yaml").read_text()
    (edited / "config.yaml").write_text(text.replace(f"tasks: {J}\n", "tasks: 3\n", 1))
    assert (edited / "config.yaml").read_text() != text
    init_random = ["adapt", "--init", "random", "--like", edited]
    for argv in (["pretrain", "--meta", edited], ["adapt", "--init", edited], init_random):
        res = _cli([*argv, "--out", tmp_path / "p"])
        assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
        assert "config.yaml' has changed since the run wrote it" in res.stderr, res.stderr
        assert not (tmp_path / "p").exists()
    # In a run from before the digest, the same edit is caught by the task record.
    doc = json.loads((edited / "run.json").read_text())
    doc.pop("config_sha256")
    (edited / "run.json").write_text(json.dumps(doc))
    for argv in (["pretrain", "--meta", edited], ["adapt", "--init", edited]):
        res = _cli([*argv, "--out", tmp_path / "p"])
        assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
        assert "config.yaml says meta.meta_iterations=" in res.stderr, res.stderr
        assert "meta.tasks=3, but run.json has" in res.stderr and f"{J} tasks" in res.stderr
        assert not (tmp_path / "p").exists()
    res = _cli(["pretrain", "--meta", meta, "--set", "train.actor_lr=1", "--out", tmp_path / "p"])
    assert res.exit_code == 2 and "only run.* may be set" in res.stderr, res.output
    # adapt runs VD-RL, and a run fixes every section but train and run
    for args, said in (
        (["--init", "random", "--set", "algo.name=qmix"], "algo.name: adaptation runs vdrl"),
        (["--init", meta, "--set", "algo.lam=0.5"], "--set algo.lam=0.5: not with --init RUN"),
        (["--init", meta, "--set", "meta.beta=0.1"], "which fixes every section but train"),
    ):
        res = _cli(["adapt", *args, "--out", tmp_path / "a"])
        assert res.exit_code == 2 and said in res.stderr, (args, res.output)
    res = _cli(["meta-train", "--out", meta, *_sets()])
    assert res.exit_code == 2 and "exists" in res.output, res.output
    res = _cli(
        [
            "meta-train",
            "--out",
            meta,
            "--resume",
            "--tasks",
            J,
            "--meta-iterations",
            M,
            "--seed",
            SEED,
            *_sets(),
        ]
    )
    assert res.exit_code == 2 and "already complete" in res.output, res.output
    assert not (tmp_path / "a").exists() and not (tmp_path / "p").exists()
    # an incomplete run is not an initialisation, and resuming it with another config fails
    part = tmp_path / "partial"
    shutil.copytree(meta, part)
    doc = json.loads((part / "run.json").read_text())
    (part / "run.json").write_text(json.dumps({**doc, "status": "interrupted"}))
    (part / "init.npz").unlink()
    res = _cli(["adapt", "--init", part, "--out", tmp_path / "a"])
    assert res.exit_code == 2 and "not complete" in res.output and "--resume" in res.output
    res = _cli(["adapt", "--init", "random", "--like", part, "--out", tmp_path / "a"])
    assert res.exit_code == 2 and "not complete" in res.output and "--resume" in res.output
    # while another process runs it, its resume command would be refused: say so instead
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(part / ".lock")], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        res = _cli(["pretrain", "--meta", part, "--out", tmp_path / "p"])
        assert res.exit_code == 2 and "another uavmeta process is running it" in res.output
        assert "--resume" not in res.output, res.output
    finally:
        holder.kill()
        holder.wait()
    # a diverged run would diverge again on resume, bit for bit: it is run again instead
    (part / "run.json").write_text(json.dumps({**doc, "status": "diverged", "iteration": 7}))
    for argv in (["adapt", "--init", part], ["pretrain", "--meta", part]):
        res = _cli([*argv, "--out", tmp_path / "p"])
        assert res.exit_code == 2 and "diverged: a non-finite value after iteration 7" in (
            res.stderr
        ), res.output
        assert "--force" in res.stderr and "--resume" not in res.stderr, res.stderr
    args = ["meta-train", "--out", part, "--resume", "--tasks", J, "--meta-iterations", M]
    res = _cli([*args, "--seed", SEED, *_sets(["meta.beta=0.5"])])
    assert res.exit_code == 2 and "meta.beta" in res.output, res.output
    res = _cli([*args, "--seed", SEED + 1, *_sets()])
    assert res.exit_code == 2 and "seed" in res.output, res.output
    # --preset beside a run directory is refused even when it names the default, which
    # the run's own config would silently have replaced
    for argv in (["adapt", "--init", meta], ["pretrain", "--meta", meta]):
        res = _cli([*argv, "--preset", "paper", "--out", tmp_path / "p"])
        assert res.exit_code == 2 and res.stderr.startswith("error: --preset: not with --"), (
            argv,
            res.output,
        )
        assert not (tmp_path / "p").exists()


def test_an_adaptation_resumes_only_with_the_oracle_limits_it_started_with(
    reference_runs, tmp_path
):
    """The oracle's limits make G/oracle and the iterations to 95% of it: resuming with
    others would end unlike the uninterrupted run, and run.json would name the old ones."""
    part = tmp_path / "adapt"
    shutil.copytree(reference_runs / "adapt", part)
    doc = json.loads((part / "run.json").read_text())
    assert doc["oracle_seconds"] == 5.0 and doc["oracle_nodes"] is None
    (part / "run.json").write_text(json.dumps({**doc, "status": "interrupted"}))
    argv = _adapt_argv(str(reference_runs / "meta"), part, reference_runs / "oracle")[3:]
    for flag, value, said in (
        ("--oracle-seconds", "2", "has oracle_seconds 5.0, this command 2.0"),
        ("--oracle-nodes", "1000", "has oracle_nodes null, this command 1000"),
    ):
        args = [*argv, "--resume"]
        if flag in args:
            args[args.index(flag) + 1] = value
        else:
            args += [flag, value]
        res = _cli(args)
        assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
        assert said in res.stderr, res.stderr
    assert json.loads((part / "run.json").read_text())["status"] == "interrupted"
    # run.json holds the limits, the checkpoint does not (as checkpoints of 161682d and
    # before): a run stopped by that code resumes with the same command
    with np.load(part / "checkpoint.npz") as z:
        header = json.loads(bytes(z["__header__"]).decode())
    assert "oracle_seconds" not in header and header["kind"] == "adapt"
    res = _cli([*argv, "--resume"])
    assert res.exit_code == 0, res.output
    assert json.loads((part / "run.json").read_text())["status"] == "complete"
    _same_files(reference_runs / "adapt", part, ["metrics.parquet", "run.json"])


def test_damaged_or_wrong_kind_runs_are_refused_in_one_line(reference_runs, tmp_path):
    meta = tmp_path / "meta"
    shutil.copytree(reference_runs / "meta", meta)
    (meta / "init.npz").write_bytes((meta / "init.npz").read_bytes()[:100])
    res = _cli(["adapt", "--init", meta, "--out", tmp_path / "a"])
    assert res.exit_code == 2 and "init.npz': unreadable" in res.output, res.output
    (meta / "config.yaml").write_text("meta: [")
    res = _cli(["adapt", "--init", "random", "--like", meta, "--out", tmp_path / "a"])
    assert res.exit_code == 2 and "config.yaml': not valid YAML" in res.output, res.output
    res = _cli(["evaluate", reference_runs / "meta"])
    assert res.exit_code == 2 and "is a meta-train run; expected a train run" in res.output
    assert not (tmp_path / "a").exists()


# ------------------------------------------------------------- paired comparisons


def _summary(
    init: str, per_curve: dict, tasks: int = 2, seeds: int = 3, iterations: int = 200
) -> dict:
    return {
        "init": init, "tasks": tasks, "seeds": seeds, "iterations": iterations,
        "per_curve": per_curve,
    }  # fmt: skip


def test_compare_adaptations_pairs_curve_by_curve_with_the_task_as_the_unit():
    # The seeds of one unseen task share its layout, requests and oracle: the intervals
    # are over the task means, not over the curves as if independent (trial 35).
    from uavmeta.meta.adapt import COMPARED, compare_adaptations
    from uavmeta.stats import mean_ci95

    a = {
        "convergence_iteration": [50, 60, 55, 65, 60, 70],  # tasks' means 55, 60, 65
        "iterations_to_95pct_oracle": [10, 20, 30, 40, 50, 60],
        "final_G": [0.5, 0.6, 0.7, 0.8, 0.9, 1.0],
        "G_over_oracle": [1.0] * 6,
    }
    b = {
        "convergence_iteration": [100, 100, 100, 100, 100, 100],
        "iterations_to_95pct_oracle": [20, 20, 20, 20, 20, 20],
        "final_G": [0.5, 0.5, 0.5, 0.5, 0.5, 0.5],
        "G_over_oracle": [1.0] * 6,
    }
    sa, sb = _summary("meta", a, tasks=3, seeds=2), _summary("pre", b, tasks=3, seeds=2)
    cmp = compare_adaptations(sa, sb)
    assert cmp["a_init"] == "meta" and cmp["b_init"] == "pre" and cmp["curves"] == 6
    assert cmp["interval_unit"] == "task"
    conv = cmp["convergence_iteration"]
    assert conv["difference_mean"] == pytest.approx(-40.0)
    assert conv["ratio_of_means"] == pytest.approx(0.6)
    assert conv["a_lower"] == 6  # counted over the curves
    lo, hi = conv["difference_ci95"]
    assert (lo, hi) == pytest.approx(mean_ci95([-45.0, -40.0, -35.0])[1:])  # 3 tasks
    pooled = mean_ci95(np.subtract(a["convergence_iteration"], 100.0))  # 6 curves
    assert hi - lo > 1.5 * (pooled[2] - pooled[1])
    r_lo, r_hi = conv["ratio_ci95"]  # b has no spread: Fieller's is the t-interval / 100
    assert (r_lo, r_hi) == pytest.approx((0.6 + lo / 100 + 0.4, 0.6 + hi / 100 + 0.4))
    reach = cmp["iterations_to_95pct_oracle"]
    assert reach["ratio_of_means"] == pytest.approx(35.0 / 20.0) and reach["a_lower"] == 1
    same = cmp["G_over_oracle"]  # identical curves: no spread, a point interval
    assert same["difference_ci95"] == [0.0, 0.0] and same["ratio_ci95"] == [1.0, 1.0]
    assert set(COMPARED) <= set(cmp)
    # one task: its seeds are the unit
    one = compare_adaptations(_summary("meta", a, 1, 6), _summary("pre", b, 1, 6))
    assert one["interval_unit"] == "seed"
    assert one["convergence_iteration"]["difference_ci95"] == pytest.approx(pooled[1:])
    with pytest.raises(ValueError, match="seeds 2 against 3"):
        compare_adaptations(sa, _summary("pre", b, tasks=2, seeds=3))


def test_adaptation_intervals_are_over_the_unseen_tasks():
    # Two seeds of each of three tasks, the seeds of a task alike: 6 curves, 3 units.
    from uavmeta.meta.adapt import adaptation_summary
    from uavmeta.stats import mean_ci95

    levels = np.array([0.5, 0.6, 0.7])
    noise = np.array([[0.01, -0.01]] * 3)
    curves = np.broadcast_to((levels[:, None] + noise)[..., None], (3, 2, 200))
    s = adaptation_summary(curves, np.ones(3), "x")
    assert s["interval_unit"] == "task" and s["tasks"] == 3
    assert s["final_G_mean"] == pytest.approx(levels.mean())
    assert s["final_G_ci95"] == pytest.approx(mean_ci95(levels)[1:])
    assert s["G_over_oracle_ci95"] == pytest.approx(mean_ci95(levels)[1:])
    pooled = mean_ci95((levels[:, None] + noise).ravel())
    assert s["final_G_ci95"][1] - s["final_G_ci95"][0] > 1.5 * (pooled[2] - pooled[1])
    one = adaptation_summary(curves[:1], np.ones(1), "x")  # one task: over its seeds
    assert one["interval_unit"] == "seed"
    assert one["final_G_ci95"] == pytest.approx(mean_ci95(0.5 + noise[0])[1:])


def test_compare_adaptation_groups_pools_the_curves_and_keeps_each_pair():
    from uavmeta.meta.adapt import COMPARED, compare_adaptation_groups, compare_adaptations
    from uavmeta.stats import mean_ci95

    def curves(conv, final):
        return {
            "convergence_iteration": conv,
            "iterations_to_95pct_oracle": [100] * 6,
            "final_G": final,
            "G_over_oracle": [1.0] * 6,
        }

    # Layout 1: A converges in about half of B's iterations; layout 2: in as many.
    p1 = (_summary("meta", curves([50, 55, 60, 65, 70, 75], [0.8] * 6)),
          _summary("random", curves([100, 120, 110, 130, 100, 150], [0.7] * 6)))  # fmt: skip
    p2 = (_summary("meta", curves([100] * 6, [0.6, 0.7] * 3)),
          _summary("random", curves([100] * 6, [0.7] * 6)))  # fmt: skip
    cmp = compare_adaptation_groups([p1, p2])
    assert cmp["pairs"] == 2 and cmp["curves"] == 12 and cmp["a_init"] == "meta"
    conv = cmp["convergence_iteration"]
    assert conv["ratio_of_means"] == pytest.approx((375 + 600) / (710 + 600))
    assert conv["a_mean"] == pytest.approx(975 / 12) and conv["a_lower"] == 6
    # The unit is the pair (one meta-training run): two pairs as unlike as layout 1's
    # 0.53 and layout 2's 1 do not tell the mean of B from 0, so the ratio has no
    # interval, and the difference's spans both (layout 1's -55.8 iterations, layout
    # 2's 0). The 12 pooled curves as independent would give about (-45, -11).
    assert all(math.isnan(v) for v in conv["ratio_ci95"])
    d_lo, d_hi = conv["difference_ci95"]
    assert d_lo <= -56 and d_hi >= 0
    assert (d_lo, d_hi) == pytest.approx(
        mean_ci95([375 / 6 - 710 / 6, 0.0], bounds=(-150.0, 150.0))[1:]  # 50..200
    )
    final = cmp["final_G"]
    assert final["difference_mean"] == pytest.approx((6 * 0.1 - 3 * 0.1) / 12)
    assert cmp["per_pair"][0] == compare_adaptations(*p1)
    assert set(COMPARED) <= set(cmp)
    with pytest.raises(ValueError, match="different initialisations: meta against pre"):
        compare_adaptation_groups([p1, (p2[0], {**p2[1], "init": "pre"})])
    with pytest.raises(ValueError, match="pair 2: the studies are not paired"):
        compare_adaptation_groups([p1, (p2[0], {**p2[1], "seeds": 2})])
    longer = tuple({**x, "iterations": x["iterations"] + 100} for x in p2)
    with pytest.raises(ValueError, match="pair 2: .* iterations against .* in pair 1"):
        compare_adaptation_groups([p1, longer])  # paired within, not with each other


def test_single_and_pooled_comparisons_leave_out_the_same_non_finite_curves():
    from uavmeta.meta.adapt import compare_adaptation_groups, compare_adaptations

    def curves(ratio):
        return {
            "convergence_iteration": [100] * 6,
            "iterations_to_95pct_oracle": [100] * 6,
            "final_G": [0.5] * 6,
            "G_over_oracle": ratio,
        }

    # Curve 3's task has oracle G 0 (G / oracle NaN in study a); curve 6's is inf in b.
    a = _summary("meta", curves([0.9, 0.8, math.nan, 0.9, 0.8, 0.9]))
    b = _summary("random", curves([1.0, 1.0, 1.0, 0.7, 1.0, math.inf]))
    one = compare_adaptations(a, b)["G_over_oracle"]
    pooled = compare_adaptation_groups([(a, b)])["G_over_oracle"]
    assert one["a_mean"] == pytest.approx(3.4 / 4) and one["b_mean"] == pytest.approx(3.7 / 4)
    assert one["difference_mean"] == pytest.approx(-0.3 / 4)
    assert one["ratio_of_means"] == pytest.approx(3.4 / 3.7) and one["a_lower"] == 3
    for key in ("a_mean", "b_mean", "difference_mean", "ratio_of_means", "a_lower"):
        assert pooled[key] == pytest.approx(one[key]), key
    assert all(math.isfinite(v) for v in one["difference_ci95"] + pooled["difference_ci95"])


def _altered_adapt_run(reference_runs: Path, out: Path, **changes) -> Path:
    """A copy of the reference adapt run whose run.json has `changes` applied (no
    training: the comparison reads only run.json, config.yaml and oracle.json)."""
    out.mkdir()
    for name in ("config.yaml", "run.json", "oracle.json"):
        (out / name).write_bytes((reference_runs / "adapt" / name).read_bytes())
    doc = json.loads((out / "run.json").read_text())
    for key, value in changes.items():
        doc[key] = value
    (out / "run.json").write_text(json.dumps(doc))
    return out


def test_adapt_compare_prints_the_paired_differences(reference_runs, tmp_path):
    ref = json.loads((reference_runs / "adapt" / "run.json").read_text())
    summary = json.loads(json.dumps(ref["summary"]))
    summary["init"] = "random"
    # (a run of I = 40 iterations cannot converge: every count is 40, in both)
    summary["per_curve"]["final_G"] = [g - 0.01 for g in summary["per_curve"]["final_G"]]
    other = _altered_adapt_run(reference_runs, tmp_path / "b", summary=summary, init="random")
    res = _cli(["adapt-compare", reference_runs / "adapt", other, "--json"])
    assert res.exit_code == 0, res.output
    cmp = json.loads(res.output.strip().splitlines()[-1])
    final = cmp["final_G"]
    assert cmp["a_init"] == "meta" and cmp["b_init"] == "random" and cmp["curves"] == T * S
    assert cmp["interval_unit"] == "task" and f"intervals over {T} tasks" in res.output
    assert final["difference_mean"] == pytest.approx(0.01)
    assert final["difference_ci95"] == pytest.approx([0.01, 0.01])
    assert final["a_lower"] == 0
    assert cmp["convergence_iteration"]["difference_mean"] == 0.0
    # A complete run whose summary is gone says so (it said "not complete (status complete)").
    bare = _altered_adapt_run(reference_runs, tmp_path / "c", summary={}, init="random")
    res = _cli(["adapt-compare", reference_runs / "adapt", bare])
    assert res.exit_code == 2 and "says complete but holds no summary" in res.stderr, res.output


def test_adapt_compare_pools_pairs_of_other_meta_training_runs(reference_runs, tmp_path):
    ref = json.loads((reference_runs / "adapt" / "run.json").read_text())

    def study(name, seed, init, shift):
        summary = json.loads(json.dumps(ref["summary"]))
        summary["init"] = init
        pc = summary["per_curve"]["convergence_iteration"]
        summary["per_curve"]["convergence_iteration"] = [c + shift for c in pc]
        return _altered_adapt_run(
            reference_runs, tmp_path / name, summary=summary, init=init, seed=seed
        )

    runs = [study("a0", SEED, "meta", 0), study("b0", SEED, "random", 10),
            study("a1", SEED + 1, "meta", 0), study("b1", SEED + 1, "random", 30)]  # fmt: skip
    res = _cli(["adapt-compare", *runs, "--json"])
    assert res.exit_code == 0, res.output
    assert "2 pairs of studies pooled" in res.output and "each pair alone" in res.output
    cmp = json.loads(res.output.strip().splitlines()[-1])
    conv = cmp["convergence_iteration"]
    assert cmp["pairs"] == 2 and cmp["curves"] == 2 * T * S
    assert conv["difference_mean"] == pytest.approx(-20.0)
    assert [p["convergence_iteration"]["difference_mean"] for p in cmp["per_pair"]] == (
        pytest.approx([-10.0, -30.0])
    )
    lines = lambda r: [ln for ln in r.output.strip().splitlines() if ln.strip()]  # noqa: E731
    odd = _cli(["adapt-compare", *runs[:3]])
    assert odd.exit_code == 2 and len(lines(odd)) == 1 and "in pairs" in odd.output, odd.output
    twice = _cli(["adapt-compare", *runs[:2], *runs[:2]])
    assert twice.exit_code == 2 and len(lines(twice)) == 1, twice.output
    assert "RUN_A (pair 2)" in twice.output and "same unseen tasks" in twice.output
    mixed = _cli(["adapt-compare", *runs[:2], runs[3], runs[2]])
    assert mixed.exit_code == 2 and "different initialisations" in mixed.output, mixed.output


def test_adapt_compare_refuses_runs_that_are_not_paired(reference_runs, tmp_path):
    def one_line(res, *words):
        lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
        assert res.exit_code == 2 and len(lines) == 1, res.output
        assert all(w in lines[0] for w in words), res.output

    adapt = reference_runs / "adapt"
    one_line(_cli(["adapt-compare", adapt, reference_runs / "meta"]), "RUN", "meta-train run")
    one_line(_cli(["adapt-compare", adapt, tmp_path / "nowhere"]), "RUN", "no run.json")
    one_line(_cli(["adapt-compare", adapt, adapt]), "RUN_B", "is RUN_A itself")
    one_line(_cli(["evaluate", adapt]), "RUN_DIR", "is an adapt run; expected a train run")
    seeded = _altered_adapt_run(reference_runs, tmp_path / "s", seed=SEED + 1)
    one_line(_cli(["adapt-compare", adapt, seeded]), "RUN_B", "seed")
    running = _altered_adapt_run(reference_runs, tmp_path / "r", status="running")
    one_line(_cli(["adapt-compare", running, adapt]), "RUN", "not complete")
    # the same tasks under another oracle line: G/oracle would not be paired
    other = _altered_adapt_run(reference_runs, tmp_path / "o", oracle_seconds=1.0)
    lines = json.loads((other / "oracle.json").read_text())
    lines[1]["utility"] *= 0.5
    (other / "oracle.json").write_text(json.dumps(lines))
    one_line(
        _cli(["adapt-compare", adapt, other]),
        "RUN_B",
        "another oracle G",
        "on task 1",
        "oracle limits 1.0 s, no node limit against 5.0 s, no node limit",
    )
    same = _altered_adapt_run(reference_runs, tmp_path / "same")  # the same limits
    (same / "oracle.json").write_text(json.dumps(lines))
    one_line(_cli(["adapt-compare", adapt, same]), "RUN_B", "same limits gave other answers")
    (other / "oracle.json").unlink()
    one_line(_cli(["adapt-compare", adapt, other]), "RUN", "oracle.json", "--force")
    # a summary cut short names its file and entry, not "a and b must pair up"
    doc = json.loads((adapt / "run.json").read_text())
    doc["summary"]["per_curve"]["final_G"] = doc["summary"]["per_curve"]["final_G"][:1]
    cut = _altered_adapt_run(reference_runs, tmp_path / "c", summary=doc["summary"])
    one_line(
        _cli(["adapt-compare", adapt, cut]),
        "RUN",
        "run.json",
        f"summary.per_curve.final_G must hold one value per curve (tasks x seeds = {T * S}), "
        "got 1 value ",
    )


def test_iterations_to_target_counts_like_the_convergence_iteration():
    """1-based, the iteration at which the first window that reaches the target ends:
    a curve at the target from the start reaches it at the window (50), as it converges
    there; ten iterations at 0 first move that to 60."""
    from uavmeta.meta.adapt import iterations_to_target
    from uavmeta.runner.metrics import convergence_iteration

    assert iterations_to_target(np.ones(100), 1.0) == 50 == convergence_iteration(np.ones(100))
    assert iterations_to_target(np.r_[np.zeros(10), np.ones(100)], 1.0) == 60
    assert iterations_to_target(np.zeros(100), 1.0) is None


def test_adaptation_intervals_stay_within_what_each_quantity_can_be():
    """Two curves, one settling at once and one never: the t-intervals reach far past
    0..I and [0, 1]; the summary clips them there."""
    from uavmeta.meta.adapt import adaptation_summary

    flat = np.full(200, 0.8)
    rising = np.linspace(0.0, 0.99, 200)
    s = adaptation_summary(np.stack([flat, rising])[:, None, :], np.array([0.8, 1.0]), "x")
    lo, hi = s["convergence_iteration_ci95"]
    assert 0.0 <= lo < s["convergence_iteration_mean"] < hi <= 200.0, s
    assert 0.0 <= s["final_G_ci95"][0] and s["final_G_ci95"][1] <= 1.0
    assert s["G_over_oracle_ci95"][0] >= 0.0
    from uavmeta.meta.adapt import compare_adaptations

    swapped = adaptation_summary(np.stack([rising, flat])[:, None, :], np.array([0.8, 1.0]), "y")
    diff = compare_adaptations(s, swapped)["convergence_iteration"]
    lo, hi = diff["difference_ci95"]
    assert -200.0 <= lo < diff["difference_mean"] < hi <= 200.0, diff  # differences of 0..I


def test_a_task_the_oracle_cannot_serve_is_left_out_of_the_oracle_quantities_alike():
    """A task of oracle G 0 has no G / oracle and no 95% of it to reach (its flat zero
    curves would "reach" it at once): `adapt` and `adapt-compare` both leave its curves
    out of those two quantities, and keep them in the others."""
    from uavmeta.meta.adapt import adaptation_summary, compare_adaptations

    rising = np.minimum(np.linspace(0.2, 1.2, 200), 0.9)  # settles on the oracle's 0.9
    curves = np.stack([np.stack([rising, rising * 0.9]), np.zeros((2, 200))])  # [T=2, S=2, I]
    s = adaptation_summary(curves, np.array([0.9, 0.0]), "x")
    assert s["oracle_zero_tasks"] == [1] and s["oracle_curves"] == 2
    finals = [float(np.mean(c[-20:])) for c in (rising, rising * 0.9)]
    assert s["G_over_oracle_mean"] == pytest.approx(np.mean(finals) / 0.9)
    assert s["reached_95pct_oracle"] == 1  # only the first curve gets to 0.855
    assert s["iterations_to_95pct_oracle_mean"] == pytest.approx(
        (s["per_curve"]["iterations_to_95pct_oracle"][0] + 200) / 2
    )
    assert np.isnan(s["per_curve"]["iterations_to_95pct_oracle"][2:]).all()
    # the convergence rule and final G keep every curve: a flat 0 converges at 50
    assert s["converged"] == 4 and s["per_curve"]["convergence_iteration"][2:] == [50, 50]
    assert s["final_G_mean"] == pytest.approx(np.mean([*finals, 0, 0]))
    other = adaptation_summary(curves * 0.5, np.array([0.9, 0.0]), "y")
    cmp = compare_adaptations(s, other)
    for name in ("G_over_oracle", "iterations_to_95pct_oracle"):
        assert cmp[name]["a_mean"] == pytest.approx(s[f"{name}_mean"]), name
        assert cmp[name]["b_mean"] == pytest.approx(other[f"{name}_mean"]), name


def test_a_non_finite_adaptation_names_its_unseen_task_and_seed():
    from uavmeta.meta.runs import _first_nonfinite

    codes = np.zeros((6, 4), np.int32)  # [P = 3 tasks x 2 seeds, n iterations]
    codes[3, 2] = 1  # run 3 = task 1, seed 1 (task-major), its 3rd iteration of the chunk
    said = _first_nonfinite(codes, 10, "iteration", seeds_per_task=2)
    assert said.endswith("at iteration 13 of unseen task 1, seed 1"), said
    assert _first_nonfinite(np.zeros((6, 4)), 0, "iteration", seeds_per_task=2) is None
