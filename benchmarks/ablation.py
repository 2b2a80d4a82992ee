"""The gap between VD-RL and IAC, split into its causes, paired over the same worlds.

Run: ``python benchmarks/ablation.py [--iterations 2000] [--seeds 10] [--episodes 1]``

Every row of `ROWS` is trained on the `paper` preset with the same step sizes
(`COMMON`) and the same seeds 0..S-1 (so the same worlds and initial keys). Going down
the main chain changes one thing at a time, from IAC as the paper runs it to the default VD-RL:

- architecture: one shared network with the drone id -> separate networks per drone;
- estimator: one-step TD error (critic on its square) -> GAE(0.95), critic on the
  lambda-return;
- credit: the drone's own service mu_{n,k} -> the team service landing in wall time
  while the decision is in force (R_{n,k}).

The side rows isolate the same factors another way: the estimator with team credit
(one-step TD vs GAE vs Monte Carlo), step-indexed against wall-time credit, and the
paper's per-drone advantage against the shared team advantage A_k / N. Each step is
reported as a paired difference of final G (mean and 95% t-interval over seeds of the
per-seed differences). Results go to ``benchmarks/results/ablation_E{E}.json``
(``--resume`` keeps the rows already there); ``--markdown`` prints both tables from it
without training anything.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _learning import RESULTS, g_ci, load_results, mean_ci, save_results, train_variant
from _script import run_script

from uavmeta.reproduce.studies import ABLATION_ROWS, ABLATION_STEP_SIZES, ABLATION_STEPS

# The rows, their common step sizes and the steps live in src, shared with
# `uavmeta reproduce` (its REPORT.md has the main chain A -> D).
ROWS = ABLATION_ROWS
COMMON = ABLATION_STEP_SIZES
STEPS = ABLATION_STEPS


def ablation_markdown(doc: dict, episodes: int = 1) -> str:
    """The ablation of `doc` (ablation_E{E}.json) as markdown: the rows (final G,
    converged seeds), then the paired differences of `STEPS` whose two rows are there
    (mean [95% CI] over seeds, and on how many seeds the change raised G)."""
    rows = doc["rows"]
    n = len(doc["seeds"])
    lines = ["| row | variant | final G [95% CI] | converged |", "|---|---|---|---|"]
    for key in [k for k in ROWS if k in rows]:
        r = rows[key]
        conv = sum(c is not None for c in r["converged"])
        lines.append(f"| {key} | {r['description']} | {g_ci(r['final_G'])} | {conv}/{n} |")
    lines += [
        "",
        "| change | rows | paired difference of final G [95% CI] | seeds raised |",
        "|---|---|---|---|",
    ]
    for what, after, before in STEPS:
        if after in rows and before in rows:
            diff = np.array(rows[after]["final_G"]) - np.array(rows[before]["final_G"])
            lines.append(
                f"| {what} | {after} - {before} | {mean_ci(diff)} | {int((diff > 0).sum())}/{n} |"
            )
    missing = [k for k in ROWS if k not in rows]
    if missing:
        lines += ["", f"Rows not yet run: {', '.join(missing)}."]
    lines += [
        "",
        f"Seeds {doc['seeds'][0]}-{doc['seeds'][-1]} of the `{doc['preset']}` preset, "
        f"E = {episodes}, {doc['iterations']} iterations, every row with "
        f"{' '.join(COMMON)}.",
        f"Tables: `python benchmarks/ablation.py --markdown`; rows: "
        f"`nice -n 5 python benchmarks/ablation.py --resume"
        f"{'' if episodes == 1 else f' --episodes {episodes}'}`.",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=1)
    ap.add_argument("--only", nargs="*", default=None, help="rows to run, e.g. A B")
    ap.add_argument(
        "--resume", action="store_true", help="keep the rows already in the results file"
    )
    ap.add_argument(
        "--markdown",
        action="store_true",
        help="print the tables from the results file and exit, training nothing",
    )
    args = ap.parse_args()
    out = RESULTS / f"ablation_E{args.episodes}.json"
    if args.markdown:
        print(ablation_markdown(json.loads(out.read_text()), args.episodes))
        return
    unknown = [k for k in args.only or [] if k not in ROWS]
    if unknown:
        ap.error(f"--only {unknown[0]}: unknown row; allowed: {', '.join(ROWS)}")
    seeds = list(range(args.seeds))
    # rows of other --only selections are kept; --resume decides which rows rerun
    doc = load_results(out, True, iterations=args.iterations, seeds=seeds)
    rows = doc["rows"]
    for key in args.only or list(ROWS):
        desc, ov = ROWS[key]
        ov = [*ov, *COMMON, f"train.episodes_per_iteration={args.episodes}"]
        if args.resume and key in rows and rows[key]["overrides"] == ov:
            continue
        rows[key] = {
            "description": desc,
            "overrides": ov,
            **train_variant("paper", ov, seeds, args.iterations),
        }
        print(f"{key}: {desc}: G {g_ci(rows[key]['final_G'])}", flush=True)
        save_results(out, doc)
    print()
    print(ablation_markdown(doc, args.episodes))


if __name__ == "__main__":
    run_script(main, "ablation", resumable=True)
