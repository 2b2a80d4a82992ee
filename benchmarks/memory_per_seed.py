"""Peak memory of whole `uavmeta train` runs per seed, against `estimate_memory`.

The memory check before a run (docs/scale.md) compares `estimate_memory` with the
memory available, so it must not be below what a run holds. This script runs
``uavmeta train`` on a world at two seed counts, each in a fresh process, and takes
each process's peak resident memory (``getrusage(RUSAGE_CHILDREN)``, whose maximum
grows with the larger count run second). The slope between the two counts leaves out
the fixed cost of Python, JAX and the compiled programs; each run compiles its own
program (its shapes differ), so the compilation's memory, about 0.3 GB, cancels too.
It prints a table, then one JSON line with the measured and estimated bytes per seed
and their ratio (above 1: the estimate is low).

Run: ``python benchmarks/memory_per_seed.py [--quick] [--preset P] [--set k=v ...]``.
The default world is tiny (2 drones, 3 clusters, 5 users each, K = 3), where the
networks' state is nearly all of a seed's memory; ``--quick`` uses 10 and 500 seeds
instead of 10 and 2000.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

from _script import run_script

from uavmeta.config import load_config
from uavmeta.runner.scale import estimate_memory

TINY = [
    "world.n_drones=2",
    "world.n_clusters=3",
    "world.users_per_cluster=5",
    "world.max_steps=3",
]


def _peak_rss_bytes(preset: str, overrides: list[str], seeds: int, iterations: int) -> int:
    """Peak resident memory of any child so far, after one ``uavmeta train`` run."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable, "-m", "uavmeta", "train", "--preset", preset,
            "--seeds", str(seeds), "--iterations", str(iterations), "--quiet",
            "--set", "run.chunk_iterations=10", "--out", str(Path(tmp) / "run"),
        ]  # fmt: skip
        for o in overrides:
            cmd += ["--set", o]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024  # kB on Linux


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--set", dest="overrides", action="append", default=None)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--iterations", type=int, default=20)
    args = ap.parse_args()
    overrides = TINY if args.overrides is None else args.overrides
    low, high = (10, 500) if args.quick else (10, 2000)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    small = _peak_rss_bytes(args.preset, overrides, low, args.iterations)
    large = _peak_rss_bytes(args.preset, overrides, high, args.iterations)
    measured = (large - small) / (high - low)
    cfg = load_config(args.preset, overrides)
    estimated = estimate_memory(cfg, 1)
    print(f"world: --preset {args.preset} " + " ".join(f"--set {o}" for o in overrides))
    print(f"peak RSS: {small / 1e6:.0f} MB at {low} seeds, {large / 1e6:.0f} MB at {high}")
    print(f"per seed: measured {measured / 1e6:.3f} MB, estimate {estimated / 1e6:.3f} MB")
    out = {
        "seeds": [low, high],
        "peak_rss_bytes": [small, large],
        "measured_bytes_per_seed": measured,
        "estimate_bytes_per_seed": estimated,
        "measured_over_estimate": measured / estimated,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    run_script(main, "memory_per_seed")
