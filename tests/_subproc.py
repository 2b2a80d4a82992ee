"""Re-running part of a test file in a fresh pytest process (another JAX configuration:
float64, several host devices), shared by the modules that need one."""

from __future__ import annotations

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
