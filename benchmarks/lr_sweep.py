"""The same step-size sweep for every learner, so that no algorithm wins by tuning.

Run: ``python benchmarks/lr_sweep.py [--iterations 1000] [--seeds 10] [--only NAME ...]``

Every learner of `LEARNERS` is trained on the `paper` preset (one episode per
iteration, the preset's schedule) for each pair of `ACTOR_LRS` x `CRITIC_LRS`, on seeds
100-109: worlds other than the seeds 0-9 of the quality and ablation tables, so the
choice is not fitted to the worlds it is judged on. Prints one markdown table (mean
final G with its 95% interval over seeds, converged seeds, wall time) and each learner's
best pair, and writes ``benchmarks/results/lr_sweep.json`` (``--resume`` keeps the pairs
already there). 15 runs of 10 seeds x 1000 iterations per learner. ``--markdown``
prints the tables and the chosen pairs from lr_sweep.json without training anything.
"""

from __future__ import annotations

import argparse
import json

from _learning import RESULTS, g_ci, load_results, save_results, train_variant
from _script import run_script

ACTOR_LRS = (3e-4, 1e-3, 3e-3, 1e-2, 3e-2)
CRITIC_LRS = (1e-3, 3e-3, 1e-2)

LEARNERS: dict[str, list[str]] = {
    "vdrl": ["algo.name=vdrl"],
    "iac": ["algo.name=iac"],
    "qmix": ["algo.name=qmix"],
    "ippo": ["algo.name=ippo"],
    "mappo": ["algo.name=mappo"],
}
"""Learner -> its overrides of the `paper` preset (a new learner is one entry)."""


COMMAND = "nice -n 5 python benchmarks/lr_sweep.py --resume"
"""The command that (re)computes the missing pairs of lr_sweep.json."""


def best_pairs(rows: dict) -> dict[str, tuple[float, float, float]]:
    """Learner -> (mean final G, actor_lr, critic_lr) of its best pair in `rows`."""
    best: dict[str, tuple[float, float, float]] = {}
    for r in rows.values():
        g = sum(r["final_G"]) / len(r["final_G"])
        if r["learner"] not in best or g > best[r["learner"]][0]:
            best[r["learner"]] = (g, r["actor_lr"], r["critic_lr"])
    return best


def sweep_markdown(doc: dict) -> str:
    """The sweep of `doc` (lr_sweep.json) as markdown: one grid per learner (rows
    actor_lr, columns critic_lr, cells mean final G [95% CI] (converged seeds), the best
    pair in bold), then the chosen pairs and the commands."""
    rows = doc["rows"]
    best = best_pairs(rows)
    n = len(doc["seeds"])
    lines = [
        f"Seeds {doc['seeds'][0]}-{doc['seeds'][-1]} (worlds other than those of the "
        f"tables above), `{doc['preset']}` preset, E = 1, {doc['iterations']} iterations; "
        f"cells: mean final G [95% CI] (converged seeds of {n}); the best pair in bold.",
    ]
    for name in best:
        lines += [
            "",
            f"**{name}**",
            "",
            "| actor_lr \\ critic_lr | " + " | ".join(f"{c:g}" for c in CRITIC_LRS) + " |",
            "|---" * (len(CRITIC_LRS) + 1) + "|",
        ]
        for a in ACTOR_LRS:
            cells = []
            for c in CRITIC_LRS:
                r = rows.get(f"{name} {a:g} {c:g}")
                if r is None:
                    cells.append("-")
                    continue
                conv = sum(x is not None for x in r["converged"])
                mark = "**" if (a, c) == best[name][1:] else ""
                cells.append(f"{mark}{g_ci(r['final_G'])}{mark} ({conv})")
            lines.append(f"| {a:g} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "| learner | chosen actor_lr | chosen critic_lr | mean final G on the sweep's seeds |",
        "|---|---|---|---|",
    ]
    lines += [f"| {k} | {a:g} | {c:g} | {g:.3f} |" for k, (g, a, c) in best.items()]
    lines += [
        "",
        f"Tables: `python benchmarks/lr_sweep.py --markdown`; pairs: `{COMMAND}`.",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=1000)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--only", nargs="*", default=None, help="learners to sweep (default all)")
    ap.add_argument(
        "--resume", action="store_true", help="keep the pairs already in the results file"
    )
    ap.add_argument(
        "--markdown",
        action="store_true",
        help="print the tables from lr_sweep.json and exit, training nothing",
    )
    args = ap.parse_args()
    out = RESULTS / "lr_sweep.json"
    if args.markdown:
        print(sweep_markdown(json.loads(out.read_text())))
        return
    unknown = [n for n in args.only or [] if n not in LEARNERS]
    if unknown:
        ap.error(f"--only {unknown[0]}: unknown learner; allowed: {', '.join(LEARNERS)}")
    seeds = list(range(100, 100 + args.seeds))
    doc = load_results(out, args.resume, iterations=args.iterations, seeds=seeds)
    rows = doc["rows"]
    names = args.only or list(LEARNERS)
    for name in names:
        for a in ACTOR_LRS:
            for c in CRITIC_LRS:
                if f"{name} {a:g} {c:g}" in rows:
                    continue
                ov = [*LEARNERS[name], f"train.actor_lr={a}", f"train.critic_lr={c}"]
                r = train_variant("paper", ov, seeds, iterations=args.iterations)
                rows[f"{name} {a:g} {c:g}"] = {"learner": name, "actor_lr": a, "critic_lr": c, **r}
                print(
                    f"{name:6s} actor {a:<6g} critic {c:<6g} G {g_ci(r['final_G'])} "
                    f"converged {sum(x is not None for x in r['converged'])}/{len(seeds)} "
                    f"{r['wall_s']:.0f} s",
                    flush=True,
                )
                save_results(out, doc)
    best = best_pairs(rows)
    doc["best"] = {
        k: {"actor_lr": a, "critic_lr": c, "final_G": g} for k, (g, a, c) in best.items()
    }
    save_results(out, doc)
    print()
    print(sweep_markdown(doc))


if __name__ == "__main__":
    run_script(main, "lr_sweep", resumable=True)
