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
per-seed differences). Results go to ``benchmarks/results/ablation_E{E}.json``.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _learning import RESULTS, mean_ci, train_variant

ROWS: dict[str, tuple[str, list[str]]] = {
    "A": ("IAC as the paper (shared network, one-step TD, own credit)", ["algo.name=iac"]),
    "B": ("IAC, separate networks", ["algo.name=iac", "algo.shared_network=false"]),
    "C": (
        "IAC, separate networks, GAE(0.95)",
        ["algo.name=iac", "algo.shared_network=false", "algo.estimator=gae"],
    ),
    "D": ("VD-RL default (separate, GAE(0.95), wall-time team credit)", ["algo.name=vdrl"]),
    "E": ("VD-RL, wall-time credit, one-step TD (lam = 0)", ["algo.name=vdrl", "algo.lam=0"]),
    "F": ("VD-RL, wall-time credit, Monte Carlo (lam = 1)", ["algo.name=vdrl", "algo.lam=1"]),
    "G": (
        "VD-RL, step credit (eq. 8-11), shared team advantage A_k/N",
        ["algo.name=vdrl", "algo.credit=step", "algo.actor_advantage=team_share"],
    ),
    "H": (
        "VD-RL as written (paper_as_written: step credit, per-drone A~)",
        ["algo.name=vdrl", "algo.credit=step"],
    ),
}
"""Row -> (description, overrides of the `paper` preset)."""

COMMON = ["train.actor_lr=3e-3", "train.critic_lr=3e-3"]
"""Step sizes of every row: IAC's pick of the sweep (benchmarks/lr_sweep.py), within 0.011
of VD-RL's best there, so the gap is not inflated by IAC's step size."""

STEPS = [
    ("architecture: shared -> separate networks", "B", "A"),
    ("estimator: one-step TD -> GAE(0.95), own credit", "C", "B"),
    ("credit: own -> team (wall time), GAE", "D", "C"),
    ("total: VD-RL default - IAC as the paper", "D", "A"),
    ("credit: own -> team (wall time), one-step TD", "E", "B"),
    ("estimator: one-step TD -> GAE(0.95), team wall-time credit", "D", "E"),
    ("estimator: GAE(0.95) -> Monte Carlo, team wall-time credit", "F", "D"),
    ("credit: step-indexed team A_k/N -> wall-time team, one-step TD", "E", "G"),
    ("actor advantage: A_k/N -> per-drone A~ (the paper as written)", "H", "G"),
    ("VD-RL default - the paper as written", "D", "H"),
]
"""(what changes, row after, row before): paired differences after - before."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=1)
    ap.add_argument("--only", nargs="*", default=None, help="rows to run, e.g. A B")
    ap.add_argument(
        "--resume", action="store_true", help="keep the rows already in the results file"
    )
    args = ap.parse_args()
    seeds = list(range(args.seeds))
    out = RESULTS / f"ablation_E{args.episodes}.json"
    doc = json.loads(out.read_text()) if out.is_file() else {}
    if doc.get("iterations") != args.iterations or doc.get("seeds") != seeds:
        doc = {}
    doc.update({"preset": "paper", "iterations": args.iterations, "seeds": seeds})
    rows = doc.setdefault("rows", {})
    for key in args.only or list(ROWS):
        if key in rows and args.resume:
            continue
        desc, ov = ROWS[key]
        ov = [*ov, *COMMON, f"train.episodes_per_iteration={args.episodes}"]
        rows[key] = {
            "description": desc,
            "overrides": ov,
            **train_variant("paper", ov, seeds, args.iterations),
        }
        print(f"{key}: {desc}: G {mean_ci(rows[key]['final_G'])}", flush=True)
        RESULTS.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(doc, indent=1) + "\n")
    print()
    print("| row | variant | final G [95% CI] | converged |")
    print("|---|---|---|---|")
    for key, r in rows.items():
        conv = sum(c is not None for c in r["converged"])
        print(f"| {key} | {r['description']} | {mean_ci(r['final_G'])} | {conv}/{len(seeds)} |")
    print()
    print("| change | rows | paired difference of final G [95% CI] |")
    print("|---|---|---|")
    for what, after, before in STEPS:
        if after in rows and before in rows:
            diff = np.array(rows[after]["final_G"]) - np.array(rows[before]["final_G"])
            print(f"| {what} | {after} - {before} | {mean_ci(diff)} |")


if __name__ == "__main__":
    main()
