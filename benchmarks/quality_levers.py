"""What moves the default VD-RL toward the oracle: one change at a time, paired.

Run: ``python benchmarks/quality_levers.py [--iterations 2000] [--seeds 10] [--resume]``
(``--markdown`` prints the table from the results file, training nothing).

Each row of `LEVERS` is the `paper` preset (the default VD-RL at its swept step sizes,
E = 1) with one change: the step-size schedule, GAE's lambda, the networks' width or
activation, an entropy bonus on the actors, more episodes per update. Every row trains
on seeds 100-109, the step-size sweep's worlds, not the seeds 0-9 that the quality table
judges on, so a lever found here can be carried there without being fitted to it. A row
gives the mean final G (last 10% of the iterations) with its 95% interval over seeds,
the paired difference from the default row on the same worlds and initial keys, the
seeds it raised, the converged seeds and the policies' mean entropy over the last 10% of
the iterations (nats per decision: near 0 means every drone flies one fixed plan).
Results go to ``benchmarks/results/quality_levers.json``; ``--resume`` keeps the rows
already there.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _learning import RESULTS, g_ci, load_results, mean_ci, save_results, train_variant
from _script import run_script

LEVERS: dict[str, list[str]] = {
    "default": [],
    "inverse schedule, halving in 300 iterations": ["train.lr_decay_iterations=300"],
    "inverse schedule, halving in 3000 iterations": ["train.lr_decay_iterations=3000"],
    "constant step sizes": ["train.lr_schedule=constant"],
    "actor_lr 2e-2, halving in 300 iterations": [
        "train.actor_lr=2e-2",
        "train.lr_decay_iterations=300",
    ],
    "lambda 0 (one-step TD)": ["algo.lam=0.0"],
    "lambda 0.8": ["algo.lam=0.8"],
    "lambda 1 (Monte Carlo)": ["algo.lam=1.0"],
    "hidden layers 32 x 32": ["network.actor_hidden=[32,32]", "network.critic_hidden=[32,32]"],
    "hidden layers 128 x 128": [
        "network.actor_hidden=[128,128]",
        "network.critic_hidden=[128,128]",
    ],
    "relu activation": ["network.activation=relu"],
    "entropy bonus 0.01": ["train.entropy_coef=0.01"],
    "entropy bonus 0.03": ["train.entropy_coef=0.03"],
    "entropy bonus 0.1": ["train.entropy_coef=0.1"],
    "entropy bonus 0.3": ["train.entropy_coef=0.3"],
    "E = 16": ["train.episodes_per_iteration=16"],
    "E = 16, entropy bonus 0.1": ["train.episodes_per_iteration=16", "train.entropy_coef=0.1"],
    "E = 64": ["train.episodes_per_iteration=64"],
    "E = 64, entropy bonus 0.1": ["train.episodes_per_iteration=64", "train.entropy_coef=0.1"],
    "E = 64, entropy bonus 0.03": ["train.episodes_per_iteration=64", "train.entropy_coef=0.03"],
    "E = 64, actor_lr 3e-2": ["train.episodes_per_iteration=64", "train.actor_lr=3e-2"],
    "E = 64, entropy bonus 0.03, lambda 1": [
        "train.episodes_per_iteration=64",
        "train.entropy_coef=0.03",
        "algo.lam=1.0",
    ],
    "E = 64, entropy bonus 0.03, critic_lr 1e-2": [
        "train.episodes_per_iteration=64",
        "train.entropy_coef=0.03",
        "train.critic_lr=1e-2",
    ],
    "E = 64, entropy bonus 0.03, actor_lr 3e-3": [
        "train.episodes_per_iteration=64",
        "train.entropy_coef=0.03",
        "train.actor_lr=3e-3",
    ],
    "E = 64, entropy bonus 0.03, actor_lr 2e-2": [
        "train.episodes_per_iteration=64",
        "train.entropy_coef=0.03",
        "train.actor_lr=2e-2",
    ],
    "E = 64, entropy bonus 0.03, halving in 3000 iterations": [
        "train.episodes_per_iteration=64",
        "train.entropy_coef=0.03",
        "train.lr_decay_iterations=3000",
    ],
    "E = 64, entropy bonus 0.03, hidden layers 32 x 32": [
        "train.episodes_per_iteration=64",
        "train.entropy_coef=0.03",
        "network.actor_hidden=[32,32]",
        "network.critic_hidden=[32,32]",
    ],
    "E = 64, entropy bonus 0.03, lambda 0.8": [
        "train.episodes_per_iteration=64",
        "train.entropy_coef=0.03",
        "algo.lam=0.8",
    ],
    "E = 64, entropy bonus 0.05": ["train.episodes_per_iteration=64", "train.entropy_coef=0.05"],
    "E = 16, entropy bonus 0.05": ["train.episodes_per_iteration=16", "train.entropy_coef=0.05"],
}
"""Row -> its overrides of the `paper` preset (a new lever is one entry)."""

RESULTS_FILE = RESULTS / "quality_levers.json"
COMMAND = "nice -n 5 python benchmarks/quality_levers.py --resume"


def levers_markdown(doc: dict) -> str:
    """The rows of `doc` (quality_levers.json) as one markdown table, in `LEVERS` order."""
    rows = doc["rows"]
    base = np.asarray(rows["default"]["final_G"]) if "default" in rows else None
    n = len(doc["seeds"])
    lines = [
        "| change to the default VD-RL | final G [95% CI] | minus default, paired [95% CI] "
        "| seeds raised | converged | final entropy, nats |",
        "|---|---|---|---|---|---|",
    ]
    for name in [k for k in LEVERS if k in rows]:
        r = rows[name]
        g = np.asarray(r["final_G"])
        if name == "default" or base is None:
            diff, raised = "-", "-"
        else:
            diff = mean_ci(g - base)
            raised = f"{int(np.sum(g > base))}/{n}"
        conv = sum(x is not None for x in r["converged"])
        lines.append(
            f"| {name} | {g_ci(g)} | {diff} | {raised} | {conv}/{n} | {r['entropy']:.3f} |"
        )
    lines += [
        "",
        f"Seeds {doc['seeds'][0]}-{doc['seeds'][-1]} of the `{doc['preset']}` preset (the "
        f"step-size sweep's worlds), {doc['iterations']} iterations, E = 1 unless stated; "
        "final entropy = mean policy entropy over the last 10% of the iterations.",
        f"Table: `python benchmarks/quality_levers.py --markdown`; rows: `{COMMAND}`.",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument(
        "--resume", action="store_true", help="keep the rows already in the results file"
    )
    ap.add_argument(
        "--markdown",
        action="store_true",
        help="print the table from quality_levers.json and exit, training nothing",
    )
    args = ap.parse_args()
    if args.markdown:
        print(levers_markdown(json.loads(RESULTS_FILE.read_text())))
        return
    seeds = list(range(100, 100 + args.seeds))
    doc = load_results(RESULTS_FILE, args.resume, iterations=args.iterations, seeds=seeds)
    rows = doc["rows"]
    for name, ov in LEVERS.items():
        if name in rows and rows[name]["overrides"] == ov:
            continue
        r = train_variant("paper", ov, seeds, iterations=args.iterations, extra=("entropy",))
        rows[name] = {"overrides": ov, **r}
        print(f"{name}: G {g_ci(r['final_G'])}, entropy {r['entropy']:.3f}", flush=True)
        save_results(RESULTS_FILE, doc)
    print()
    print(levers_markdown(doc))


if __name__ == "__main__":
    run_script(main, "quality_levers", resumable=True)
