"""Re-running part of a test file in a fresh pytest process (another JAX configuration:
float64, several host devices), shared by the modules that need one."""

from __future__ import annotations

import contextlib
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parent.parent


def run_pytest(test_file: str | Path, keyword: str, env: dict, timeout: float):
    """``pytest -k keyword test_file`` in a new process with `env`, from the repository
    root, in one process (``-n 0``: the xdist workers of addopts would only add
    start-up). Returns the `subprocess.CompletedProcess` (text output captured)."""
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-n", "0", "-p", "no:cacheprovider"]
        + ["-k", keyword, str(test_file)],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


@contextlib.contextmanager
def another_process_holding(path: Path, create: bool = False):
    """While inside, a second Python process holds the run-directory lock of `path`
    (`uavmeta.runner.jobs.run_dir_lock`; with `create`, the process first makes `path`
    a running train run with `create_run_dir`, which takes the lock). Killed on exit."""
    setup = (
        "from uavmeta.runner.jobs import create_run_dir\n"
        f'create_run_dir({str(path)!r}, {{\'run.json\': b\'{{"status": "running", '
        f'"kind": "train", "algo": "vdrl", "seeds": [0]}}\'}})\n'
        if create
        else "from uavmeta.runner.jobs import run_dir_lock\n"
        f"held = run_dir_lock(pathlib.Path({str(path)!r}))\nheld.__enter__()\n"
    )
    code = f"import pathlib, time\n{setup}print('ready', flush=True)\ntime.sleep(120)\n"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        yield proc
    finally:
        proc.kill()
        proc.wait()
