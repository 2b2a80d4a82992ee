"""Reproduce the paper: one function per figure, built from shared, resumable parts,
and a report that sets our numbers beside the paper's claims (docs/reproduce.md).

`reproduce(names, out, budget=...)` computes the figures `names` (keys of `FIGURES`)
into `out`: ``NAME.png``, ``NAME.pdf``, ``NAME.csv`` and ``NAME.json`` per figure, the parts under
``out/parts``, and with ``report=True`` the ablation and ``REPORT.md``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from uavmeta.reproduce.budget import BUDGETS, FULL, QUICK, Budget
from uavmeta.reproduce.names import FIGURE_LABELS, META_FIGURES

if TYPE_CHECKING:
    from uavmeta.reproduce.recipes import Context

__all__ = [
    "BUDGETS",
    "Budget",
    "Context",
    "FIGURES",
    "FIGURE_LABELS",
    "FULL",
    "FigureResult",
    "PartError",
    "QUICK",
    "Store",
    "ablation",
    "reproduce",
    "write_figure",
]

_LAZY = {
    "FIGURES": "uavmeta.reproduce.figures",
    "FigureResult": "uavmeta.reproduce.figures",
    "write_figure": "uavmeta.reproduce.figures",
    "PartError": "uavmeta.reproduce.parts",
    "Store": "uavmeta.reproduce.parts",
    "Context": "uavmeta.reproduce.recipes",
}


def __getattr__(name: str):
    # The figures import JAX; the command line reads only the names (FIGURE_LABELS)
    # before it has checked its arguments, so `--help` and bad input stay fast.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'uavmeta.reproduce' has no attribute {name!r}")


def ablation(ctx: Context) -> dict:
    """The main chain of the ablation (`uavmeta.reproduce.studies.ABLATION_CHAIN`) on the
    main world -> {"rows": row -> {description, final_G interval, final_G per seed},
    "steps": the paired differences of `report.ablation_split`}."""
    from uavmeta.reproduce.figures import _curves, _tail
    from uavmeta.reproduce.recipes import ablation_run
    from uavmeta.reproduce.report import ablation_split
    from uavmeta.reproduce.stats import share_interval
    from uavmeta.reproduce.studies import ABLATION_CHAIN, ABLATION_ROWS, ABLATION_STEPS

    finals = {r: _tail(_curves(ablation_run(ctx, r).metrics, "G")) for r in ABLATION_CHAIN}
    rows = {
        r: {
            "description": ABLATION_ROWS[r][0],
            "final_G": share_interval(finals[r]),
            "final_G_per_seed": [float(x) for x in finals[r]],
        }
        for r in ABLATION_CHAIN
    }
    return {"rows": rows, "steps": ablation_split(finals, ABLATION_STEPS)}


def reproduce(
    names,
    out,
    *,
    budget: Budget = QUICK,
    seeds=None,
    resume: bool = False,
    progress: bool = True,
    report: bool = False,
    command: str = "uavmeta reproduce",
    jobs: int = 1,
) -> dict:
    """Compute the figures `names` into `out` (module docstring).

    seeds: the seeds (default ``range(budget.seeds)``); resume: continue interrupted
    parts; report: also the ablation and REPORT.md (needs every figure); jobs: 2 runs a
    second process (`uavmeta.reproduce.worker`) that computes the parts of the figures
    outside `META_FIGURES` (and the ablation's) while this one computes the
    meta-learning figures; one jitted program keeps one core busy, so on 2 cores this
    about halves the wall time. Larger values act as 2. Returns {"figures": name ->
    summary, "ran": parts computed (by either process), "loaded": parts loaded from an
    earlier invocation, "wall_s"}. Raises `PartError`, before any work, for a folder made
    with another budget or seeds (`uavmeta.reproduce.parts.check_folder`), and for an
    unusable part on disk.
    """
    from uavmeta._io import json_safe, write_json_atomic
    from uavmeta.reproduce.parts import Store, check_folder
    from uavmeta.reproduce.recipes import Context

    t0 = time.perf_counter()
    out = Path(out)
    seeds = tuple(int(s) for s in (range(budget.seeds) if seeds is None else seeds))
    # Before any work: the folder's parts must all be of this budget and these seeds.
    check_folder(out, budget, seeds)
    # From Python a stop raises, and its line names the call to make again (run_job's
    # hint without a command); the command line names its own command.
    from uavmeta._terminal import in_command_line

    hint = command + " --resume" if in_command_line() else None
    store = Store(out, resume=resume, resume_command=hint, progress=progress)
    ctx = Context(store, budget, seeds)
    names = list(names)
    theirs = [n for n in names if n not in META_FIGURES]
    worker = None
    if jobs >= 2 and len(theirs) < len(names) and (theirs or report):
        worker = _Worker(theirs, out, budget, seeds, resume, report, command)
        if progress:
            what = ", ".join(theirs) + (" and the ablation" if report else "")
            print(
                f"reproduce: a second process computes {what} (log: {worker.log})",
                file=sys.stderr,
                flush=True,
            )
    try:
        summaries = _figures(ctx, names, theirs, worker, out, budget, progress)
        if report and worker is not None:
            worker.join(store)
    finally:
        if worker is not None:
            worker.stop()
    doc = {"figures": summaries, "ran": list(store.ran), "loaded": list(store.loaded)}
    if report:
        from uavmeta.reproduce.report import render, write_report

        abl = ablation(ctx)
        abl = json_safe(abl)  # the report reads the ablation as its JSON file holds it
        write_json_atomic(abl, out / "ablation.json")
        wall = time.perf_counter() - t0
        parts_s = sum(store.compute_seconds().values())
        text = render(
            summaries,
            abl,
            command=command,
            budget=budget,
            wall_s=wall,
            parts_s=parts_s,
            processes=1 if worker is None else 2,
        )
        write_report(out / "REPORT.md", text)
        doc["ablation"] = abl
    doc["ran"], doc["loaded"] = list(store.ran), list(store.loaded)
    doc["wall_s"] = time.perf_counter() - t0
    return doc


def _figures(ctx, names, theirs, worker, out, budget, progress: bool) -> dict:
    """Compute and write the figures `names`, the meta-learning ones first when a
    `_Worker` computes the parts of `theirs` meanwhile (waited for before the first of
    them). Returns name -> summary in the order of `names`."""
    import json

    from uavmeta.reproduce.figures import FIGURES, write_figure

    store = ctx.store
    order = [n for n in names if n not in theirs] + theirs if worker is not None else names
    summaries = {}
    for name in order:
        if worker is not None and name in theirs:
            worker.join(store)
        t = time.perf_counter()
        before = len(store.used)
        result = FIGURES[name][1](ctx)
        used = store.used[before:]
        result.summary["wall_s"] = time.perf_counter() - t
        result.summary["budget"] = budget.name
        result.summary["parts"] = sorted(set(used))
        write_figure(out, result)
        summaries[name] = json.loads((out / f"{name}.json").read_text())
        if progress:
            print(f"reproduce: wrote {out / name}.png/.pdf/.csv/.json", file=sys.stderr, flush=True)
    return {n: summaries[n] for n in names}


class _Worker:
    """The second process of ``jobs=2`` (`uavmeta.reproduce.worker`), its output in
    ``out/parts/worker.log``. `join` waits for it (once) and reads the parts it made;
    a worker that failed leaves its parts to this process, which then computes them,
    resuming (as ``--resume`` would, bit for bit) the run parts it started in this
    invocation and left running or interrupted, and refusing the others with the usual
    one-line messages. `stop` ends it if still running."""

    def __init__(self, names, out: Path, budget: Budget, seeds, resume, report, command):
        import dataclasses
        import json
        import os
        import subprocess

        parts = Path(out) / "parts"
        parts.mkdir(parents=True, exist_ok=True)
        self.log = parts / "worker.log"
        self.result = parts / "worker.json"
        self.result.unlink(missing_ok=True)
        # what was there before: a part left unfinished by an earlier invocation still
        # needs --resume, even if the worker dies on it
        self._before = {p.name for p in parts.iterdir()}
        self._parts = parts
        job = {
            "names": list(names),
            "out": str(out),
            "budget": dataclasses.asdict(budget),
            "seeds": list(seeds),
            "resume": bool(resume),
            "ablation": bool(report),
            "command": command,
            "parent": os.getpid(),
        }
        with open(self.log, "w") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "uavmeta.reproduce.worker", json.dumps(job)],
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
            )
        self._joined = False

    def join(self, store) -> None:
        """Wait for the worker and credit its parts to `store` (`Store.made_elsewhere`)."""
        import json

        if self._joined:
            return
        self._joined = True
        code = self.proc.wait()
        if self.result.exists():
            store.made_elsewhere.update(json.loads(self.result.read_text())["ran"])
        if code != 0:
            done, left = self._new_parts()
            store.made_elsewhere.update(done)  # its worker.json, never written, would say so
            store.adopted.update(left)
            resumed = f" (resuming {', '.join(left)} from where it stopped)" if left else ""
            print(
                f"reproduce: the second process stopped with exit code {code} (log: "
                f"{self.log}); its parts are computed here{resumed}",
                file=sys.stderr,
                flush=True,
            )

    def _new_parts(self) -> tuple[list[str], list[str]]:
        """The parts made since the worker started -> (complete ones, run parts left
        unfinished: run.json says running (killed, SIGKILL included) or interrupted
        (stopped by a signal) and no live process holds them). Failed or diverged ones
        are in neither and keep their usual messages."""
        import json

        from uavmeta.reproduce.parts import PART_FILE
        from uavmeta.runner.jobs import in_use

        done, left = [], []
        for d in sorted(self._parts.iterdir()):
            if d.name in self._before or not d.is_dir() or d.name.endswith(".tmp"):
                continue
            for fname in ("run.json", PART_FILE):
                try:
                    status = json.loads((d / fname).read_text()).get("status")
                    break
                except (OSError, ValueError, AttributeError):
                    status = None  # missing or unreadable: the per-part check names it
            if status == "complete":
                done.append(d.name)
            elif status in ("running", "interrupted") and (d / "run.json").is_file():
                if not in_use(d):
                    left.append(d.name)
        return done, left

    def stop(self) -> None:
        import subprocess

        if self.proc.poll() is None:
            self.proc.terminate()  # SIGTERM: it checkpoints its running part and exits
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
