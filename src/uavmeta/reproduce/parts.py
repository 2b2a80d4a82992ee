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
import errno
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from uavmeta._io import read_parquet, temp_prefix, umask_mode, write_json_atomic
from uavmeta.config import read_config_tree

__all__ = ["FOLDER_FILE", "PartError", "Store", "check_folder"]

PART_FILE = "part.json"
FOLDER_FILE = "reproduce.json"
"""OUT/parts/FOLDER_FILE: the budget and seeds the output folder was made with."""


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
    # run parts a second process of this invocation started and left unfinished when it
    # died: resumed here, as with ``resume``, since this invocation began them
    adopted: set[str] = dataclasses.field(default_factory=set)

    def path(self, name: str) -> Path:
        """Folder of part `name`."""
        return Path(self.out) / "parts" / name

    def bar(self, iterable, desc: str, total: int | None = None):
        """`iterable` with a progress bar on stderr (none when ``progress`` is off): the
        parts that do not go through the long-command driver show their progress too."""
        from uavmeta._terminal import progress_bar

        return progress_bar(iterable, desc=desc, total=total, disable=not self.progress)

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
        from uavmeta.runner.jobs import RunError, in_use, run_config_tree

        path = self.path(name)
        if not path.exists():
            return "missing"
        try:
            doc = json.loads((path / "run.json").read_text())
        except (OSError, ValueError) as err:
            raise PartError(f"{path}: unreadable part ({err}); delete it to recompute") from None
        try:
            stored = run_config_tree(path, doc)
        except RunError as err:  # an edited or damaged config.yaml: its message says which
            raise PartError(
                f"part {name} cannot be used: {err}; or delete the part to recompute"
            ) from None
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
        if not self.resume and name not in self.adopted:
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
        self.adopted.discard(name)  # once: a second stop of it needs --resume as usual
        path.parent.mkdir(parents=True, exist_ok=True)
        from uavmeta.runner.jobs import RunError, in_use

        try:
            start(
                path,
                resume=status == "incomplete",
                progress=self.progress,
                resume_command=self.resume_command,
            )
        except RunError:
            if status == "missing" and in_use(path):  # another command began it just now
                raise PartError(
                    f"{path}: being computed by another process right now; wait for it"
                ) from None
            raise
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
        return doc, read_parquet(path / "metrics.parquet"), oracle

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
        from uavmeta.runner.jobs import LOCK_FILE, remove_stale_siblings, run_dir_lock

        path.parent.mkdir(parents=True, exist_ok=True)
        if remove_stale_siblings(path):  # another process makes it now: its lock says so
            raise PartError(f"{path}: being computed by another process right now; wait for it")
        self._say(name, "computing")
        tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(name), suffix=".tmp", dir=path.parent))
        t0 = time.perf_counter()
        try:
            with run_dir_lock(tmp):  # held until the part is in place
                fn(tmp)
                doc = {"identity": ident, "status": "complete", "wall_s": time.perf_counter() - t0}
                write_json_atomic(doc, tmp / PART_FILE)
                tmp.chmod(umask_mode("dir"))
                try:
                    os.rename(tmp, path)
                except OSError as err:
                    if err.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                        raise
                    # another process made the same part meanwhile: use that one
                    shutil.rmtree(tmp, ignore_errors=True)
                    return self.compute(name, identity, fn)
                (path / LOCK_FILE).unlink(missing_ok=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        self.ran.append(name)
        self.used.append(name)
        return path


# ---------------------------------------------------------------------- the folder


def check_folder(out, budget, seeds) -> None:
    """Refuse an output folder made with another budget or seeds, before any work.

    out: the ``--out`` folder; budget: the `uavmeta.reproduce.budget.Budget`; seeds: the
    seeds (ints). The first use of a folder writes ``OUT/parts/FOLDER_FILE`` (budget
    fields and seeds); later uses must match it. Part names carry only the drone count,
    so without this a full-budget run would train its ``*-N5`` parts beside a quick
    folder's ``*-N2`` ones. A folder of an earlier version (parts, no record) is judged
    by its parts' worlds and seeds and its figures' budget names, then gets the record.
    Raises `PartError`: one line naming ``--quick``/budget and ``--seeds`` with both
    values; nothing is written then.
    """
    now = {"budget": dataclasses.asdict(budget), "seeds": [int(s) for s in seeds]}
    now = json.loads(json.dumps(now))  # tuples as JSON stores them
    out = Path(out)
    record = out / "parts" / FOLDER_FILE
    then = None
    if record.exists():
        try:
            then = json.loads(record.read_text())
            diff = _record_differences(then, now)
        except (OSError, ValueError, TypeError, KeyError, AttributeError) as err:
            raise PartError(
                f"{record}: unreadable ({err}); delete it if the folder's parts were made "
                "with this budget and --seeds"
            ) from None
    else:
        diff = _inferred_differences(out, budget, now["seeds"])
    if diff and then is not None and not _holds_parts(out / "parts"):
        diff = []  # recorded, but stopped before any part began: nothing made to keep apart
    if diff:
        raise PartError(
            f"--out {str(out)!r}: made with another configuration ({'; '.join(diff)}); "
            "use another --out, or the budget and --seeds it was made with"
        )
    if then != now:  # no record yet, or one of a run that made no part
        record.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(now, record)


def _holds_parts(root: Path) -> bool:
    """Whether the parts folder `root` holds a part, finished or begun (a folder; the
    temporary ``*.tmp`` of a part being made counts too)."""
    return root.is_dir() and any(p.is_dir() for p in root.iterdir())


def _budget_phrase(name: str) -> str:
    """A budget as the command line chooses it."""
    return {"quick": "--quick", "full": "the full budget"}.get(name, f"budget {name!r}")


def _seeds_phrase(seeds) -> str:
    """Seeds as ``--seeds`` gives them (a count) when they are 0..S-1, else listed."""
    from uavmeta.runner.jobs import seed_phrase

    seeds = [int(s) for s in seeds]
    return str(len(seeds)) if seeds == list(range(len(seeds))) else seed_phrase(seeds)


def _record_differences(then: dict, now: dict) -> list[str]:
    """What differs between two folder records, in the command line's words."""
    out = []
    a, b = then["budget"], now["budget"]
    if a.get("name") != b.get("name"):
        out.append(
            f"budget differs: {_budget_phrase(a.get('name'))} then, {_budget_phrase(b['name'])} now"
        )
    elif a != b:  # the same name, other sizes (a `dataclasses.replace` of a budget)
        from uavmeta.runner.checkpoints import spelled_value

        keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        what = f"{_budget_phrase(b['name'])} differs in {', '.join(keys[:3])}"
        if len(keys) == 1:
            what += f": {spelled_value(a.get(keys[0]))} then, {spelled_value(b.get(keys[0]))} now"
        out.append(what + (" ..." if len(keys) > 3 else ""))
    if then["seeds"] != now["seeds"]:
        out.append(
            f"--seeds differs: {_seeds_phrase(then['seeds'])} then, "
            f"{_seeds_phrase(now['seeds'])} now"
        )
    return out


def _world(tree: dict) -> dict:
    """A config tree's world without its drone count (which the part names carry)."""
    return {k: v for k, v in (tree.get("world") or {}).items() if k != "n_drones"}


def _inferred_differences(out: Path, budget, seeds: list[int]) -> list[str]:
    """`_record_differences` for a folder with no record: from its parts (world, seeds
    or number of unseen tasks) and its figures' ``budget``. Unreadable parts are left
    to the per-part checks, which name them."""
    from uavmeta.config import load_config
    from uavmeta.reproduce.budget import BUDGETS
    from uavmeta.reproduce.names import FIGURE_LABELS
    from uavmeta.runner.checkpoints import config_differences

    worlds, seed_lists, counts, names = [], [], [], set()
    root = out / "parts"
    for d in sorted(root.iterdir()) if root.is_dir() else []:
        if d.name.endswith(".tmp"):  # a part being made, or left by a killed process
            continue
        try:
            if (d / "run.json").is_file():
                doc = json.loads((d / "run.json").read_text())
                worlds.append(_world(read_config_tree(d / "config.yaml", run_dir=True)))
                if doc.get("kind") == "train":
                    seed_lists.append(doc["seeds"])
                elif doc.get("kind") == "adapt":
                    counts.append(int(doc["unseen_tasks"]))
            elif (d / PART_FILE).is_file():
                ident = json.loads((d / PART_FILE).read_text())["identity"]
                worlds.append(_world(ident.get("config") or {}))
                if "seeds" in ident:
                    seed_lists.append(ident["seeds"])
        except (OSError, ValueError, TypeError, KeyError, AttributeError):
            continue
    for name in FIGURE_LABELS:
        try:
            names.add(json.loads((out / f"{name}.json").read_text())["budget"])
        except (OSError, ValueError, TypeError, KeyError):
            continue
    diff = []
    world_now = _world(load_config("paper", budget.overrides()).model_dump(mode="json"))
    other = [w for w in worlds if w and config_differences(w, world_now)]
    then_names = sorted(n for n in names if n != budget.name)
    if other or then_names:
        if not then_names:  # name the budget whose world the parts have, if one does
            for b in BUDGETS.values():
                w = _world(load_config("paper", b.overrides()).model_dump(mode="json"))
                if not config_differences(other[0], w):
                    then_names = [b.name]
        then = _budget_phrase(then_names[0]) if then_names else "another world"
        diff.append(f"budget differs: {then} then, {_budget_phrase(budget.name)} now")
    bad = [s for s in seed_lists if [int(x) for x in s] != seeds]
    if bad:
        diff.append(f"--seeds differs: {_seeds_phrase(bad[0])} then, {_seeds_phrase(seeds)} now")
    elif any(c != len(seeds) for c in counts):  # adaptation parts say only how many
        c = next(c for c in counts if c != len(seeds))
        diff.append(f"--seeds differs: {c} then, {len(seeds)} now")
    return diff
