"""VD-RL training throughput; same as ``uavmeta bench train [--quick]``.

Usage: python benchmarks/bench_train.py [--quick]
"""

import sys

from uavmeta.config import load_config
from uavmeta.runner.bench import bench_train

if __name__ == "__main__":
    bench_train(load_config("paper"), quick="--quick" in sys.argv[1:])
