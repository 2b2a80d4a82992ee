"""Against a real Ray head on loopback: a tiny sweep through ``--address`` (table,
skip-on-rerun) and decentralised learners as Ray actors (same curve as the vmapped
trainer). Marked ``ray``: starting a head alone takes about 30 s here, so the default
suite leaves these out; run them with ``pytest -m ray`` after ``pip install -e .[ray]``.

The head is started by the fixture (``ray start --head --block`` bound to 127.0.0.1 in
its own process group, temp dir of its own) and stopped by signalling that group and
then any process still running from that temp dir, by pid: ``ray stop`` would stop
every Ray instance on the machine, including other users'.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytestmark = pytest.mark.ray
pytest.importorskip("ray", reason="the Ray tests need the extra: pip install -e '.[ray]'")

TINY = [
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "world.area_radius=3000.0",
    "network.actor_hidden=[8]",
    "network.critic_hidden=[8]",
]
RAY_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray_exe() -> str:
    exe = Path(sys.executable).with_name("ray")
    return str(exe) if exe.is_file() else (shutil.which("ray") or "ray")


def _pids_under(folder: str) -> list[int]:
    """Processes whose command line names `folder` (the head's temp dir)."""
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if folder in cmd:
            pids.append(int(proc.name))
    return pids


def _stop_head(proc: subprocess.Popen, temp_dir: str) -> None:
    for sig, wait in ((signal.SIGTERM, 20), (signal.SIGKILL, 10)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=wait)
            break
        except subprocess.TimeoutExpired:
            continue
    deadline = time.monotonic() + 20
    while (left := _pids_under(temp_dir)) and time.monotonic() < deadline:
        for pid in left:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.5)
    shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.fixture(scope="module")
def ray_head():
    """(address, env) of a Ray head on 127.0.0.1, 2 CPUs, no dashboard, token
    authentication with a token of its own (env carries its path for the clients)."""
    temp_dir = tempfile.mkdtemp(prefix="uvray-", dir="/tmp")  # short: socket paths
    port = _free_port()
    # A token of its own, so that neither ~/.ray/auth_token nor its absence matters.
    token = Path(temp_dir) / "auth_token"
    token.write_text(secrets.token_hex(32))
    token.chmod(0o600)
    env = {**os.environ, **RAY_ENV, "PYTHONUNBUFFERED": "1", "RAY_AUTH_MODE": "token",
           "RAY_AUTH_TOKEN_PATH": str(token)}  # fmt: skip
    log_path = Path(temp_dir) / "head.log"
    argv = [
        _ray_exe(), "start", "--head", "--block",
        "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=2",
        "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp_dir}",
    ]  # fmt: skip
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(
            argv, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
    try:
        deadline = time.monotonic() + 240
        while b"Ray runtime started" not in log_path.read_bytes():
            if proc.poll() is not None or time.monotonic() > deadline:
                tail = log_path.read_text(errors="replace")[-2000:]
                pytest.fail(f"ray start --head did not come up:\n{tail}")
            time.sleep(0.5)
        yield f"127.0.0.1:{port}", env
    finally:
        _stop_head(proc, temp_dir)
    assert not _pids_under(temp_dir), "Ray processes left running"


def _uavmeta(args, env, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "uavmeta", *map(str, args)],
        env=env, capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


def test_sweep_on_a_running_head_merges_and_skips_finished_cells(ray_head, tmp_path):
    address, env = ray_head
    out = tmp_path / "sweep"
    common = {"algorithms": ["vdrl"], "seeds": 2, "iterations": 4, "set": TINY}
    (tmp_path / "one.yaml").write_text(json.dumps({**common, "n_drones": [1]}))
    (tmp_path / "two.yaml").write_text(json.dumps({**common, "n_drones": [1, 2]}))

    res = _uavmeta(["sweep", tmp_path / "one.yaml", "--address", address, "--out", out], env)
    assert res.returncode == 0, res.stderr
    assert "0 already done, 1 to run" in res.stderr
    first = {p.name: (p / "cell.json").read_bytes() for p in (out / "cells").iterdir()}

    res = _uavmeta(["sweep", tmp_path / "two.yaml", "--address", address, "--out", out], env)
    assert res.returncode == 0, res.stderr
    assert "1 already done, 1 to run" in res.stderr
    for name, data in first.items():
        assert (out / "cells" / name / "cell.json").read_bytes() == data

    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == 4 and sorted(table["n_drones"].unique()) == [1, 2]
    assert table["final_G"].between(0, 1).all() and (table["iterations"] == 4).all()
    assert (out / "summary.png").is_file()
    for cell in (out / "cells").iterdir():  # each cell ran in a Ray worker process
        doc = json.loads((cell / "cell.json").read_text())
        assert doc["pid"] != os.getpid()

    res = _uavmeta(["sweep", tmp_path / "two.yaml", "--address", address, "--out", out], env)
    assert res.returncode == 0 and "2 already done, 0 to run" in res.stderr


def test_decentralised_learners_on_ray_match_the_vmapped_trainer(ray_head, tmp_path):
    from uavmeta.algos.train import train_seeds
    from uavmeta.config import load_config

    address, env = ray_head
    overrides = [*TINY, "world.n_drones=2", "train.episodes_per_iteration=2"]
    args = ["train", "--algo", "vdrl", "--decentralised", "--address", address, "--seeds", 2,
            "--iterations", 4, "--quiet", "--out", tmp_path / "run"]  # fmt: skip
    for o in overrides:
        args += ["--set", o]
    res = _uavmeta(args, env)
    assert res.returncode == 0, res.stderr
    assert "decentralised, 2 learners" in res.stdout
    doc = json.loads((tmp_path / "run" / "run.json").read_text())
    pids = [pid for _, pid in doc["learners_at"]]
    assert doc["transport"] == "ray" and len(set(pids)) == 2  # two actor processes

    cfg = load_config("paper", [*overrides, "train.iterations=4"])
    _, m = train_seeds(cfg, "vdrl", [0, 1])
    table = pd.read_parquet(tmp_path / "run" / "metrics.parquet").sort_values(["seed", "iteration"])
    for name in ("G", "critic_loss", "actor_loss", "v0", "grad_norm"):
        np.testing.assert_allclose(
            table[name].to_numpy().reshape(2, -1), m[name], rtol=2e-5, atol=1e-6, err_msg=name
        )
    comms = pd.read_parquet(tmp_path / "run" / "comms.parquet")
    assert (comms["messages"] == 4).all() and len(comms) == 4
    assert (comms["bytes_to_drones"] > comms["credit_bytes"]).all()
