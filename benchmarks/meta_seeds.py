"""The full-size adaptation study at several meta-training seeds, each alone and pooled.

Run: ``python benchmarks/meta_seeds.py [--meta-seeds 0 1 2] [--tasks 20] [--seeds 10]
[--oracle-nodes 550000] [--out runs/meta_seeds]`` (runs what is missing, then prints
the tables; ``--markdown`` prints them from the results file, running nothing).

One meta-training run is one draw: its layout (the run's seed), its tasks, and where
MAML and pre-training happen to settle. An adaptation study from it pairs T x S curves,
and its intervals say how well those curves pin down *that* run's initialisations, not
how another seed's would do. For every seed L of ``--meta-seeds`` this runs the paper's
setting with the CLI's defaults, in ``OUT/L<L>/``:

    uavmeta meta-train --preset paper --seed L --out meta
    uavmeta pretrain --meta meta --out pre
    uavmeta adapt --init meta|pre --out adapt-meta|adapt-pre   (and the oracle flags)
    uavmeta adapt --init random --like meta --out adapt-random

then compares meta against random, meta against pre-trained and pre-trained against
random within each seed (`uavmeta.meta.adapt.compare_adaptations`: intervals over the
unseen tasks) and over all seeds pooled (`compare_adaptation_groups`: intervals over
the seeds; what `uavmeta adapt-compare OUT/L{0,1,2}/adapt-{meta,random}` prints). The
oracle stops at ``--oracle-nodes`` plans per task (600 s cap), so its lines do not
depend on the machine's load. A complete run directory is kept, an interrupted one
resumed. Results go to ``benchmarks/results/meta_seeds.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from _learning import RESULTS, load_results, save_results
from _meta import INITS, init_row, initial_entropy, run_missing, study_summaries, targets_row
from _script import run_script

RESULTS_FILE = RESULTS / "meta_seeds.json"
COMMAND = "nice -n 5 python benchmarks/meta_seeds.py"
PAIRS = (("meta", "random"), ("meta", "pre"), ("pre", "random"))
"""The comparisons (A, B) of every seed, and pooled."""


def seed_commands(seed: int, out: Path, study: list[str]) -> dict:
    """{'meta'|'pre'|'adapt-<init>': (run directory, argv)} of meta-training seed `seed`."""
    d = out / f"L{seed}"
    return {
        "meta": (d / "meta", ["meta-train", "--preset", "paper", "--seed", str(seed)]),
        "pre": (d / "pre", ["pretrain", "--meta", str(d / "meta")]),
        "adapt-meta": (d / "adapt-meta", ["adapt", "--init", str(d / "meta"), *study]),
        "adapt-pre": (d / "adapt-pre", ["adapt", "--init", str(d / "pre"), *study]),
        "adapt-random": (
            d / "adapt-random",
            ["adapt", "--init", "random", "--like", str(d / "meta"), *study],
        ),
    }


def summarise(per_seed: dict[int, dict], entropies: dict[int, dict]) -> dict:
    """The results document's rows: each seed's summaries and comparisons, and the
    comparisons pooled over the seeds."""
    from uavmeta.meta.adapt import COMPARED, compare_adaptation_groups, compare_adaptations

    def slim(cmp: dict) -> dict:
        return {k: cmp[k] for k in COMPARED}

    rows = {}
    for seed, s in per_seed.items():
        # per_curve kept: the intervals can be made again from the file, by another rule
        rows[str(seed)] = {
            **{i: {**s[i], "initial_entropy": entropies[seed][i]} for i in INITS},
            "pairs": {f"{a}/{b}": slim(compare_adaptations(s[a], s[b])) for a, b in PAIRS},
        }
    pooled = {}
    if len(per_seed) > 1:
        for a, b in PAIRS:
            cmp = compare_adaptation_groups([(s[a], s[b]) for s in per_seed.values()])
            pooled[f"{a}/{b}"] = {**slim(cmp), "interval": cmp["interval"]}
    return {"seeds": rows, "pooled": pooled}


def seeds_markdown(doc: dict) -> str:
    """Two markdown tables: every initialisation of every seed, then the paired targets
    by seed and pooled."""
    rows, pooled, s = doc["rows"]["seeds"], doc["rows"]["pooled"], doc["study"]
    a = [
        "| meta-training seed | init | entropy at start | convergence iteration (converged) "
        "| iterations to 95% of oracle (reached) | final G [95% CI] | G / oracle |",
        "|---|---|---|---|---|---|---|",
    ]
    for seed, r in rows.items():
        for i in INITS:
            a.append(init_row(seed if i == "meta" else "", i, r[i]))
    b = [
        "| meta-training seed | convergence, meta / random (target <= 0.50) "
        "| convergence, meta / pre (target <= 0.64) "
        "| final G, meta - random (target: not below 0) | to 95% of oracle, meta / pre |",
        "|---|---|---|---|---|",
    ]
    lines = [(seed, r["pairs"]) for seed, r in rows.items()]
    if pooled:
        lines.append((f"pooled ({len(rows)} seeds)", pooled))
    b += [targets_row(name, p, reach="meta/pre") for name, p in lines]
    # rows stored with their per-curve values were summarised by the rules of 2026-12-21
    by_task = all("per_curve" in r["meta"] for r in rows.values())
    how = (
        "A seed's intervals are over its unseen tasks (each task's mean over its seeds): "
        "95% t-intervals of the means and differences, Fieller's for the ratios; the pooled "
        "row's are over the meta-training seeds ((no interval): too few seeds to bound it)."
        if by_task
        else "A seed's ratios have 95% paired bootstrap intervals over its curves and its "
        "differences 95% t-intervals; the pooled row's intervals come from a bootstrap of "
        "the seeds, then of the curves within each (the rules before 2026-12-21)."
    )
    caption = (
        f"\n{s['tasks']} unseen tasks x {s['seeds']} seeds per meta-training seed, "
        f"{s['iterations']} adaptation iterations, oracle {s['oracle_nodes']:,} plans per "
        f"task; entropy in nats per decision. {how}\n"
        f"Tables: `python benchmarks/meta_seeds.py --markdown`; rows: `{COMMAND}`.\n"
    )
    return "\n".join(a) + "\n\n" + "\n".join(b) + "\n" + caption


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/meta_seeds"), help="run directory")
    p.add_argument("--meta-seeds", type=int, nargs="+", default=[0, 1, 2], metavar="L")
    p.add_argument("--tasks", type=int, default=20, help="unseen tasks per study")
    p.add_argument("--seeds", type=int, default=10, help="seeds per unseen task")
    p.add_argument("--oracle-nodes", type=int, default=550_000, help="plans per oracle search")
    p.add_argument("--markdown", action="store_true", help="print the tables from the results file")
    args = p.parse_args()
    if args.markdown:
        if not RESULTS_FILE.is_file():
            p.error(f"--markdown: no results yet ({RESULTS_FILE}); run without it first")
        print(seeds_markdown(json.loads(RESULTS_FILE.read_text())))
        return
    for name in ("tasks", "seeds", "oracle_nodes"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')}: must be at least 1, got {getattr(args, name)}")
    if len(set(args.meta_seeds)) != len(args.meta_seeds):
        p.error(f"--meta-seeds: each seed once, got {args.meta_seeds}")
    study = {
        "tasks": args.tasks,
        "seeds": args.seeds,
        "iterations": 2000,
        "oracle_nodes": args.oracle_nodes,
        "oracle_seconds": 600.0,
    }
    flags = ["--unseen-tasks", str(args.tasks), "--seeds", str(args.seeds)]
    flags += ["--oracle-seconds", str(study["oracle_seconds"])]
    flags += ["--oracle-nodes", str(args.oracle_nodes)]
    uavmeta = [sys.executable, "-m", "uavmeta"]
    per_seed, entropies = {}, {}
    for seed in args.meta_seeds:
        cmds = seed_commands(seed, args.out, flags)
        run_missing(cmds, uavmeta, "meta_seeds")
        runs = {i: cmds[f"adapt-{i}"][0] for i in INITS}
        per_seed[seed] = study_summaries(runs, args.tasks, args.seeds, "meta_seeds")
        entropies[seed] = {i: initial_entropy(run) for i, run in runs.items()}
    doc = load_results(RESULTS_FILE, keep=False, study=study)
    doc["rows"] = summarise(per_seed, entropies)
    doc["meta_seeds"] = list(args.meta_seeds)
    save_results(RESULTS_FILE, doc)
    print(seeds_markdown(doc))


if __name__ == "__main__":
    run_script(main, "meta_seeds", resumable=True)
