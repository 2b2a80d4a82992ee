"""The quality table: every algorithm against the oracle on the same ten worlds.

Run: ``python benchmarks/quality.py [--episodes 1 16] [--iterations 2000] [--seeds 10]
[--oracle-nodes 2500000] [--oracle-seconds 600] [--only NAME ...]``

Each algorithm of `ALGORITHMS` is trained on the `paper` preset (fixed mode) on seeds
0..S-1 for the given iterations, once per episodes-per-iteration value E (the
heuristics, which do not learn, once). A row gives the mean final G (last 10% of the
iterations) with its 95% interval over seeds, G as a share of the oracle's G on the
same worlds (mean of the per-world ratios, and their range), the seeds that converged
(the rule of docs/learning.md) and the wall time of the training, compilation
included. The oracle (``uavmeta oracle --preset paper --seed S --time-limit T
[--node-limit N]``; with a node limit that binds first, independent of the machine's load) is
cached in ``benchmarks/results/oracle_paper.json``; results go to
``benchmarks/results/quality.json`` (``--resume`` keeps the rows already there).

``--markdown quality`` (the default of ``--markdown``) or ``--markdown episodes`` prints
a table from quality.json without training anything: the quality table, or what the
episodes per iteration E buy (final G, iterations and wall time to convergence).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _learning import RESULTS, g_ci, mean_ci, oracle_table, save_results, train_variant
from _script import run_script

from uavmeta.reproduce.studies import learner_overrides

# Step sizes: each learner's best pair of the same sweep (benchmarks/lr_sweep.py), kept
# in src (`uavmeta.reproduce.studies`) and shared with `uavmeta reproduce`.
ALGORITHMS: dict[str, list[str]] = {
    **{name: learner_overrides(name) for name in ("vdrl", "iac", "qmix", "ippo", "mappo")},
    # The lever of benchmarks/quality_levers.py that, with E = 64, moved VD-RL most on the
    # sweep's worlds, at the two strengths screened there (0.05 after 0.03); IPPO gets the
    # same bonus so that neither wins by it alone.
    **{
        f"{name}, entropy {coef}": [*learner_overrides(name), f"train.entropy_coef={coef}"]
        for coef in ("0.03", "0.05")
        for name in ("vdrl", "ippo")
    },
    "random": ["algo.name=random"],
    "greedy": ["algo.name=greedy"],
}
"""Algorithm -> its overrides of the `paper` preset (a new algorithm is one entry)."""

HEURISTICS = ("random", "greedy", "stay_home")

RESULTS_FILE = RESULTS / "quality.json"
COMMAND = "nice -n 5 python benchmarks/quality.py --resume --oracle-any-version"
"""The command that (re)computes the missing rows of quality.json."""


def _rows(doc: dict, iterations: int) -> list[dict]:
    """The rows of `doc` with `iterations` iterations on all of its seeds, best G first."""
    n = len(doc["seeds"])
    same = [
        r for r in doc["rows"].values() if r["iterations"] == iterations and len(r["final_G"]) == n
    ]
    return sorted(same, key=lambda r: -float(np.mean(r["final_G"])))


def _oracle_from_cache(doc: dict) -> dict:
    """``{"seconds", "proven"}`` of the oracle_paper.json entry whose G is `doc`'s oracle
    G on every seed (for a quality.json written before it recorded them), else ``{}``."""
    cache = RESULTS / "oracle_paper.json"
    found = json.loads(cache.read_text()) if cache.is_file() else {}
    for tag, entries in found.items():
        got = [entries.get(str(s), {}).get("G") for s in doc["seeds"]]
        if got == doc["oracle_G"] and tag.endswith("s"):  # a time limit alone
            seconds = float(tag.rsplit("/", 1)[1].removesuffix("s"))
            return {"seconds": seconds, "proven": [entries[str(s)]["proven"] for s in doc["seeds"]]}
    return {}


def quality_markdown(doc: dict, iterations: int = 2000) -> str:
    """The quality table of `doc` (quality.json) as markdown: one row per algorithm and
    E, best mean final G first, then the oracle's row; the commands under it."""
    best = np.array(doc["oracle_G"])
    n = len(doc["seeds"])
    oracle = doc.get("oracle") or _oracle_from_cache(doc)
    lines = [
        "| algorithm | E | final G [95% CI] | G / oracle, mean (range over worlds) "
        "| converged | minus VD-RL, same E, paired [95% CI] | wall s |",
        "|---|---|---|---|---|---|---|",
    ]
    rows = _rows(doc, iterations)
    vdrl = {r["episodes"]: np.array(r["final_G"]) for r in rows if r["algo"] == "vdrl"}
    for r in rows:
        g = np.array(r["final_G"])
        ratio = g / best
        conv = sum(c is not None for c in r["converged"])
        ref = vdrl.get(r["episodes"])
        vs = "-" if r["algo"] == "vdrl" or ref is None else mean_ci(g - ref)
        lines.append(
            f"| {r['algo']} | {r['episodes']} | {g_ci(g)} | "
            f"{ratio.mean():.1%} ({ratio.min():.0%}-{ratio.max():.0%}) | "
            f"{conv}/{n} | {vs} | {r['wall_s']:.0f} |"
        )
    if oracle.get("nodes"):
        limit = f"{oracle['nodes']:,} plans per world"
    else:
        limit = f"{oracle['seconds']:g} s per world" if "seconds" in oracle else "time-limited"
    proven = f", {sum(oracle['proven'])}/{n} proven optimal" if "proven" in oracle else ""
    lines.append(f"| oracle ({limit}{proven}) | - | {g_ci(best)} | 100% | - | - | - |")
    lines += [
        "",
        f"Seeds {doc['seeds'][0]}-{doc['seeds'][-1]} of the `{doc['preset']}` preset, "
        f"{iterations} iterations; final G = mean G of the last 10% of the iterations; "
        "wall s = training of all seeds in one program, compilation included; "
        "minus VD-RL = per-seed difference of final G from VD-RL's row with the same E.",
        f"Table: `python benchmarks/quality.py --markdown`; rows: `{COMMAND}`.",
    ]
    return "\n".join(lines)


def episodes_markdown(doc: dict, iterations: int = 2000) -> str:
    """What E episodes per iteration buy, as markdown: per learner and E, the final G,
    the median convergence iteration and episodes, and the wall time to convergence.

    The wall time to convergence of a seed is its convergence iteration times the run's
    wall time per iteration (all seeds trained together, compilation spread over the
    iterations, so an upper bound). The median is over all seeds, a seed that did not
    converge counting as the run's iterations (docs/model.md 5.12): over the converged
    ones alone, a learner that converged on 2 seeds of 10 ranked by those 2 (trial 35).
    Where half the seeds or more did not converge the median is at least halfway to
    that count, a lower bound, shown with ">="."""
    n = len(doc["seeds"])
    lines = [
        "| algorithm | E | final G [95% CI] | converged | median iterations to "
        "convergence | median episodes to convergence | wall s per iteration "
        "| median wall s to convergence | wall s, 2000 iterations |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rows = [r for r in _rows(doc, iterations) if r["algo"] not in HEURISTICS]
    for r in sorted(rows, key=lambda r: (list(ALGORITHMS).index(r["algo"]), r["episodes"])):
        conv = [c for c in r["converged"] if c is not None]
        counted = [r["iterations"] if c is None else c for c in r["converged"]]
        per_it = r["wall_s"] / r["iterations"]
        med = float(np.median(counted))
        at = f"{med:.0f} | {med * r['episodes']:.0f} | {per_it:.3f} | {med * per_it:.0f}"
        if 2 * len(conv) <= n:  # the median is a seed that did not converge
            at = " | ".join(f">= {v}" for v in at.split(" | ")[:2]) + f" | {per_it:.3f} | "
            at += f">= {med * per_it:.0f}"
        lines.append(
            f"| {r['algo']} | {r['episodes']} | {g_ci(r['final_G'])} | "
            f"{len(conv)}/{n} | {at} | {r['wall_s']:.0f} |"
        )
    lines += [
        "",
        "Medians over the 10 seeds, a seed that did not converge counting as the 2000 "
        "iterations (>= where that is the median); wall s to convergence = convergence "
        "iteration x (wall s / iterations) of the run, 10 seeds trained together, "
        "compilation included.",
        "Table: `python benchmarks/quality.py --markdown episodes`; rows: "
        f"`{COMMAND} --episodes 1 16 64`.",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, nargs="+", default=[1, 16])
    ap.add_argument("--iterations", type=int, default=2000)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--oracle-seconds", type=float, default=600.0)
    ap.add_argument(
        "--oracle-nodes",
        type=int,
        default=2_500_000,
        help="stop each oracle search after this many nodes, so that the oracle is the same "
        "however loaded the machine (about 45 s per world here; docs/oracle.md)",
    )
    ap.add_argument("--only", nargs="*", default=None, help="algorithms to run (default all)")
    ap.add_argument(
        "--oracle-any-version",
        action="store_true",
        help="use cached oracle results computed by other oracle sources (same world)",
    )
    ap.add_argument("--resume", action="store_true", help="keep the rows already in quality.json")
    ap.add_argument(
        "--markdown",
        nargs="?",
        const="quality",
        choices=["quality", "episodes"],
        help="print that table from quality.json and exit, training nothing",
    )
    args = ap.parse_args()
    if args.markdown:
        doc = json.loads(RESULTS_FILE.read_text())
        table = quality_markdown if args.markdown == "quality" else episodes_markdown
        print(table(doc, args.iterations))
        return
    unknown = [n for n in args.only or [] if n not in ALGORITHMS]
    if unknown:
        ap.error(f"--only {unknown[0]}: unknown algorithm; allowed: {', '.join(ALGORITHMS)}")
    if args.oracle_nodes < 1:
        ap.error(f"--oracle-nodes: must be a positive number of nodes, got {args.oracle_nodes}")
    if not args.oracle_seconds > 0:
        ap.error(f"--oracle-seconds: must be positive, got {args.oracle_seconds}")
    seeds = list(range(args.seeds))
    oracle = oracle_table(
        "paper",
        seeds,
        args.oracle_seconds,
        RESULTS / "oracle_paper.json",
        any_version=args.oracle_any_version,
        node_limit=args.oracle_nodes,
    )
    best = np.array([oracle[s]["G"] for s in seeds])
    out = RESULTS_FILE
    doc = json.loads(out.read_text()) if out.is_file() else {}
    doc.update(
        {
            "preset": "paper",
            "seeds": seeds,
            "oracle_G": best.tolist(),
            "oracle": {
                "seconds": args.oracle_seconds,
                "nodes": args.oracle_nodes,
                "stopped_by": [oracle[s].get("stopped_by") for s in seeds],
                "proven": [bool(oracle[s]["proven"]) for s in seeds],
                "upper_bound": [oracle[s]["upper_bound"] for s in seeds],
            },
        }
    )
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
            print(f"{name} E={e}: G {g_ci(r['final_G'])}, {r['wall_s']:.0f} s", flush=True)
            save_results(out, doc)
    print()
    print(quality_markdown(doc, args.iterations))


if __name__ == "__main__":
    run_script(main, "quality", resumable=True)
