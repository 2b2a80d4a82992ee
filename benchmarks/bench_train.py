"""VD-RL training throughput, against the previous design in the same process.

Run: ``python benchmarks/bench_train.py [--quick]`` (the same as ``uavmeta bench train``).
Prints a table, then one JSON line with the figures and the ratio.
"""

import sys

from uavmeta.cli import app

if __name__ == "__main__":
    app(["bench", "train", *sys.argv[1:]])
