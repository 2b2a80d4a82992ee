"""What an entropy bonus does to meta-learning's adaptation study: one change at a time.

Run: ``python benchmarks/meta_levers.py [--out runs/meta_levers] [--tasks 10]
[--seeds 5]`` (runs what is missing, then prints both tables; ``--markdown`` prints
them from the results file, running nothing).

Each row of `LEVERS` is the `paper` preset's meta-learning (M = 2000 meta-iterations of
J = 8 tasks, seed 0) with overrides in two places:

- ``train``: given to `uavmeta meta-train` and `uavmeta pretrain` (the learned
  initialisations), e.g. an entropy bonus in the inner and outer VD-RL losses;
- ``adapt``: given to `uavmeta adapt` for all three initialisations alike (the
  adaptation's own VD-RL, e.g. the bonus on the unseen tasks).

A row runs (or reuses) `uavmeta meta-train`, `uavmeta pretrain` and three `uavmeta
adapt` studies of the same unseen tasks and seeds (meta-trained, pre-trained, random),
and reads their `run.json`. Runs are shared between rows where the commands are the
same: pre-training ignores the settings of MAML's own step (`PRETRAIN_IGNORES`), and
random initialisation depends only on the adaptation's settings. The paired
comparisons are `uavmeta adapt-compare`'s (`uavmeta.meta.adapt.compare_adaptations`).
Results go to ``benchmarks/results/meta_levers.json`` (``meta_levers_20x10.json`` for
``--tasks 20 --seeds 10``, the full study's size); a run directory already complete under
``--out`` is kept.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

from _learning import RESULTS, load_results, save_results
from _meta import INITS, init_row, initial_entropy, run_missing, study_summaries, targets_row
from _script import run_script

BONUS = "train.entropy_coef"

DEFAULT = "default (the paper's setting)"

LEVERS: dict[str, dict[str, list[str]]] = {
    DEFAULT: {"train": [], "adapt": []},
    "bonus 0.03 in adaptation only": {"train": [], "adapt": [f"{BONUS}=0.03"]},
    "bonus 0.03 in meta- and pre-training only": {
        "train": [f"{BONUS}=0.03"],
        "adapt": [f"{BONUS}=0"],
    },
    "bonus 0.1 in meta- and pre-training only": {
        "train": [f"{BONUS}=0.1"],
        "adapt": [f"{BONUS}=0"],
    },
    "bonus 0.3 in meta- and pre-training only": {
        "train": [f"{BONUS}=0.3"],
        "adapt": [f"{BONUS}=0"],
    },
    "bonus 0.03": {"train": [f"{BONUS}=0.03"], "adapt": []},
    "bonus 0.03, score correction": {
        "train": [f"{BONUS}=0.03", "meta.correction=score"],
        "adapt": [],
    },
    "bonus 0.03, alpha_a 1": {"train": [f"{BONUS}=0.03", "meta.alpha_a=1.0"], "adapt": []},
    "bonus 0.03, alpha_a 1, score correction": {
        "train": [f"{BONUS}=0.03", "meta.alpha_a=1.0", "meta.correction=score"],
        "adapt": [],
    },
    "bonus 0.01, alpha_a 1": {"train": [f"{BONUS}=0.01", "meta.alpha_a=1.0"], "adapt": []},
}
"""Row -> its overrides of the `paper` preset (a new lever is one entry). A ``train``
bonus is also the adaptation's unless ``adapt`` sets another: `uavmeta adapt --init
RUN` trains with RUN's config."""

PRETRAIN_IGNORES = (
    "meta.alpha_a",
    "meta.alpha_c",
    "meta.correction",
    "meta.first_order",
    "meta.beta",
    "meta.outer_optimizer",
)
"""Fields of the MAML step that pre-training never reads: rows that differ only in
them share one pre-training run."""


def results_file(tasks: int, seeds: int) -> Path:
    """Where the rows of a study size go: ``meta_levers.json`` for the 10 x 5 screen,
    ``meta_levers_TxS.json`` for any other size (the full study: 20 x 10)."""
    name = "meta_levers" if (tasks, seeds) == (10, 5) else f"meta_levers_{tasks}x{seeds}"
    return RESULTS / f"{name}.json"


COMMAND = "nice -n 5 python benchmarks/meta_levers.py"


def _slug(overrides: list[str]) -> str:
    """A short, stable directory name for a list of overrides ('base' for none)."""
    if not overrides:
        return "base"
    return hashlib.sha256("\n".join(sorted(overrides)).encode()).hexdigest()[:10]


def _sets(overrides: list[str]) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


def _adapt_bonus(lever: dict[str, list[str]]) -> list[str]:
    """The adaptation's overrides in effect: ``adapt`` if it sets the bonus, else the
    ``train`` bonus (inherited from the initialisation's config)."""
    if any(o.startswith(BONUS + "=") for o in lever["adapt"]):
        eff = lever["adapt"]
    else:
        eff = [o for o in lever["train"] if o.startswith(BONUS + "=")] + lever["adapt"]
    return [o for o in eff if o != f"{BONUS}=0"]  # no bonus is the default


def lever_commands(lever: dict[str, list[str]], out: Path, study: list[str]) -> dict:
    """{'meta'|'pre'|'adapt-<init>': (run directory, argv)} of one row."""
    train = lever["train"]
    pre_train = [o for o in train if not o.startswith(PRETRAIN_IGNORES)]
    meta_dir = out / f"meta-{_slug(train)}"
    base_dir = out / "meta-base"  # random initialisation: any run of the same seed
    pre_dir = out / f"pre-{_slug(pre_train)}"
    eff = _adapt_bonus(lever)
    cmds = {
        "meta": (meta_dir, ["meta-train", "--preset", "paper", *_sets(train)]),
        "pre": (pre_dir, ["pretrain", "--preset", "paper", *_sets(pre_train)]),
        "adapt-meta": (
            out / f"adapt-{meta_dir.name}-{_slug(lever['adapt'])}",
            ["adapt", "--init", str(meta_dir)],
        ),
        "adapt-pre": (
            out / f"adapt-{pre_dir.name}-{_slug(lever['adapt'])}",
            ["adapt", "--init", str(pre_dir)],
        ),
        "adapt-random": (
            out / f"adapt-random-{_slug(eff)}",
            ["adapt", "--init", "random", "--like", str(base_dir), *_sets(eff)],
        ),
    }
    for k in ("adapt-meta", "adapt-pre"):
        cmds[k][1].extend(_sets(lever["adapt"]))
    for k in ("adapt-meta", "adapt-pre", "adapt-random"):
        cmds[k][1].extend(study)
    return cmds


def summarise(cmds: dict, tasks: int, seeds: int) -> dict:
    """The row's three summaries and its paired comparisons, from the adapt runs (which
    must be studies of `tasks` x `seeds`)."""
    from uavmeta.meta.adapt import COMPARED, compare_adaptations

    runs = {i: cmds[f"adapt-{i}"][0] for i in INITS}
    s = study_summaries(runs, tasks, seeds, "meta_levers")
    pairs = {
        f"{a}/{b}": compare_adaptations(s[a], s[b])
        for a, b in (("meta", "random"), ("meta", "pre"), ("pre", "random"))
    }
    out = {i: {k: v for k, v in s[i].items() if k != "per_curve"} for i in INITS}
    for i in INITS:
        out[i]["initial_entropy"] = initial_entropy(runs[i])
    out["pairs"] = {n: {k: p[k] for k in COMPARED} for n, p in pairs.items()}
    out["commands"] = {k: " ".join(["uavmeta", *a, "--out", str(d)]) for k, (d, a) in cmds.items()}
    return out


def levers_markdown(doc: dict) -> str:
    """Two markdown tables: every initialisation of every row, then the paired targets."""
    rows = doc["rows"]
    names = [k for k in LEVERS if k in rows]
    a = [
        "| row | init | entropy at start | convergence iteration (converged) "
        "| iterations to 95% of oracle (reached) | final G [95% CI] | G / oracle |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in names:
        for i in INITS:
            r = rows[name][i]
            a.append(init_row(name if i == "meta" else "", i, r))
    b = [
        "| row | convergence, meta / random (target <= 0.50) | convergence, meta / pre "
        "(target <= 0.64) | final G, meta - random (target: not below 0) "
        "| to 95% of oracle, meta / random |",
        "|---|---|---|---|---|",
    ]
    b += [targets_row(name, rows[name]["pairs"], reach="meta/random") for name in names]
    s = doc["study"]
    size = (
        "" if (s["tasks"], s["seeds"]) == (10, 5) else f" --tasks {s['tasks']} --seeds {s['seeds']}"
    )
    caption = (
        f"\n{s['tasks']} unseen tasks x {s['seeds']} seeds, {s['iterations']} adaptation "
        f"iterations, oracle {s['oracle_seconds']:g} s per task; entropy in nats per "
        "decision; intervals as `uavmeta adapt-compare` made them when the rows ran (until "
        "2026-12-21 over the curves, ratios by a paired bootstrap; since, over the unseen "
        "tasks, ratios by Fieller's interval)."
        f"\nTables: `python benchmarks/meta_levers.py "
        f"--markdown{size}`; rows: `{COMMAND}{size}`.\n"
    )
    return "\n".join(a) + "\n\n" + "\n".join(b) + "\n" + caption


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--out", type=Path, help="run directory (default runs/meta_levers, or runs/meta_levers_TxS)"
    )
    p.add_argument("--tasks", type=int, default=10, help="unseen tasks per study")
    p.add_argument("--seeds", type=int, default=5, help="seeds per unseen task")
    p.add_argument("--oracle-seconds", type=float, default=10.0)
    p.add_argument("--only", nargs="+", metavar="ROW", help="rows to run (default: all)")
    p.add_argument(
        "--markdown", action="store_true", help="print the tables of this study size and stop"
    )
    args = p.parse_args()
    if args.markdown:
        print(levers_markdown(json.loads(results_file(args.tasks, args.seeds).read_text())))
        return
    study = {
        "tasks": args.tasks,
        "seeds": args.seeds,
        "iterations": 2000,
        "oracle_seconds": args.oracle_seconds,
    }
    unknown = sorted(set(args.only or ()) - set(LEVERS))
    if unknown:
        p.error(f"--only: unknown row(s) {unknown}; rows: {list(LEVERS)}")
    if args.out is None:
        args.out = Path("runs") / results_file(args.tasks, args.seeds).stem
    flags = [
        "--unseen-tasks",
        str(args.tasks),
        "--seeds",
        str(args.seeds),
        "--oracle-seconds",
        str(args.oracle_seconds),
        "--oracle-cache",
        str(args.out / "oracle-cache"),
    ]
    path = results_file(args.tasks, args.seeds)
    doc = load_results(path, keep=True, study=study)
    uavmeta = [sys.executable, "-m", "uavmeta"]
    for name in args.only or LEVERS:
        cmds = lever_commands(LEVERS[name], args.out, flags)
        # random initialisation takes the default meta-training run's config (--like)
        base = lever_commands(LEVERS[DEFAULT], args.out, flags)["meta"]
        run_missing({"meta": base}, uavmeta, "meta_levers")
        run_missing(cmds, uavmeta, "meta_levers")
        row = summarise(cmds, args.tasks, args.seeds)
        doc = load_results(path, keep=True, study=study)  # rows another run added
        doc["rows"][name] = row
        save_results(path, doc)
    print(levers_markdown(doc))


if __name__ == "__main__":
    run_script(main, "meta_levers", resumable=True)
