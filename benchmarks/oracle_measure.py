"""Measure the oracle: time, nodes, proofs and gaps on generated worlds.

    python benchmarks/oracle_measure.py small --worlds 20 --time-limit 60
    python benchmarks/oracle_measure.py paper --worlds 10 --time-limit 60

`small`: paper preset with N=3, C=6, K=5; `paper`: the paper preset. Seeds 0..worlds-1
through `generate_instance`. Prints one JSON line per world, then a summary line
(medians of seconds and nodes, proven count, mean gap).
"""

from __future__ import annotations

import argparse
import json
import statistics

from _script import run_script

from uavmeta.config import load_config
from uavmeta.oracle import oracle_utility
from uavmeta.scenario.instance import generate_instance

WORLDS = {
    "small": ("world.n_drones=3", "world.n_clusters=6", "world.max_steps=5"),
    "paper": (),
}


def main(argv=None) -> None:
    """Command-line entry: see the module docstring."""
    ap = argparse.ArgumentParser()
    ap.add_argument("world", choices=sorted(WORLDS))
    ap.add_argument("--worlds", type=int, default=10)
    ap.add_argument("--time-limit", type=float, default=60.0)
    args = ap.parse_args(argv)
    cfg = load_config("paper", WORLDS[args.world])
    rows = []
    for seed in range(args.worlds):
        res = oracle_utility(generate_instance(cfg, seed), time_limit=args.time_limit)
        row = {
            "seed": seed,
            "G": res.utility,
            "upper_bound": res.upper_bound,
            "gap": res.gap,
            "proven": res.proven,
            "nodes": res.nodes,
            "seconds": res.seconds,
            "method": res.method,
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(
        json.dumps(
            {
                "world": args.world,
                "worlds": len(rows),
                "proven": sum(r["proven"] for r in rows),
                "median_seconds": statistics.median(r["seconds"] for r in rows),
                "median_nodes": statistics.median(r["nodes"] for r in rows),
                "mean_gap": statistics.fmean(r["gap"] for r in rows),
                "max_gap": max(r["gap"] for r in rows),
            }
        )
    )


if __name__ == "__main__":
    run_script(main, "oracle_measure")
