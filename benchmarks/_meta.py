"""Shared pieces of the meta-learning benchmarks (meta_levers.py, meta_seeds.py): run the
CLI's commands that are missing, read what their runs hold."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from uavmeta.stats import estimate_text, interval_text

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


def study_summaries(runs: dict[str, Path], tasks: int, seeds: int, name: str) -> dict:
    """{init: `adaptation_summary`} of the adapt runs `runs` ({init: run directory}),
    each checked to be a study of `tasks` x `seeds` (else benchmark `name` ends with one
    line)."""
    out = {}
    for init, run in runs.items():
        doc = json.loads((run / "run.json").read_text())
        if (doc["unseen_tasks"], doc["seeds_per_task"]) != (tasks, seeds):
            sys.exit(
                f"{name}: {run} is a study of {doc['unseen_tasks']} x "
                f"{doc['seeds_per_task']}, not {tasks} x {seeds}; give another --out"
            )
        out[init] = _nan_for_null(doc["summary"])
    return out


def _nan_for_null(x):
    """run.json writes a number that does not exist as null; the tables print it as nan."""
    if isinstance(x, dict):
        return {k: _nan_for_null(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan_for_null(v) for v in x]
    return float("nan") if x is None else x


def initial_entropy(run: Path) -> float:
    """Mean policy entropy (nats per decision) over an adapt run's first iteration."""
    import pandas as pd

    m = pd.read_parquet(run / "metrics.parquet", columns=["iteration", "entropy"])
    return float(m.loc[m.iteration == m.iteration.min(), "entropy"].mean())


def ratio(q: dict) -> str:
    """``0.77 [0.60, 0.96]``: a compared quantity's ratio of means and its interval."""
    return estimate_text(q["ratio_of_means"], q["ratio_ci95"], "{:.2f}")


def init_row(label: str, init: str, r: dict) -> str:
    """One markdown row of an initialisation's summary `r` (with ``initial_entropy``):
    label, init, entropy at start, convergence iteration (converged), iterations to 95%
    of the oracle (reached), final G [95% CI], G / oracle."""
    return (
        f"| {label} | {init} | {r['initial_entropy']:.3f} "
        f"| {r['convergence_iteration_mean']:.0f} "
        f"{interval_text(r['convergence_iteration_ci95'], '{:.0f}')} ({r['converged']}) "
        f"| {r['iterations_to_95pct_oracle_mean']:.0f} ({r['reached_95pct_oracle']}) "
        f"| {r['final_G_mean']:.3f} {interval_text(r['final_G_ci95'])} "
        f"| {r['G_over_oracle_mean']:.3f} |"
    )


def targets_row(label: str, pairs: dict, reach: str) -> str:
    """One markdown row of the meta-learning targets from `pairs` ({"meta/random": comparison,
    "meta/pre": ...}): the two convergence ratios, final G meta - random, and the ratio
    of iterations to 95% of the oracle of pair `reach`."""
    mr, mp = pairs["meta/random"], pairs["meta/pre"]
    d = mr["final_G"]
    return (
        f"| {label} | {ratio(mr['convergence_iteration'])} "
        f"| {ratio(mp['convergence_iteration'])} "
        f"| {d['difference_mean']:+.3f} {interval_text(d['difference_ci95'], '{:+.3f}')} "
        f"| {ratio(pairs[reach]['iterations_to_95pct_oracle'])} |"
    )
