"""Parts of a reproduction: each finished piece of work saved once under OUT/parts/NAME.

A figure is computed from parts (one training run per algorithm, a meta-training, an
adaptation study, the oracle of some worlds). A part that is complete on disk and was
made with the same configuration is loaded, not recomputed, so re-running a figure (or
another figure that needs the same part) trains nothing. Training-like parts are run
directories of the one long-command driver (`uavmeta.runner.jobs.run_job`): they
checkpoint, answer Ctrl-C with one line and exit 130, and ``resume=True`` continues an
interrupted one. Other parts are computed in a temporary folder renamed into place when
whole, so an interruption leaves either nothing or the complete part.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from uavmeta._io import temp_prefix, umask_mode, write_json_atomic
from uavmeta.config import read_config_tree

__all__ = ["PartError", "Store"]

PART_FILE = "part.json"


class PartError(ValueError):
    """A part on disk that cannot be used (one-line message naming it and what to do)."""


def _config_doc(cfg) -> dict:
    return {k: v for k, v in cfg.model_dump(mode="json").items() if k != "run"}


@dataclasses.dataclass
class Store:
    """The parts folder of one output directory.

    out: the ``--out`` folder (parts live in ``out/parts``); resume: continue interrupted
    run parts from their checkpoints; resume_command: the command line that resumes (for
    the Ctrl-C message); progress: progress bars on stderr. ``ran`` and ``loaded`` list
    the parts computed and the parts loaded from disk by this process, in order, once each;
    ``used`` every request for a part.
    """

    out: Path
    resume: bool = False
    resume_command: str | None = None
    progress: bool = True
    ran: list[str] = dataclasses.field(default_factory=list)
    loaded: list[str] = dataclasses.field(default_factory=list)
    used: list[str] = dataclasses.field(default_factory=list)  # every request, in order
    # parts a second process computed in this invocation (`reproduce(..., jobs=2)`):
    # loading one counts it as computed
    made_elsewhere: set[str] = dataclasses.field(default_factory=set)

    def path(self, name: str) -> Path:
        """Folder of part `name`."""
        return Path(self.out) / "parts" / name

    def bar(self, iterable, desc: str, total: int | None = None):
        """`iterable` with a progress bar on stderr (none when ``progress`` is off): the
        parts that do not go through the long-command driver show their progress too."""
        from tqdm import tqdm

        return tqdm(iterable, desc=desc, total=total, file=sys.stderr, disable=not self.progress)

    def _loaded(self, name: str) -> None:
        """Record (once per process) that part `name` was loaded from disk."""
        self.used.append(name)
        if name in self.made_elsewhere and name not in self.ran:
            self.ran.append(name)
            self._say(name, "computed by the second process, loaded")
        elif name not in self.loaded and name not in self.ran:
            self.loaded.append(name)
            self._say(name, "done before, loaded")

    def _say(self, name: str, what: str) -> None:
        if self.progress:
            print(f"reproduce: part {name}: {what}", file=sys.stderr, flush=True)

    # ------------------------------------------------------------------ run parts

    def _run_status(self, name: str, cfg, expect: dict) -> str:
        """``missing``, ``complete`` or ``incomplete`` for a run-directory part; PartError
        if it was made with another config or identity."""
        from uavmeta.runner.checkpoints import config_differences, differ_phrase
        from uavmeta.runner.jobs import in_use

        path = self.path(name)
        if not path.exists():
            return "missing"
        try:
            doc = json.loads((path / "run.json").read_text())
            stored = read_config_tree(path / "config.yaml", run_dir=True)
        except (OSError, ValueError) as err:  # ConfigError is a ValueError
            raise PartError(f"{path}: unreadable part ({err}); delete it to recompute") from None
        stored = {k: v for k, v in stored.items() if k != "run"}
        current = _config_doc(cfg)
        diff = config_differences(stored, current)
        diff += [k for k, v in expect.items() if doc.get(k) != v]
        if diff:
            trees = ({**stored, **{k: doc.get(k) for k in expect}}, {**current, **expect})
            raise PartError(
                f"{path}: made with another configuration "
                f"({differ_phrase(diff, trees=trees)}); use another --out or delete the part"
            )
        if doc.get("status") == "complete":
            return "complete"
        if in_use(path):
            raise PartError(f"{path}: being computed by another process right now; wait for it")
        if not self.resume:
            raise PartError(
                f"{path}: interrupted (status {doc.get('status')}); "
                "continue it with --resume, or delete it to start it again"
            )
        return "incomplete"

    def _run_part(self, name: str, cfg, expect: dict, start: Callable[..., dict]) -> Path:
        status = self._run_status(name, cfg, expect)
        path = self.path(name)
        if status == "complete":
            self._loaded(name)
            return path
        self._say(name, "resuming" if status == "incomplete" else "computing")
        path.parent.mkdir(parents=True, exist_ok=True)
        start(
            path,
            resume=status == "incomplete",
            progress=self.progress,
            resume_command=self.resume_command,
        )
        self.ran.append(name)
        self.used.append(name)
        return path

    def compute_seconds(self) -> dict[str, float]:
        """Part name -> the wall time its computation took (from its run.json or
        part.json), for every complete part on disk."""
        out = {}
        root = Path(self.out) / "parts"
        for d in sorted(root.iterdir()) if root.is_dir() else []:
            for fname in ("run.json", PART_FILE):
                try:
                    doc = json.loads((d / fname).read_text())
                except (OSError, ValueError):
                    continue
                if doc.get("status") == "complete" and "wall_s" in doc:
                    out[d.name] = float(doc["wall_s"])
                    break
        return out

    def train(self, name: str, cfg, seeds):
        """A training run of ``cfg.algo.name`` on `seeds` (`uavmeta.runner.runs.train_run`)
        -> the loaded `uavmeta.runner.runs.Run`."""
        from uavmeta.runner.runs import load_run, train_run

        algo = cfg.algo.name
        seeds = [int(s) for s in seeds]

        def start(path, **kw):
            train_run(cfg, algo, seeds, path, info={"part": name}, **kw)

        path = self._run_part(name, cfg, {"kind": "train", "algo": algo, "seeds": seeds}, start)
        return load_run(path)

    def meta_train(self, name: str, cfg, seed: int) -> Path:
        """A meta-training run (`uavmeta.meta.runs.meta_train_run`) -> its folder."""
        from uavmeta.meta.runs import meta_train_run

        def start(path, **kw):
            meta_train_run(cfg, seed, path, info={"part": name}, **kw)

        return self._run_part(name, cfg, {"kind": "meta-train", "seed": int(seed)}, start)

    def pretrain(self, name: str, cfg, seed: int) -> Path:
        """A pre-training run (`uavmeta.meta.runs.pretrain_run`) -> its folder."""
        from uavmeta.meta.runs import pretrain_run

        def start(path, **kw):
            pretrain_run(cfg, seed, path, info={"part": name}, **kw)

        return self._run_part(name, cfg, {"kind": "pretrain", "seed": int(seed)}, start)

    def adapt(self, name: str, cfg, seed: int, *, init: str, **kwargs):
        """An adaptation study (`uavmeta.meta.runs.adapt_run`; keyword arguments are its
        own) -> (run.json, metrics table with one row per task, seed and iteration, the
        oracle of every task as in its ``oracle.json``)."""
        import pandas as pd

        from uavmeta.meta.adapt import adaptation_config
        from uavmeta.meta.runs import adapt_run

        expect = {
            "kind": "adapt",
            "seed": int(seed),
            "init": init,
            "unseen_tasks": int(kwargs.get("n_tasks", 20)),
            "seeds_per_task": int(kwargs.get("n_seeds", 10)),
        }

        def start(path, **kw):
            adapt_run(cfg, seed, path, init=init, info={"part": name}, **kwargs, **kw)

        path = self._run_part(name, adaptation_config(cfg), expect, start)
        doc = json.loads((path / "run.json").read_text())
        oracle = json.loads((path / "oracle.json").read_text())
        return doc, pd.read_parquet(path / "metrics.parquet"), oracle

    # ------------------------------------------------------------------ other parts

    def compute(self, name: str, identity: dict, fn: Callable[[Path], None]) -> Path:
        """A part made by ``fn(folder)``, which writes its files into a fresh temporary
        folder; renamed to OUT/parts/NAME when `fn` returns. `identity` (JSON-able) is
        stored with it: a part on disk with another identity is refused (PartError).
        Returns the part's folder."""
        from uavmeta.runner.checkpoints import differ_phrase

        path = self.path(name)
        ident = json.loads(json.dumps(identity))
        if path.exists():
            try:
                doc = json.loads((path / PART_FILE).read_text())
            except (OSError, ValueError) as err:
                raise PartError(
                    f"{path}: unreadable part ({err}); delete it to recompute"
                ) from None
            if doc.get("identity") != ident:
                diff = sorted(
                    k
                    for k in set(ident) | set(doc.get("identity", {}))
                    if ident.get(k) != doc.get("identity", {}).get(k)
                )
                trees = (doc.get("identity", {}), ident)
                raise PartError(
                    f"{path}: made with another configuration "
                    f"({differ_phrase(diff, trees=trees)}); use another --out or delete the part"
                )
            self._loaded(name)
            return path
        self._say(name, "computing")
        path.parent.mkdir(parents=True, exist_ok=True)
        # left by a process stopped at once
        for stale in path.parent.glob(f"{temp_prefix(name)}*.tmp"):
            shutil.rmtree(stale, ignore_errors=True)
        tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(name), suffix=".tmp", dir=path.parent))
        t0 = time.perf_counter()
        try:
            fn(tmp)
            doc = {"identity": ident, "status": "complete", "wall_s": time.perf_counter() - t0}
            write_json_atomic(doc, tmp / PART_FILE)
            tmp.chmod(umask_mode("dir"))
            os.replace(tmp, path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        self.ran.append(name)
        self.used.append(name)
        return path
