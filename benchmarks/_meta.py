"""Shared pieces of the meta-learning benchmarks (meta_levers.py, meta_seeds.py): run the
CLI's commands that are missing, read what their runs hold."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

INITS = ("meta", "pre", "random")
"""The three initialisations of an adaptation study."""


def complete(run: Path) -> bool:
    """Whether `run` is a run directory whose run.json says it is complete."""
    try:
        return json.loads((run / "run.json").read_text()).get("status") == "complete"
    except (OSError, ValueError):
        return False


def run_missing(cmds: dict, uavmeta: list[str], name: str) -> None:
    """Run each command of `cmds` ({label: (run directory, argv after ``uavmeta``)})
    whose directory is not a complete run: an interrupted one is resumed from its
    checkpoint, anything else in its place replaced. A failed command (or Ctrl-C, after
    the command has saved its checkpoint) ends the benchmark `name` with one line."""
    for run, argv in cmds.values():
        if complete(run):
            continue
        again = ["--resume"] if (run / "run.json").is_file() else ["--force"]
        full = [*uavmeta, *argv, "--out", str(run), *again, "--quiet"]
        print("+", " ".join(full[len(uavmeta) - 1 :]), flush=True)
        proc = subprocess.Popen(full)
        while True:
            try:
                code = proc.wait()
                break
            except KeyboardInterrupt:  # the command got it too: let it save its checkpoint
                continue
        if code:
            sys.exit(f"{name}: {run} stopped (exit {code}); rerun to continue it")


def initial_entropy(run: Path) -> float:
    """Mean policy entropy (nats per decision) over an adapt run's first iteration."""
    import pandas as pd

    m = pd.read_parquet(run / "metrics.parquet", columns=["iteration", "entropy"])
    return float(m.loc[m.iteration == m.iteration.min(), "entropy"].mean())


def ci(lo_hi, fmt="{:.3f}") -> str:
    """``[lo, hi]`` formatted with `fmt`."""
    return "[" + ", ".join(fmt.format(v) for v in lo_hi) + "]"
