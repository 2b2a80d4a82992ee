"""The quality table: every algorithm against the oracle on the same ten worlds.

Run: ``python benchmarks/quality.py [--episodes 1 16] [--iterations 2000] [--seeds 10]
[--oracle-seconds 45] [--only NAME ...]``

Each algorithm of `ALGORITHMS` is trained on the `paper` preset (fixed mode) on seeds
0..S-1 for the given iterations, once per episodes-per-iteration value E (the
heuristics, which do not learn, once). A row gives the mean final G (last 10% of the
iterations) with its 95% interval over seeds, G as a share of the oracle's G on the
same worlds (mean of the per-world ratios, and their range), the seeds that converged
(the rule of docs/learning.md) and the wall time of the training, compilation
included. The oracle (``uavmeta oracle --preset paper --seed S --time-limit T``) is
cached in ``benchmarks/results/oracle_paper.json``; results go to
``benchmarks/results/quality.json`` (``--resume`` keeps the rows already there).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _learning import RESULTS, mean_ci, oracle_table, train_variant

from uavmeta.reproduce.studies import learner_overrides

# Step sizes: each learner's best pair of the same sweep (benchmarks/lr_sweep.py), kept
# in src (`uavmeta.reproduce.studies`) and shared with `uavmeta reproduce`.
ALGORITHMS: dict[str, list[str]] = {
    **{name: learner_overrides(name) for name in ("vdrl", "iac", "qmix")},
    "random": ["algo.name=random"],
    "greedy": ["algo.name=greedy"],
}
"""Algorithm -> its overrides of the `paper` preset (a new algorithm is one entry)."""

HEURISTICS = ("random", "greedy", "stay_home")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, nargs="+", default=[1, 16])
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--oracle-seconds", type=float, default=45.0)
    ap.add_argument("--only", nargs="*", default=None, help="algorithms to run (default all)")
    ap.add_argument(
        "--oracle-any-version",
        action="store_true",
        help="use cached oracle results computed by other oracle sources (same world)",
    )
    ap.add_argument("--resume", action="store_true", help="keep the rows already in quality.json")
    args = ap.parse_args()
    seeds = list(range(args.seeds))
    oracle = oracle_table(
        "paper",
        seeds,
        args.oracle_seconds,
        RESULTS / "oracle_paper.json",
        any_version=args.oracle_any_version,
    )
    best = np.array([oracle[s]["G"] for s in seeds])
    out = RESULTS / "quality.json"
    doc = json.loads(out.read_text()) if out.is_file() else {}
    doc.update({"preset": "paper", "seeds": seeds, "oracle_G": best.tolist()})
    rows = doc.setdefault("rows", {})
    for name in args.only or list(ALGORITHMS):
        for e in args.episodes[:1] if name in HEURISTICS else args.episodes:
            ov = [*ALGORITHMS[name], f"train.episodes_per_iteration={e}"]
            old = rows.get(f"{name} E={e}")
            if (
                args.resume
                and old
                and old["overrides"] == ov
                and old["iterations"] == args.iterations
            ):
                continue
            r = train_variant("paper", ov, seeds, iterations=args.iterations)
            rows[f"{name} E={e}"] = {
                "algo": name,
                "episodes": e,
                "iterations": args.iterations,
                "overrides": ov,
                **r,
            }
            print(f"{name} E={e}: G {mean_ci(r['final_G'])}, {r['wall_s']:.0f} s", flush=True)
            RESULTS.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(doc, indent=1) + "\n")
    print()
    print(f"oracle G (time limit {args.oracle_seconds:g} s per world): {mean_ci(best)}")
    print()
    print("| algorithm | E | final G [95% CI] | G / oracle (range) | converged | wall s |")
    print("|---|---|---|---|---|---|")
    same = [
        r
        for r in rows.values()
        if r["iterations"] == args.iterations and len(r["final_G"]) == len(seeds)
    ]
    for r in sorted(same, key=lambda r: -np.mean(r["final_G"])):
        ratio = np.array(r["final_G"]) / best
        conv = sum(c is not None for c in r["converged"])
        print(
            f"| {r['algo']} | {r['episodes']} | {mean_ci(r['final_G'])} | "
            f"{ratio.mean():.1%} ({ratio.min():.0%}-{ratio.max():.0%}) | "
            f"{conv}/{len(seeds)} | {r['wall_s']:.0f} |"
        )


if __name__ == "__main__":
    main()
