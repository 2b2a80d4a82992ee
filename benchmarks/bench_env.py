"""Simulator throughput: the batched jitted rollout against the plain-Python reference.

Run: ``python benchmarks/bench_env.py [--quick]`` (the same as ``uavmeta bench env``).
Prints a table, then one JSON line with the figures and the ratios.
"""

import sys

from uavmeta.cli import app

if __name__ == "__main__":
    app(["bench", "env", *sys.argv[1:]])
