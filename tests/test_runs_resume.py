"""Runs a user can trust: checkpoints, resume after SIGKILL and Ctrl-C, determinism,
the non-finite guard, and refusals of checkpoints that belong to another run.

The subprocess tests run the real `uavmeta train` command on a tiny world with a
checkpoint after every chunk; they share a persistent XLA compilation cache so that
each process does not pay the full compile time.
"""

from __future__ import annotations

import io
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _subproc import another_process_holding
from uavmeta.algos.train import train_seeds
from uavmeta.config import load_config
from uavmeta.runner.checkpoints import (
    CheckpointError,
    config_differences,
    load_checkpoint,
    read_header,
    save_checkpoint,
)
from uavmeta.runner.loop import chunk_bounds
from uavmeta.runner.runs import RunError, load_run

TINY = [
    "world.n_drones=2",
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "network.actor_hidden=[16]",
    "network.critic_hidden=[16]",
    "network.mixer_embed=4",
    "network.mixer_hyper_hidden=8",
]
CHUNKED = ["run.chunk_iterations=20", "run.checkpoint_seconds=0"]
# The SIGKILL test's run: ten chunks, nine of them still to run after the first
# checkpoint. On a fast machine they can all end within the random kill moment (up to
# 0.3 s), so the kill may land in training or in the writing of the final files.
KILL_ITERATIONS = 200


def _env(tmp_cache: Path) -> dict:
    env = dict(os.environ)
    env["JAX_COMPILATION_CACHE_DIR"] = str(tmp_cache)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _train_argv(out: Path, iterations: int, extra=(), algo: str = "vdrl") -> list[str]:
    argv = [sys.executable, "-m", "uavmeta", "train", "--algo", algo, "--seeds", "2"]
    argv += ["--iterations", str(iterations), "--out", str(out)]
    for s in [*TINY, *CHUNKED]:
        argv += ["--set", s]
    return argv + list(extra)


@pytest.fixture(scope="module")
def xla_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("xla-cache")


def _same_run_files(a: Path, b: Path) -> None:
    ma, mb = pd.read_parquet(a / "metrics.parquet"), pd.read_parquet(b / "metrics.parquet")
    pd.testing.assert_frame_equal(ma, mb, check_exact=True)
    with np.load(a / "params.npz") as za, np.load(b / "params.npz") as zb:
        assert sorted(za.files) == sorted(zb.files)
        for k in za.files:
            np.testing.assert_array_equal(za[k], zb[k], err_msg=k)


def test_a_stop_in_python_waits_for_the_step_in_progress_and_a_second_stops_at_once():
    # From Python, raising at once left the step running: adapt's final files were
    # written after run.json said interrupted and the lock was gone, and a script hung
    # at exit until the chunk ended (trial 37).
    import threading

    from uavmeta.runner.loop import ChunkRunner, Stopped

    stops, done = [], []

    def step(seconds: float):
        time.sleep(seconds)
        done.append(seconds)

    def signal_me(after: float, times: int = 1) -> None:
        def send():
            for _ in range(times):
                time.sleep(after)
                signal.raise_signal(signal.SIGINT)

        threading.Thread(target=send, daemon=True).start()

    with pytest.raises(Stopped) as stopped:
        with ChunkRunner(stops.append, exit_process=False) as runner:
            signal_me(0.2)
            runner.call(step, 1.0)  # the first signal lets this end ...
            assert done == [1.0] and stops == []
            runner.call(step, 0.0)  # ... and stops before the next
    assert stopped.value.signum == signal.SIGINT and stops == [signal.SIGINT]
    assert done == [1.0] and stopped.value.__context__ is None
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    done.clear()
    with pytest.raises(Stopped):
        with ChunkRunner(stops.append, exit_process=False) as runner:
            signal_me(0.2, times=2)
            runner.call(step, 3.0)  # a second signal stops it at once
    assert done == [] and len(stops) == 2
    with pytest.raises(Stopped) as stopped:  # a scheduler's SIGTERM: at once (trial 38)
        with ChunkRunner(stops.append, exit_process=False) as runner:
            threading.Timer(0.2, signal.raise_signal, (signal.SIGTERM,)).start()
            runner.call(step, 3.0)
    assert stopped.value.signum == signal.SIGTERM and done == [] and len(stops) == 3

    # Once only the results remain to be written, a Ctrl-C lets the run complete and
    # still stops the caller, with nothing left to save (a loop over runs ends there).
    # A stderr whose reader is gone: the waiting line is dropped, the stop still happens
    # (a bare print raised BrokenPipeError and marked the run failed: trial 38).
    class Gone(io.StringIO):
        def write(self, text):
            raise BrokenPipeError

    real_stderr, sys.stderr = sys.stderr, Gone()
    try:
        with pytest.raises(Stopped):
            with ChunkRunner(stops.append, exit_process=False) as runner:
                signal_me(0.1)
                runner.call(time.sleep, 0.4)
                runner.call(time.sleep, 0.0)
    finally:
        sys.stderr = real_stderr
    assert len(stops) == 4
    written = []  # not `done`: the steps stopped at once above still end in the background
    with pytest.raises(Stopped):
        with ChunkRunner(stops.append, exit_process=False) as runner:
            runner.finishing = True
            signal_me(0.1)
            runner.call(lambda: (time.sleep(0.5), written.append("files")))
            runner.call(written.append, "run.json")  # both written
    assert written == ["files", "run.json"] and len(stops) == 4


def test_chunk_bounds_are_absolute():
    assert chunk_bounds(0, 45, 20) == [(0, 20), (20, 40), (40, 45)]
    assert chunk_bounds(27, 45, 20) == [(27, 40), (40, 45)]
    assert chunk_bounds(45, 45, 20) == []


def test_sigkill_at_a_random_moment_then_resume_is_bit_identical(tmp_path, xla_cache):
    """SIGKILL at a random point after the first checkpoint; --resume ends with metrics and
    parameters identical, bit for bit, to an uninterrupted run, and a --tensorboard log
    holding every iteration once (those run after the checkpoint are not logged twice)."""
    env = _env(xla_cache)
    ref = tmp_path / "ref"
    subprocess.run(
        _train_argv(ref, KILL_ITERATIONS, ["--quiet"]), env=env, check=True, capture_output=True
    )
    killed = tmp_path / "killed"
    extra = ["--quiet", "--tensorboard", str(tmp_path / "tb")]
    proc = subprocess.Popen(
        _train_argv(killed, KILL_ITERATIONS, extra),
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 300
    while not (killed / "checkpoint.npz").exists() and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    time.sleep(random.Random(0).uniform(0.0, 0.3))
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    # Whatever was on disk is consistent: the checkpoint loads, run.json parses.
    doc = json.loads((killed / "run.json").read_text())
    header = read_header(killed / "checkpoint.npz")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp dirs
    if doc["status"] != "complete":
        assert 0 < header["iteration"] <= KILL_ITERATIONS
        # A kill inside `finish` can leave final files written before run.json says
        # complete; readers must refuse such a run and name the resume command.
        with pytest.raises(RunError, match="--resume"):
            load_run(killed)
        res = subprocess.run(
            [*_train_argv(killed, KILL_ITERATIONS, extra), "--resume"],
            env=env,
            capture_output=True,
            text=True,
        )
        assert res.returncode == 0, res.stderr
    _same_run_files(ref, killed)

    # The narrowest window, made on purpose: every final file written, run.json not yet
    # complete. --resume starts from the last checkpoint and ends with the same files.
    in_finish = tmp_path / "in-finish"
    shutil.copytree(ref, in_finish)
    unfinished = json.loads((in_finish / "run.json").read_text())
    unfinished.update(status="running", iteration=KILL_ITERATIONS)
    (in_finish / "run.json").write_text(json.dumps(unfinished))
    with pytest.raises(RunError, match="--resume"):
        load_run(in_finish)
    res = subprocess.run(
        [*_train_argv(in_finish, KILL_ITERATIONS, ["--quiet"]), "--resume"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    assert json.loads((in_finish / "run.json").read_text())["status"] == "complete"
    _same_run_files(ref, in_finish)
    from uavmeta.runner.tensorboard import read_scalars

    g = read_scalars(tmp_path / "tb")["G"]
    assert sorted(step for step, _ in g) == list(range(1, KILL_ITERATIONS + 1))
    mean_g = pd.read_parquet(killed / "metrics.parquet").groupby("iteration")["G"].mean()
    np.testing.assert_allclose([v for _, v in sorted(g)], mean_g.to_numpy(), rtol=1e-6)


# -m slow: a whole training run; the ChunkRunner test above covers the rule itself
@pytest.mark.slow
def test_a_stop_in_python_raises_after_the_checkpoint_and_the_session_goes_on(tmp_path, xla_cache):
    # From Python (a notebook's kernel), Ctrl-C during train_run ended the whole process
    # with os._exit(130): no exception, every variable of the session lost (trial 36).
    out = tmp_path / "run"
    code = (
        "import json, signal, sys\n"
        "from uavmeta import load_config\n"
        "from uavmeta.runner import train_run\n"
        "from uavmeta.runner.loop import Stopped\n"
        f"cfg = load_config('paper', {[*TINY, *CHUNKED, 'train.iterations=100000']!r})\n"
        "try:\n"
        f"    train_run(cfg, 'vdrl', range(2), {str(out)!r}, progress=False)\n"
        "except Stopped as stop:\n"
        "    assert isinstance(stop, KeyboardInterrupt) and stop.signum == signal.SIGINT\n"
        "    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler\n"
        f"    doc = json.load(open({str(out / 'run.json')!r}))\n"
        "    print('alive', doc['status'], doc['iteration'] > 0, flush=True)\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code], env=_env(xla_cache), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 300
    while not (out / "checkpoint.npz").exists():
        assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    stdout, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert stdout == "alive interrupted True\n", (stdout, err)
    last = err.strip().splitlines()[-1]
    assert last.startswith("SIGINT: stopped, checkpoint at iteration "), err
    assert last.endswith("resume with: the same call with resume=True"), err


# -m slow: a whole training run; test_cli_config's pipe tests cover the stream itself
@pytest.mark.slow
def test_a_reader_of_stderr_that_goes_away_leaves_the_run_running(tmp_path, xla_cache):
    # `uavmeta train ... 2>&1 | head -1`: the progress bar's next line broke the pipe,
    # which killed the run (SIGPIPE) or failed it (trial 29); a bar is no reason to stop
    read, write = os.pipe()
    os.close(read)  # gone before the first line: every write to stderr breaks the pipe
    env = _env(xla_cache)
    del env["PYTHONUNBUFFERED"]  # stderr's buffer kept the bytes, and a later flush died
    try:
        # the decentralised trainer has a loop and a bar of its own (trial 30)
        for name, extra in (("run", []), ("dec", ["--decentralised"])):
            res = subprocess.run(
                _train_argv(tmp_path / name, 40, extra), env=env, stdout=subprocess.PIPE,
                stderr=write, text=True, timeout=300,
            )  # fmt: skip
            assert res.returncode == 0, (name, res)
            assert res.stdout.startswith("vdrl"), res.stdout
            assert json.loads((tmp_path / name / "run.json").read_text())["status"] == "complete"
    finally:
        os.close(write)


def test_sigint_during_compilation_and_training_saves_and_resumes(tmp_path, xla_cache):
    env = _env(tmp_path / "cold-cache")  # a cold cache: the first SIGINT lands in XLA
    out = tmp_path / "run"
    argv = _train_argv(out, 1500, ["--set", "run.chunk_iterations=5"])
    proc = subprocess.Popen(argv, env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "run.json").exists():  # created just before XLA starts compiling
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.02)
    time.sleep(0.3)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert time.monotonic() - t0 < 5.0, "did not stop within a few seconds"
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("SIGINT: stopped") and "--resume" in last, err
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"

    # Resume, let it train a while, interrupt again: a checkpoint with progress.
    proc = subprocess.Popen(
        [*argv, "--resume"], env=_env(xla_cache), stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 300
    while not (out / "checkpoint.npz").exists():
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    time.sleep(0.5)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert time.monotonic() - t0 < 5.0
    assert proc.returncode == 143, err
    m = re.search(r"checkpoint at iteration (\d+)/1500", err)
    assert m and int(m.group(1)) > 0, err
    assert read_header(out / "checkpoint.npz")["iteration"] == int(m.group(1))

    # A closed terminal or a dropped ssh session (SIGHUP) stops it the same way; it
    # killed the run with no checkpoint and left it "running" (trial 32).
    proc = subprocess.Popen(
        [*argv, "--resume"], env=_env(xla_cache), stderr=subprocess.PIPE, text=True
    )
    while json.loads((out / "run.json").read_text())["status"] != "running":
        assert time.monotonic() < deadline + 300 and proc.poll() is None
        time.sleep(0.05)
    time.sleep(1.0)
    proc.send_signal(signal.SIGHUP)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 129, err
    assert err.strip().splitlines()[-1].startswith("SIGHUP: stopped, checkpoint at"), err
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"


def test_nonfinite_guard_names_iteration_seed_and_quantity(tmp_path, xla_cache):
    out = tmp_path / "run"
    extra = [
        "--quiet",
        "--set",
        "train.optimizer=sgd",
        "--set",
        "train.actor_lr=1e30",
        "--set",
        "train.critic_lr=1e30",
        "--set",
        "run.chunk_iterations=1",
    ]
    res = subprocess.run(
        _train_argv(out, 50, extra), env=_env(xla_cache), capture_output=True, text=True
    )
    assert res.returncode == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    m = re.search(r"non-finite (.+) at iteration (\d+) of seed (\d+)", lines[0])
    assert m, lines[0]
    quantities, iteration, seed = m.group(1), int(m.group(2)), int(m.group(3))
    assert set(quantities.split(" and ")) <= {"loss", "gradient", "parameters"}
    assert seed in (0, 1)
    assert json.loads((out / "run.json").read_text())["status"] == "diverged"
    if iteration > 1:  # the last good checkpoint is intact and finite
        assert (
            f"last good checkpoint: {out / 'checkpoint.npz'} (iteration {iteration - 1})"
            in (lines[0])
        )
        with np.load(out / "checkpoint.npz") as z:
            for k in z.files:
                if k.startswith("state/") and z[k].dtype.kind == "f":
                    assert np.all(np.isfinite(z[k])), k
        assert read_header(out / "checkpoint.npz")["iteration"] == iteration - 1
    else:
        assert (
            "no iteration completed cleanly (the checkpoint holds the initial state)" in (lines[0])
        )
    # evaluate says it diverged; a resume would only diverge again
    res = subprocess.run(
        [sys.executable, "-m", "uavmeta", "evaluate", str(out)],
        env=_env(xla_cache),
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2, res.stderr
    assert "diverged: a non-finite value after iteration" in res.stderr, res.stderr
    assert "--force" in res.stderr and "--resume" not in res.stderr


@pytest.mark.parametrize(
    "algo",
    [
        "vdrl",
        pytest.param("iac", marks=pytest.mark.slow),
        pytest.param("qmix", marks=pytest.mark.slow),
        "random",
    ],
)
def test_same_seed_and_config_give_identical_metrics(algo):
    # Two separately built and compiled trainings (train_seeds keeps its program; these
    # are built apart), and train_seeds' own.
    import jax

    from uavmeta.algos.train import make_train, seed_keys

    cfg = load_config("paper", [*TINY, "train.iterations=10"])
    _, m1 = jax.jit(jax.vmap(make_train(cfg, algo)))(seed_keys([0, 1]))
    _, m2 = jax.jit(jax.vmap(make_train(cfg, algo)))(seed_keys([0, 1]))
    _, m3 = train_seeds(cfg, algo, [0, 1])
    for k in m1:
        np.testing.assert_array_equal(np.asarray(m1[k]), np.asarray(m3[k]), err_msg=k)
        np.testing.assert_array_equal(np.asarray(m1[k]), np.asarray(m2[k]), err_msg=k)


def test_run_records_versions_platform_and_config(tmp_path):
    from uavmeta.runner.runs import train_run

    cfg = load_config("paper", [*TINY, "train.iterations=10"])
    doc = train_run(cfg, "random", [0], tmp_path / "r", progress=False)
    assert doc["versions"]["jax"] and doc["versions"]["numpy"]
    assert doc["platform"]["python"] and doc["platform"]["machine"]
    assert set(doc["platform"]["cpu"]) == {"model", "family", "model_id", "isa"}
    stored = (tmp_path / "r" / "config.yaml").read_text()
    assert "checkpoint_seconds" in stored and "n_drones: 2" in stored


def test_cpu_info_reads_the_first_processor_and_the_features_xla_uses(tmp_path):
    from uavmeta._host import cpu_info

    text = (
        "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 17\n"
        "model name\t: AMD EPYC 9354\nflags\t\t: fpu sse4_2 avx avx2 fma avx512f\n\n"
        "processor\t: 1\nmodel name\t: another\nflags\t\t: fpu\n"
    )
    (tmp_path / "cpuinfo").write_text(text)
    info = cpu_info(str(tmp_path / "cpuinfo"))
    assert info == {
        "model": "AMD EPYC 9354",
        "family": "25",
        "model_id": "17",
        "isa": ["sse4_2", "avx", "avx2", "fma", "avx512f"],
    }
    assert cpu_info(str(tmp_path / "missing"))["isa"] == []


# ----------------------------------------------------------------- refusals on --resume


@pytest.fixture(scope="module")
def interrupted_run(tmp_path_factory):
    """A run directory with a checkpoint at iteration 20 of 40 and no final files."""
    from uavmeta.runner.runs import train_run

    base = tmp_path_factory.mktemp("ckpt")
    cfg = load_config("paper", [*TINY, *CHUNKED, "train.iterations=20"])
    train_run(cfg, "vdrl", [0, 1], base / "done", progress=False)
    return base, cfg


def _cli(args):
    from typer.testing import CliRunner

    from uavmeta.cli import app

    return CliRunner().invoke(app, args)


def _resume_args(out, algo="vdrl", extra=()):
    args = ["train", "--algo", algo, "--seeds", "2", "--out", str(out), "--resume", "--quiet"]
    for s in [*TINY, *CHUNKED, "train.iterations=20", *extra]:
        args += ["--set", s]
    return args


def _incomplete_copy(base: Path, name: str) -> Path:
    import shutil

    dst = base / name
    shutil.copytree(base / "done", dst)
    doc = json.loads((dst / "run.json").read_text())
    doc["status"] = "interrupted"
    (dst / "run.json").write_text(json.dumps(doc))
    for f in ("metrics.parquet", "params.npz", "curve.png"):
        (dst / f).unlink()
    return dst


def test_resume_refuses_another_config(interrupted_run):
    base, _ = interrupted_run
    run = _incomplete_copy(base, "cfg")
    res = _cli(_resume_args(run, extra=["train.actor_lr=0.5"]))
    assert res.exit_code == 2 and "train.actor_lr differs: 0.01 then, 0.5 now" in res.output, (
        res.output
    )
    # the run section may change: chunking never changes results
    res = _cli(_resume_args(run, extra=["run.chunk_iterations=7"]))
    assert res.exit_code == 0, res.output


def test_a_resume_with_other_packages_says_so_and_records_them(interrupted_run):
    base, _ = interrupted_run
    run = _incomplete_copy(base, "versions")
    doc = json.loads((run / "run.json").read_text())
    now = doc["versions"]["jax"]
    doc["versions"]["jax"] = "0.0.1"
    (run / "run.json").write_text(json.dumps(doc))
    res = _cli(_resume_args(run))
    assert res.exit_code == 0, res.output
    assert f"jax 0.0.1 then, {now} now" in res.stderr and "resumed_with" in res.stderr
    done = json.loads((run / "run.json").read_text())
    assert done["status"] == "complete" and done["versions"]["jax"] == "0.0.1"
    assert done["resumed_with"] == [{"versions": {**doc["versions"], "jax": now}}]


def test_seeds_in_a_message_stay_short():
    from uavmeta.runner.jobs import seed_phrase

    assert seed_phrase([0, 3, 7]) == "[0, 3, 7]"
    assert seed_phrase(range(1000)) == "0..999 (1000 seeds)"
    assert seed_phrase(range(1, 1001)) == "1..1000 (1000 seeds)"
    assert seed_phrase([*range(0, 400, 2)]) == "[0, 2, 4, ..., 398] (200 seeds)"
    assert seed_phrase([5, 6, 7]) == "5..7 (3 seeds)" and seed_phrase([4]) == "[4]"


def test_a_resume_with_other_seeds_names_where_they_differ(tmp_path):
    from uavmeta.runner.jobs import RunError, open_for_resume

    (tmp_path / "run.json").write_text(
        json.dumps({"kind": "train", "status": "interrupted", "seeds": [*range(0, 100, 2)]})
    )
    other = [*range(0, 100, 2)]
    other[20] = 41  # the phrase of both lists is the same: the message must say more
    with pytest.raises(RunError) as err:
        open_for_resume(tmp_path, {"kind": "train", "seeds": other})
    assert str(err.value).endswith(
        "has seeds [0, 2, 4, ..., 98] (50 seeds), this command [0, 2, 4, ..., 98] (50 seeds) "
        "(position 20: seed 40 then, 41 now)"
    )


def test_resume_refuses_another_algorithm_truncated_and_foreign_files(interrupted_run):
    base, _ = interrupted_run
    run = _incomplete_copy(base, "algo")
    res = _cli(_resume_args(run, algo="qmix"))
    assert res.exit_code == 2 and "algo" in res.output and "vdrl" in res.output, res.output
    ckpt = run / "checkpoint.npz"
    data = ckpt.read_bytes()
    ckpt.write_bytes(data[: len(data) // 2])
    res = _cli(_resume_args(run))
    assert res.exit_code == 2 and "unreadable" in res.output, res.output
    np.savez(ckpt, weights=np.zeros(3))
    res = _cli(_resume_args(run))
    assert res.exit_code == 2 and "not a uavmeta checkpoint" in res.output, res.output
    ckpt.write_bytes(b"hello, not a zip")
    res = _cli(_resume_args(run))
    assert res.exit_code == 2 and "unreadable" in res.output, res.output
    assert not (run / "metrics.parquet").exists()


def test_complete_run_is_not_resumed_and_incomplete_is_not_loaded(interrupted_run):
    from uavmeta.runner.runs import RunError, load_run

    base, _ = interrupted_run
    res = _cli(_resume_args(base / "done"))
    assert res.exit_code == 2 and "already complete" in res.output
    run = _incomplete_copy(base, "partial")
    with pytest.raises(RunError, match="not complete.*--resume"):
        load_run(run)
    res = _cli(["evaluate", str(run)])
    assert res.exit_code == 2 and "--resume" in res.output
    # The resume command names the directory where the run is now, not where it was made.
    doc = json.loads((run / "run.json").read_text())
    old_cmd = "uavmeta train --seeds 2 --out runs/old --set 'train.actor_lr=0.01'"
    (run / "run.json").write_text(json.dumps({**doc, "command": old_cmd}))
    with pytest.raises(RunError) as err:
        load_run(run)
    assert f"--out {run} --set train.actor_lr=0.01 --resume" in str(err.value)
    assert "runs/old" not in str(err.value)


def _edited_copy(base: Path, name: str, edit_doc=None, config_text=None) -> Path:
    dst = base / name
    shutil.copytree(base / "done", dst)
    if edit_doc is not None:
        doc = json.loads((dst / "run.json").read_text())
        edit_doc(doc)
        (dst / "run.json").write_text(json.dumps(doc))
    if config_text is not None:
        (dst / "config.yaml").write_text(config_text)
    return dst


def test_a_hand_edited_run_json_or_config_is_refused_naming_the_file_and_entry(interrupted_run):
    from uavmeta.runner.runs import RunError, load_run

    base, _ = interrupted_run
    cases = {
        "seeds_int": (lambda d: d.update(seeds=2), "'seeds' must be a non-empty list of integers"),
        "kind_list": (lambda d: d.update(kind=[1]), "'kind' must be a string, got [1]"),
        "metrics_int": (lambda d: d.update(metrics=3), "'metrics' must be a file name"),
        "metrics_up": (lambda d: d.update(metrics="../x.parquet"), "'metrics' must be a file"),
        "status": (lambda d: d.update(status="done"), "'status' must be one of running"),
        "no_seeds": (lambda d: d.pop("seeds"), "the entry 'seeds' is missing"),
        "iterations_str": (
            lambda d: d.update(iterations="x"),
            "'iterations' must be an integer of at least 0, got 'x'",
        ),
        "iteration_negative": (
            lambda d: d.update(iteration=-5),
            "'iteration' must be an integer of at least 0, got -5",
        ),
    }
    for name, (edit, message) in cases.items():
        run = _edited_copy(base, name, edit)
        with pytest.raises(RunError, match=re.escape(message)) as err:
            load_run(run)
        assert str(run / "run.json") in str(err.value), name
        res = _cli(["evaluate", str(run)])
        assert res.exit_code == 2, (name, res.output)
        assert res.stderr.count("\n") == 1 and message in res.stderr, (name, res.stderr)
    # Other seeds in run.json than the run trained: they would name other worlds.
    run = _edited_copy(base, "other_seeds", lambda d: d.update(seeds=[5, 6]))
    with pytest.raises(RunError, match=r"holds the seeds \[0, 1\], run.json lists \[5, 6\]"):
        load_run(run)
    # An edited config.yaml no longer says what the run ran with: evaluate, --resume and
    # load_run refuse it by run.json's digest of the file as written, before its values
    # are used (a speed or a user count fits the parameters and would evaluate silently).
    text = (base / "done" / "config.yaml").read_text()
    assert len(json.loads((base / "done" / "run.json").read_text())["config_sha256"]) == 64
    faster = text.replace("speed: 30.0\n", "speed: 20.0\n", 1)
    assert faster != text
    changed = "config.yaml' has changed since the run wrote it"
    run = _edited_copy(base, "faster", config_text=faster)
    with pytest.raises(RunError, match=re.escape(changed)):
        load_run(run)
    res = _cli(["evaluate", str(run)])
    assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
    assert changed in res.stderr and "restore it" in res.stderr, res.stderr
    run = _incomplete_copy(base, "faster_resume")
    (run / "config.yaml").write_text(faster)
    res = _cli(_resume_args(run, extra=["world.speed=20"]))  # even when the command agrees
    assert res.exit_code == 2 and f"--resume: {str(run / 'config.yaml')!r}" in res.stderr
    assert changed in res.stderr, res.stderr
    # Its content counts, not its bytes: other line endings (a git checkout on Windows)
    # and a comment leave the config, and the run, as they were (trial 29).
    crlf = _edited_copy(base, "crlf", config_text=text.replace("\n", "\r\n") + "# a note\n")
    assert load_run(crlf).cfg == load_run(base / "done").cfg
    # A run whose digest is of the file's bytes (written by this session's first version)
    import hashlib

    by_bytes = hashlib.sha256((base / "done" / "config.yaml").read_bytes()).hexdigest()
    assert load_run(_edited_copy(base, "by_bytes", lambda d: d.update(config_sha256=by_bytes)))
    # An edit that JSON cannot hold (a YAML date) is an edit too, not a traceback
    dated = _edited_copy(base, "dated", config_text=text + "note: 2020-01-01\n")
    with pytest.raises(RunError, match=re.escape(changed)):
        load_run(dated)
    bad_digest = _edited_copy(base, "bad_digest", lambda d: d.update(config_sha256="x"))
    with pytest.raises(RunError, match="'config_sha256' must be a sha256 digest"):
        load_run(bad_digest)
    # Networks in config.yaml that params.npz does not hold, in a run from before the
    # digest (none in run.json): the message says which disagree.
    wider = text.replace("actor_hidden:\n  - 16\n", "actor_hidden:\n  - 17\n", 1)
    assert wider != text
    no_digest = lambda d: d.pop("config_sha256")  # noqa: E731
    run = _edited_copy(base, "wider", no_digest, config_text=wider)
    with pytest.raises(
        RunError,
        match=r"params.npz'.* has shape \[2, .*16\], but the run's "
        r"config.yaml and run.json \(2 seeds\) call for \[2, .*17\]",
    ):
        load_run(run)
    # Parameters that are not finite are damage: a run that diverged is marked so.
    run = _edited_copy(base, "nan_params")
    arrays = dict(np.load(run / "params.npz"))
    arrays = {k: np.full_like(v, np.nan) if v.dtype.kind == "f" else v for k, v in arrays.items()}
    np.savez(run / "params.npz", **arrays)
    with pytest.raises(RunError, match="params.npz': leaf .* holds NaN or inf"):
        load_run(run)
    # An emptied config.yaml is damage, not the default config.
    run = _edited_copy(base, "empty_config", config_text="")
    with pytest.raises(RunError, match="config.yaml': empty"):
        load_run(run)
    res = _cli(_resume_args(_incomplete_copy(base, "empty_resume")))
    assert res.exit_code == 0, res.output  # the copy's config.yaml is intact
    run = _incomplete_copy(base, "empty_config_resume")
    (run / "config.yaml").write_text("")
    res = _cli(_resume_args(run))
    assert res.exit_code == 2 and "config.yaml': empty" in res.stderr, res.output


def test_a_run_that_fails_says_so_in_run_json(tmp_path):
    """An error that is neither a stop nor a divergence (here a full disk while the
    final files are written) leaves run.json ``failed`` with the error, not ``running``."""
    import jax.numpy as jnp

    from uavmeta._terminal import reported
    from uavmeta.runner.jobs import Job, create_run_dir, new_run_doc, run_job

    def full_disk(state, metrics):
        raise OSError(28, "No space left on device")

    job = Job(
        identity={"kind": "train"},
        total=4,
        chunk=2,
        init=lambda: {"i": jnp.zeros((), jnp.int32)},
        advance=lambda st, end: ({"i": jnp.minimum(st["i"] + 2, end)}, {"x": jnp.zeros((1, 2))}),
        iteration=lambda st: int(st["i"]),
        finish=full_disk,
    )
    doc = new_run_doc(job.identity, None, algo="vdrl", seeds=[0])
    out = tmp_path / "run"
    create_run_dir(out, {"run.json": json.dumps(doc).encode()}, force=False)
    with pytest.raises(OSError, match="No space") as raised:
        run_job(job, out, doc, resume=False, progress=False)
    assert reported(raised.value)  # its error: line is out: the command line adds none
    stored = json.loads((out / "run.json").read_text())
    assert stored["status"] == "failed", stored
    assert stored["error"] == "OSError: [Errno 28] No space left on device"
    assert stored["iteration"] == 4  # the checkpoint of the last chunk is there to resume


def _counting_job(chunk: int, total: int, on_chunk=None):
    """A Job whose metrics row j records the iteration that made it, as a scan of
    `chunk` steps that stop at the chunk's end, like the trainers' ``limit``."""
    import jax
    import jax.numpy as jnp

    from uavmeta.runner.jobs import Job

    def advance(st, end):
        def step(i, _):
            return jnp.where(i < end, i + 1, i), i

        i, rows = jax.lax.scan(step, st["i"], None, length=chunk)
        return {"i": i}, {"it": rows[None, :]}

    return Job(
        identity={"kind": "train", "total": total},
        total=total,
        chunk=chunk,
        init=lambda: {"i": jnp.zeros((), jnp.int32)},
        advance=advance,
        iteration=lambda st: int(st["i"]),
        finish=lambda st, m: {"rows": np.asarray(m["it"])[0].tolist()},
        checkpoint_seconds=0.0,
        on_chunk=on_chunk,
    )


def test_run_json_says_running_and_its_checkpoint_while_a_resumed_run_goes_on(tmp_path):
    """Polled while a resumed run goes on, run.json said what the last session left
    (``failed`` with its error, an old iteration), and after a SIGKILL it named an
    iteration older than the checkpoint. Now it says ``running`` from the resume on,
    follows each checkpoint, and the completed run keeps no ``error``. A temporary file
    left by a kill is deleted by the next session."""
    from uavmeta.runner.jobs import run_job

    class Failure(Exception):
        pass

    def fail_at_six(metrics, i0):
        if i0 == 6:
            raise Failure("a full disk")

    seen = []

    def poll(metrics, i0):  # after chunk i0 has run, before its checkpoint
        doc = json.loads((out / "run.json").read_text())
        seen.append((i0, doc["status"], doc.get("iteration"), "error" in doc))

    out = tmp_path / "run"
    doc = _failed_run(out, _counting_job(3, 12, on_chunk=fail_at_six), Failure)
    assert doc["status"] == "failed" and doc["iteration"] == 6 and "error" in doc
    assert doc["wall_s_before_resume"] > 0  # the failed session's time is kept (trial 33)
    # what a kill in the middle of writing a checkpoint leaves, for ever (trial 31)
    (out / ".checkpoint.npz.k2j4h1.tmp").write_bytes(b"half a checkpoint")
    (out / "tb").mkdir()
    (out / "tb" / ".keep.tmp").write_text("not the run's")
    final = run_job(_counting_job(3, 12, on_chunk=poll), out, doc, resume=True, progress=False)
    assert seen == [(6, "running", 6, False), (9, "running", 9, False)]
    assert final["status"] == "complete" and "error" not in final
    assert final["rows"] == list(range(12))
    assert not list(out.glob(".*.tmp")) and (out / "tb" / ".keep.tmp").exists()


def _failed_run(out: Path, job, failure: type[Exception]) -> dict:
    """Run `job`, whose ``on_chunk`` raises `failure`, in a new run directory `out`;
    returns its run.json after the failure."""
    from uavmeta.runner.jobs import create_run_dir, new_run_doc, run_job

    doc = new_run_doc(job.identity, None, algo="vdrl", seeds=[0])
    create_run_dir(out, {"run.json": json.dumps(doc).encode()}, force=False)
    with pytest.raises(failure):
        run_job(job, out, doc, resume=False, progress=False)
    return json.loads((out / "run.json").read_text())


def test_checkpoints_that_take_long_to_write_come_less_often(tmp_path, monkeypatch):
    """A checkpoint holds every metric so far, so a long run's grows with it: written
    every run.checkpoint_seconds whatever it cost, it came to take most of a run. Once
    one takes more than half a second, the next waits 20 times as long."""
    import time as _time

    from uavmeta.runner import checkpoints
    from uavmeta.runner.jobs import (
        CHECKPOINT_COST,
        CHECKPOINT_SLOW_S,
        create_run_dir,
        new_run_doc,
        run_job,
    )

    written = []
    save = checkpoints.save_checkpoint

    def slow_save(path, header, state, metrics):
        written.append(header["iteration"])
        _time.sleep(0.6)  # a big checkpoint: the next is due in 20 x 0.6 = 12 s
        save(path, header, state, metrics)

    monkeypatch.setattr(checkpoints, "save_checkpoint", slow_save)
    out = tmp_path / "run"
    job = _counting_job(3, 30)  # checkpoint_seconds 0: after every chunk, were it cheap
    doc = new_run_doc(job.identity, None, algo="vdrl", seeds=[0])
    create_run_dir(out, {"run.json": json.dumps(doc).encode()}, force=False)
    final = run_job(job, out, doc, resume=False, progress=False)
    assert final["rows"] == list(range(30)) and CHECKPOINT_COST == 20 and CHECKPOINT_SLOW_S < 0.6
    assert written[0] == 3 and written[-1] == 30 and len(written) <= 3, written


def test_a_resume_with_another_chunk_length_labels_every_row_right(tmp_path):
    """The first chunk of a run resumed with another ``run.chunk_iterations`` starts off
    the grid of the new length; it must stop at the grid, not run a whole chunk."""
    from uavmeta.runner.jobs import run_job

    class Failure(Exception):
        pass

    def fail_after_six(metrics, i0):
        if i0 == 3:
            raise Failure("stopped after iteration 6")

    out = tmp_path / "run"
    doc = _failed_run(out, _counting_job(3, 10, on_chunk=fail_after_six), Failure)
    assert doc["status"] == "failed" and doc["iteration"] == 3  # checkpoint before on_chunk
    final = run_job(_counting_job(4, 10), out, doc, resume=True, progress=False)
    assert final["rows"] == list(range(10)), final["rows"]


def test_a_run_directory_in_use_is_neither_replaced_nor_resumed_by_another_process(tmp_path):
    """Process A holds its run directory (as a training run does from creation to its
    end); a second command's --force or --resume on it is refused, and once A is gone
    (SIGKILL included) the directory is free again."""
    import json as _json

    from uavmeta.runner.jobs import RunError, create_run_dir, release_run_dir, run_dir_lock

    out = tmp_path / "run"
    with another_process_holding(out, create=True):
        with pytest.raises(RunError, match="in use by another uavmeta process"):
            create_run_dir(out, {"run.json": b"{}"}, force=True)
        with pytest.raises(RunError, match="in use by another uavmeta process"):
            with run_dir_lock(out):
                pass
        assert _json.loads((out / "run.json").read_text())["status"] == "running"
        from uavmeta.runner.runs import load_run  # evaluate's reader: wait, not --resume

        with pytest.raises(RunError, match="another uavmeta process is running it now; wait"):
            load_run(out)
    with run_dir_lock(out):  # the kernel released the killed process's lock
        pass
    create_run_dir(out, {"run.json": b"{}"}, force=True)
    assert (out / "run.json").read_bytes() == b"{}"
    assert _in_use_elsewhere(out)  # this process holds it from its creation ...
    release_run_dir(out)
    assert not _in_use_elsewhere(out)  # ... until it lets go


def test_replacers_racing_for_one_run_directory_leave_one_run_and_clear_refusals(tmp_path):
    """Three processes replace (--force) one run directory at the same moment. Before,
    each checked that nobody held it and then deleted it, so the losers met a
    half-deleted tree: OSError, FileNotFoundError, or the refusal that the folder "holds
    files but no run.json". Now exactly one wins, whole, and the others are refused as
    the folder being in use or created meanwhile."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "run.json").write_text("{}")
    for i in range(3000):  # a long delete, as a big --tensorboard folder inside makes
        (out / f"event{i}").write_text("")
    go = tmp_path / "go"
    code = (
        "import os, pathlib, sys, time\n"
        "from uavmeta.runner.jobs import RunError, create_run_dir\n"
        "print('ready', flush=True)\n"
        f"while not os.path.exists({str(go)!r}): time.sleep(0.001)\n"
        "try:\n"
        f"    create_run_dir({str(out)!r}, {{'run.json': sys.argv[1].encode()}}, force=True)\n"
        "    print('won')\n"
        "except RunError as err:\n"
        "    print('refused', err)\n"
    )
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, f'{{"writer": {i}}}'],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(3)
    ]
    for p in procs:
        assert p.stdout.readline().strip() == "ready"
    go.touch()
    results = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err for _, err in results]  # no traceback
    lines = [res.strip() for res, _ in results]
    winners = [i for i, line in enumerate(lines) if line == "won"]
    assert len(winners) == 1, lines
    for line in lines:
        assert line == "won" or (
            "in use by another uavmeta process" in line
            or "by another uavmeta process just now" in line
        ), line
    assert sorted(p.name for p in out.iterdir()) == [".lock", "run.json"]
    assert json.loads((out / "run.json").read_text()) == {"writer": winners[0]}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["go", "run"]  # no temporaries


def test_force_through_a_symlink_replaces_the_run_where_it_is_and_clears_leftovers(tmp_path):
    """--force on a link to a run directory (runs kept on another disk) replaced the
    link with a new directory and left the old run at the target (trial 33); it now
    replaces the target. Temporary folders a stopped replacement left beside a run
    (held by no process, older than STALE_AFTER_S) go with the next one."""
    import os

    from uavmeta.runner.jobs import STALE_AFTER_S, create_run_dir, release_run_dir

    disk = tmp_path / "disk"
    create_run_dir(disk / "run", {"run.json": b'{"old": 1}'})
    release_run_dir(disk / "run")
    link = tmp_path / "run"
    link.symlink_to(disk / "run")
    stale = disk / ".run.k3j2.old.tmp"  # what a kill in the middle of a replacement left
    stale.mkdir()
    (stale / "params.npz").write_bytes(b"an old run's")
    young = disk / ".run.x8q1.tmp"  # maybe another process's, about to take its lock
    young.mkdir()
    old = 1_700_000_000
    os.utime(stale, (old, old))
    create_run_dir(link, {"run.json": b'{"new": 1}'}, force=True)
    release_run_dir(disk / "run")
    assert link.is_symlink() and (disk / "run" / "run.json").read_bytes() == b'{"new": 1}'
    assert not stale.exists() and young.exists() and STALE_AFTER_S < 60
    assert sorted(p.name for p in disk.iterdir()) == [".run.x8q1.tmp", "run"]


def test_leftovers_of_a_run_whose_name_looks_like_a_pattern_are_found(tmp_path):
    # the search for .NAME.*.tmp took "exp[1]" as a pattern: it matched .exp1.*.tmp,
    # another run's, and never its own leftovers (trial 39)
    import os

    from uavmeta.runner.jobs import remove_stale_siblings

    own, other = tmp_path / ".exp[1].k3j2.tmp", tmp_path / ".exp1.k3j2.tmp"
    for stale in (own, other):
        stale.mkdir()
        os.utime(stale, (1_700_000_000, 1_700_000_000))
    assert remove_stale_siblings(tmp_path / "exp[1]") == []
    assert not own.exists() and other.exists()


def _in_use_elsewhere(out: Path) -> bool:
    """Whether another process finds run directory `out` in use (a fresh interpreter)."""
    code = f"from uavmeta.runner.jobs import in_use; print(in_use({str(out)!r}))"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return res.stdout.strip() == "True"


def test_a_run_replaced_while_it_is_read_or_evaluated_is_said_to_be(tmp_path, monkeypatch):
    """`evaluate RUN` while `train --force --out RUN` replaced it wrote the old run's map
    into the new run, and a reader caught mid-replacement said a file was missing, as
    of a damaged run (trial 32). Both now say the run was replaced."""
    import shutil

    from uavmeta.runner import runs
    from uavmeta.runner.jobs import release_run_dir
    from uavmeta.runner.runs import RunError, evaluate_run, load_run, save_run

    cfg = load_config("paper", [*TINY, "train.iterations=3"])
    params, metrics = train_seeds(cfg, "vdrl", [0, 1])
    out = tmp_path / "run"
    save_run(out, cfg, "vdrl", [0, 1], params, metrics, info={})
    release_run_dir(out)

    def replace_it():  # what --force does: a new directory in the old one's place
        shutil.move(out, tmp_path / "old")
        shutil.copytree(tmp_path / "old", out)

    run = load_run(out)
    replace_it()
    with pytest.raises(
        RunError, match=r"was replaced by another process .* while it was evaluated"
    ):
        evaluate_run(run, 2, map_path=out / "trajectories.png")
    assert not (out / "trajectories.png").exists()
    assert evaluate_run(run, 2, map_path=tmp_path / "elsewhere.png")["seeds"] == 2

    real = runs._load_run

    def replaced_midway(path):
        shutil.rmtree(tmp_path / "old")
        replace_it()
        (path / "params.npz").unlink()  # as when the new run has not written it yet
        return real(path)

    monkeypatch.setattr(runs, "_load_run", replaced_midway)
    with pytest.raises(RunError, match=r"was replaced by another process .* while it was read"):
        load_run(out)


def test_a_run_saved_from_memory_loads_and_evaluates_also_without_a_kind(tmp_path):
    """save_run after train_seeds writes a run that load_run reads back; a run.json of
    a train run without ``kind`` (save_run wrote none before 2026-12-21) still loads."""
    from uavmeta.runner.jobs import release_run_dir
    from uavmeta.runner.runs import evaluate_run, load_run, save_run

    cfg = load_config("paper", [*TINY, "train.iterations=3"])
    params, metrics = train_seeds(cfg, "vdrl", [0, 1])
    out = tmp_path / "saved"
    save_run(out, cfg, "vdrl", [0, 1], params, metrics, info={})
    run = load_run(out)
    assert run.seeds == (0, 1) and evaluate_run(run, episodes=2)["seeds"] == 2
    doc = json.loads((out / "run.json").read_text())
    del doc["kind"]
    (out / "run.json").write_text(json.dumps(doc))
    assert load_run(out).algo == "vdrl"
    # A directory that holds only the package's .lock (``rm runs/x/*`` keeps dot-files)
    # is as empty as --force needs.
    for f in out.iterdir():
        if f.name != ".lock":
            f.unlink()
    release_run_dir(out)
    save_run(out, cfg, "vdrl", [0, 1], params, metrics, info={}, force=True)
    assert load_run(out).seeds == (0, 1)


def test_the_error_line_of_a_failure_names_its_cause():
    from uavmeta.runner.jobs import error_line

    assert error_line(OSError(28, "No space left on device")) == (
        "OSError: [Errno 28] No space left on device"
    )
    from_callback = RuntimeError(
        "INTERNAL: CpuCallback error calling callback: Traceback (most recent call last):\n"
        '  File "mine.py", line 3, in f\n    raise RuntimeError("my bug")\n'
        "RuntimeError: my bug\n"
    )
    assert error_line(from_callback) == "RuntimeError: my bug"
    assert error_line(ValueError()) == "ValueError"


def test_stored_resume_command_points_at_the_run_where_it_is_now():
    from uavmeta.runner.jobs import stored_resume_command

    here = Path.cwd().resolve()  # the run's directory by absolute path: pasted anywhere
    doc = {"kind": "train", "command": "uavmeta train --out=a/b --seeds 2 --set 'x=1 2'"}
    assert stored_resume_command(doc, Path("c d")) == (
        f"uavmeta train --out '{here}/c d' --seeds 2 --set 'x=1 2' --resume"
    )
    doc = {"kind": "meta-train", "command": "uavmeta meta-train --out a --tasks 2"}
    want = "uavmeta meta-train --out /z --tasks 2 --resume"
    assert stored_resume_command(doc, Path("/z")) == want
    assert stored_resume_command({"kind": "adapt"}, Path("/z")) == (
        "uavmeta adapt ... --out /z --resume"
    )


def test_a_recorded_command_names_its_files_by_absolute_path(tmp_path, monkeypatch):
    # The resume command printed later (by evaluate, adapt, a Ctrl-C) must work when
    # pasted from another folder: files and run directories absolute, names as they are.
    import sys

    from uavmeta.cli._app import recorded_command

    monkeypatch.chdir(tmp_path)
    argv = ["uavmeta", "adapt", "--algo", "mine.py:ALGO", "--preset", "tiny.yaml",
            "--init=runs/meta", "--like", "random", "--oracle-cache", "cache",
            "--set", "a=b.yaml", "--out", "runs/x", "--resume"]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    root = tmp_path.resolve()
    assert recorded_command() == (
        f"uavmeta adapt --algo {root}/mine.py:ALGO --preset {root}/tiny.yaml "
        f"--init={root}/runs/meta --like random --oracle-cache {root}/cache "
        f"--set a=b.yaml --out {root}/runs/x"
    )
    monkeypatch.setattr(sys, "argv", ["uavmeta", "train", "--preset", "paper", "--algo", "iac"])
    assert recorded_command() == "uavmeta train --preset paper --algo iac"


def test_resume_refuses_a_run_whose_checkpoint_was_lost(interrupted_run):
    base, _ = interrupted_run
    run = _incomplete_copy(base, "lost")
    (run / "checkpoint.npz").unlink()
    doc = json.loads((run / "run.json").read_text())
    (run / "run.json").write_text(json.dumps({**doc, "iteration": 10}))
    res = _cli(_resume_args(run))
    assert res.exit_code == 2, res.output
    assert "stopped at iteration 10/20" in res.output and "checkpoint.npz is missing" in res.output
    assert not (run / "metrics.parquet").exists()
    # Stopped before its first checkpoint: nothing is lost, so resuming starts at 0.
    (run / "run.json").write_text(json.dumps({**doc, "iteration": 0}))
    res = _cli(_resume_args(run))
    assert res.exit_code == 0 and (run / "metrics.parquet").is_file(), res.output


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_corrupted_checkpoints_are_refused_cleanly(tmp_path_factory, data):
    """Truncated or byte-flipped checkpoints raise CheckpointError, never anything else."""
    import jax

    base = tmp_path_factory.mktemp("corrupt")
    state = {"w": np.arange(6, dtype=np.float32).reshape(2, 3), "i": np.asarray(3, np.int32)}
    ckpt = base / "c.npz"
    save_checkpoint(ckpt, {"kind": "train", "algo": "vdrl"}, state, {"G": np.ones((1, 3))})
    raw = bytearray(ckpt.read_bytes())
    if data.draw(st.booleans()):
        cut = data.draw(st.integers(0, len(raw) - 1))
        raw = raw[:cut]
    else:
        for _ in range(data.draw(st.integers(1, 8))):
            pos = data.draw(st.integers(0, len(raw) - 1))
            raw[pos] ^= data.draw(st.integers(1, 255))
    ckpt.write_bytes(bytes(raw))
    template = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), state)
    try:
        header, loaded, _ = load_checkpoint(ckpt, {"kind": "train", "algo": "vdrl"}, template)
    except CheckpointError as err:
        assert "\n" not in str(err)
    else:  # a flip that missed everything that matters (e.g. a zip comment or timestamp)
        assert header["algo"] == "vdrl"
        assert jax.tree.structure(loaded) == jax.tree.structure(state)


def test_a_checkpoint_with_nan_is_refused_as_damage(tmp_path):
    # Resumed, a NaN state made the run "diverged" and advised smaller step sizes.
    import jax

    w = np.arange(6, dtype=np.float32).reshape(2, 3)
    state = {"params": {"w": w}, "best": np.float32(np.inf), "i": np.asarray(3, np.int32)}
    template = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), state)
    ckpt = tmp_path / "c.npz"
    save_checkpoint(ckpt, {"kind": "train"}, {**state, "params": {"w": w * np.nan}}, {})
    with pytest.raises(CheckpointError, match=r"\['params'\]\['w'\] holds NaN or inf \(a damaged"):
        load_checkpoint(ckpt, {"kind": "train"}, template)
    # Other state may be infinite (an optimiser's "best so far" starts at inf; trial 24),
    # and metrics may hold NaN (the heuristics' losses).
    save_checkpoint(ckpt, {"kind": "train"}, state, {"G": np.full((1, 3), np.nan)})
    _, loaded, metrics = load_checkpoint(ckpt, {"kind": "train"}, template)
    assert np.isnan(metrics["G"]).all() and loaded["i"] == 3 and np.isinf(loaded["best"])
    # But no saved state holds NaN: an optimiser moment with NaN is damage too (trial 25).
    save_checkpoint(ckpt, {"kind": "train"}, {**state, "best": np.float32(np.nan)}, {})
    with pytest.raises(CheckpointError, match=r"\['best'\] holds NaN or inf \(a damaged file\)"):
        load_checkpoint(ckpt, {"kind": "train"}, template)


def test_config_differences_names_fields():
    a = {"train": {"actor_lr": 1.0, "gamma": 1.0}, "world": {"n_drones": 2}}
    b = {"train": {"actor_lr": 2.0, "gamma": 1.0}, "world": {"n_drones": 2}}
    assert config_differences(a, b) == ["train.actor_lr"]
    assert config_differences(a, a) == []


def test_tensorboard_log_holds_the_metrics_table(tmp_path):
    from uavmeta.runner.tensorboard import read_scalars

    out, tb = tmp_path / "run", tmp_path / "tb"
    args = ["train", "--algo", "random", "--seeds", "2", "--iterations", "12", "--quiet"]
    args += ["--out", str(out), "--tensorboard", str(tb)]
    for s in [*TINY, "run.chunk_iterations=5"]:
        args += ["--set", s]
    res = _cli(args)
    assert res.exit_code == 0, res.output
    scalars = read_scalars(tb)
    table = pd.read_parquet(out / "metrics.parquet")
    mean_g = table.groupby("iteration")["G"].mean()
    steps = dict(scalars["G"])
    assert sorted(steps) == list(range(1, 13))
    np.testing.assert_allclose([steps[i] for i in range(1, 13)], mean_g.to_numpy(), rtol=1e-6)
    assert "served/0" in scalars and "served/1" in scalars


def test_tensorboard_resume_logs_every_step_once_and_ignores_a_cut_record(tmp_path):
    """A run killed after logging past its last checkpoint re-runs those iterations on
    --resume: they are not logged twice, and a record cut short by the kill is skipped."""
    from uavmeta.runner.tensorboard import TensorBoardLog, read_scalars

    def rows(first, last, scale):
        it = np.arange(first, last + 1)
        return pd.DataFrame(
            {
                "seed": np.repeat([0, 1], it.size),
                "iteration": np.tile(it, 2),
                "G": np.concatenate([it, it + 2]) * scale,
                "nonfinite": 0,
            }
        )

    tb = tmp_path / "tb"
    with TensorBoardLog(tb) as log:
        log.log_table(rows(1, 5, 1.0))
    (event_file,) = tb.iterdir()
    with event_file.open("ab") as f:
        f.write(b"\x40\x00\x00\x00\x00\x00\x00\x00half a record")
    assert [s for s, _ in read_scalars(tb)["G"]] == [1, 2, 3, 4, 5]
    with TensorBoardLog(tb, resume=True) as log:  # resumed from iteration 2
        log.log_table(rows(3, 8, 10.0))
    g = sorted(read_scalars(tb)["G"])
    assert sorted(read_scalars(tb)) == ["G"]  # index columns and nonfinite are not metrics
    assert [s for s, _ in g] == [1, 2, 3, 4, 5, 6, 7, 8]
    assert [v for _, v in g] == [2, 3, 4, 5, 6, 70, 80, 90]  # mean over the two seeds
    with TensorBoardLog(tb) as log:  # a new run (not resuming): nothing is skipped
        log.log_table(rows(1, 1, 100.0))
    assert len(list(tb.iterdir())) == 3 and len(read_scalars(tb)["G"]) == 9
    assert not (tmp_path / "never").exists()
    TensorBoardLog(tmp_path / "never").close()  # no scalar, no file
    assert not (tmp_path / "never").exists()


def test_tensorboard_resume_reads_back_only_the_sessions_it_needs(tmp_path, monkeypatch):
    """A resume read every event file of the run into lists (seconds and hundreds of MB
    after a long run) to learn its last steps; it now reads from the latest session
    back, only as far as the first step it logs, and keeps one step per tag. The
    sessions go by their files' first steps, not their times, which a copy changes: by
    the times, a resume logged the steps of a newer session again (trial 33)."""
    import os
    from collections import Counter

    from uavmeta.runner import tensorboard
    from uavmeta.runner.tensorboard import TensorBoardLog, read_scalars

    def rows(first, last):
        it = np.arange(first, last + 1)
        return pd.DataFrame({"seed": 0, "iteration": it, "G": it * 1.0, "v0": it * 2.0})

    tb = tmp_path / "tb"
    files = []
    for n, (first, last) in enumerate([(1, 100), (101, 150), (151, 180)]):
        with TensorBoardLog(tb, resume=n > 0) as log:  # sessions stopped at a checkpoint
            log.log_table(rows(first, last))
        (new,) = set(tb.iterdir()) - set(files)
        files.append(new)
    for age, f in enumerate(files):  # the oldest session's file now looks the newest
        os.utime(f, ns=(10**9 * (1_700_000_000 - age),) * 2)
    records = Counter()
    scalars = tensorboard._scalars

    def counted(f):
        for record in scalars(f):
            records[f] += 1
            yield record

    monkeypatch.setattr(tensorboard, "_scalars", counted)
    with TensorBoardLog(tb, resume=True) as log:  # killed at 180, resumed from 140
        log.log_table(rows(141, 200))
    # every file's first record (its first step), then the two latest sessions' whole
    assert [records[f] for f in files] == [1, 1 + 2 * 50, 1 + 2 * 30], records
    monkeypatch.undo()
    g = read_scalars(tb)
    assert sorted(s for s, _ in g["G"]) == list(range(1, 201)) == sorted(s for s, _ in g["v0"])


def test_tensorboard_resume_of_a_second_run_in_one_folder_and_a_damaged_file(tmp_path):
    """A new run into a folder that holds another run's sessions (a --force with the same
    --tensorboard DIR) adds to it; ordered by first steps, its resume took the other
    run's later session for its own and logged nothing more (trial 34). A damaged
    record length made the reader ask for terabytes (OverflowError) instead of stopping
    there."""
    from uavmeta.runner.tensorboard import TensorBoardLog, last_steps, read_scalars

    def rows(first, last):
        it = np.arange(first, last + 1)
        return pd.DataFrame({"seed": 0, "iteration": it, "G": it * 1.0})

    tb = tmp_path / "tb"
    for first, last, created in [(1, 100, 1_700_000_000), (81, 200, 1_700_000_100)]:
        with TensorBoardLog(tb, resume=first > 1) as log:  # run X, resumed once
            log.log_table(rows(first, last))
        (new,) = [f for f in tb.iterdir() if not f.name.split(".")[3].startswith("17000")]
        new.rename(tb / f"events.out.tfevents.{created}.host.1.x")
    with TensorBoardLog(tb) as log:  # run Y, a new run into the same folder, killed at 50
        log.log_table(rows(1, 50))
    assert last_steps(tb, since=31) == {"G": 50}  # Y's own session, not X's to 200
    damaged = tb / "events.out.tfevents.1600000000.host.2.x"  # older than every session
    damaged.write_bytes(b"\xff" * 8 + b"\0" * 4 + b"not a record")
    assert sorted(read_scalars(tb)) == ["G"] and last_steps(tb, since=0) == {"G": 200}


def test_a_curve_with_nan_never_counts_as_converged():
    from uavmeta.runner.metrics import convergence_iteration

    flat = np.full(400, 0.5)
    assert convergence_iteration(flat) is not None
    flat[200] = np.nan
    assert convergence_iteration(flat) is None
    flat[200] = np.inf
    assert convergence_iteration(flat) is None


def test_tail_mean_is_the_mean_of_the_last_tenth_of_each_curve():
    from uavmeta.runner.metrics import tail_mean

    # 20 iterations: the last 2; 4 iterations: ceil(0.4) = 1, the last one.
    curves = np.arange(40, dtype=np.float32).reshape(2, 20)
    np.testing.assert_array_equal(tail_mean(curves), [18.5, 38.5])
    assert tail_mean(curves).dtype == np.float32  # the caller's dtype
    assert float(tail_mean([1.0, 2.0, 3.0, 7.0])) == 7.0
    assert float(tail_mean(np.arange(10.0), frac=0.5)) == 7.0  # mean of 5..9


def test_the_last_tenth_rounds_up_and_is_one_rule_for_final_g_and_the_plateau():
    from uavmeta.runner.metrics import convergence_iteration, tail_length, tail_mean

    counts = {n: tail_length(n) for n in (1, 4, 30, 55, 65, 2000)}
    assert counts == {1: 1, 4: 1, 30: 3, 55: 6, 65: 7, 2000: 200}  # 0.1 * 30 is 3.0000000000000004
    assert float(tail_mean(np.arange(65.0))) == np.mean(np.arange(58.0, 65.0))  # last 7
    # A curve flat from the start converges where its first window of 50 ends, unless
    # that lies inside the plateau window: 56 iterations leave 50 outside its tail of 6.
    assert convergence_iteration(np.full(56, 0.5)) == 50
    assert convergence_iteration(np.full(55, 0.5)) is None  # tail 6: only 49 outside it
    assert convergence_iteration(np.zeros(100)) == 50  # a plateau of 0: averages exactly 0
    # The band is inclusive: with a band of 25% (exact in binary, unlike 2%) around the
    # plateau 1.0, averages of exactly 0.75 lie inside it, and anything lower does not.
    curve = np.concatenate([np.full(100, 0.75), np.ones(400)])
    assert float(tail_mean(curve)) == 1.0
    assert convergence_iteration(curve, tol=0.25) == 50
    curve[:100] = 0.74
    # iterations 52..101 average (49 * 0.74 + 1) / 50 = 0.7452, outside; 53..102 average
    # 0.7504, inside, as is every later window
    assert convergence_iteration(curve, tol=0.25) == 102


def test_a_run_summary_counts_a_seed_that_never_converged_as_i():
    import pandas as pd

    from uavmeta.runner.runs import run_summary

    rng = np.random.default_rng(0)
    curves = {7: np.full(100, 0.5), 8: rng.uniform(0, 1, 100)}  # converges at 50; never
    table = pd.DataFrame(
        [
            {"seed": seed, "iteration": i + 1, "G": g}
            for seed, curve in curves.items()
            for i, g in enumerate(curve)
        ]
    )
    s = run_summary(table.sample(frac=1.0, random_state=0))  # row order does not matter
    assert s["convergence_iteration"] == [50, None] and s["converged_seeds"] == 1
    assert s["convergence_mean"] == 75.0  # (50 + 100) / 2, not 50 from the converged seed
    lo, hi = s["convergence_ci95"]
    assert (lo, hi) == (50.0, 100.0)  # two values: the t-interval is clipped to 50..I


def test_on_cpu_the_run_keeps_the_state_in_the_device_s_buffers():
    # a NumPy copy between chunks would be copied in again by the next chunk: one more
    # copy of every seed's state (docs/scale.md, memory)
    import jax
    import jax.numpy as jnp

    from uavmeta.runner.jobs import _kept

    state = {"w": jnp.ones((3, 2)), "k": jnp.zeros(2, jnp.uint32)}
    kept = _kept(state)
    assert all(a is b for a, b in zip(jax.tree.leaves(kept), jax.tree.leaves(state), strict=True))
    assert np.asarray(kept["w"]).base is not None  # a checkpoint's view of it, not a copy


def test_a_differing_value_is_spelled_as_set_and_yaml_write_it():
    from uavmeta.runner.checkpoints import differ_phrase

    def said(then, now):
        return differ_phrase(["a.b"], trees=({"a": {"b": then}}, {"a": {"b": now}}))

    assert said(False, True) == "a.b differs: false then, true now"  # not Python's False
    assert said(None, 3) == "a.b differs: null then, 3 now"
    assert said("step", "wall_time") == "a.b differs: 'step' then, 'wall_time' now"
    assert said([8, 8], [16]) == "a.b differs: [8, 8] then, [16] now"
    assert said(0.01, 0.5) == "a.b differs: 0.01 then, 0.5 now"
