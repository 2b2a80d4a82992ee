"""One driver for every long command: a run directory, jitted chunks, checkpoints,
resume, Ctrl-C, the non-finite guard and a progress bar that tells the truth.

A command describes its work as a `Job` (pure pieces: how to start, how to advance one
chunk, how to finish) and `run_job` does the rest:

- a new run directory appears atomically with ``config.yaml`` and ``run.json``
  (``status: running``); ``--resume`` checks the stored identity (kind, algorithm,
  seeds, config without its ``run`` section) and continues from ``checkpoint.npz``;
- chunks run in a worker thread (`uavmeta.runner.loop.ChunkRunner`), so SIGINT, SIGTERM
  and SIGHUP are answered, compilation included: the last completed state is saved, one
  line says where and how to resume, and the ``uavmeta`` command exits with 130/143/129
  at once (from Python `Stopped` is raised; a Ctrl-C first lets the step in progress
  end);
- after each chunk the guard looks for non-finite values; a checkpoint is written at
  most every ``checkpoint_seconds`` (and at the end);
- while XLA compiles the progress line says so; the bar's rate and time left count only
  iterations run after compilation;
- ``finish`` writes the final files, then ``run.json`` becomes ``status: complete``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fcntl
import glob
import hashlib
import json
import os
import platform
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np
import yaml

from uavmeta._host import cpu_count, cpu_info
from uavmeta._io import (
    fsync_folder,
    json_bytes,
    lock_file,
    temp_prefix,
    to_json,
    umask_mode,
    write_bytes_atomic,
    write_json_atomic,
)
from uavmeta._terminal import in_command_line, mark_reported, say

__all__ = [
    "Job",
    "NonFiniteError",
    "RunError",
    "check_replaceable",
    "concat_metrics",
    "config_digest",
    "create_run_dir",
    "environment_info",
    "error_line",
    "flat_params",
    "in_use",
    "incomplete_refusal",
    "new_run_doc",
    "new_run_files",
    "open_for_resume",
    "package_versions",
    "read_run_json",
    "release_run_dir",
    "remove_stale_siblings",
    "require_entries",
    "run_config_tree",
    "run_dir_lock",
    "run_job",
    "signal_name",
    "stored_resume_command",
    "unflat_params",
    "with_article",
]

CHECKPOINT_FILE = "checkpoint.npz"
CONFIG_FILE = "config.yaml"
CONFIG_DIGEST = "config_sha256"
"""The run.json entry holding the `config_digest` of the run's config.yaml as written."""


class RunError(ValueError):
    """A run directory that cannot be created, resumed or loaded (one-line message)."""


class NonFiniteError(RuntimeError):
    """A run produced a NaN or inf; the message names the iteration, seed and quantity."""


@dataclasses.dataclass(frozen=True)
class Job:
    """A long command as data (see the module docstring).

    - ``identity``: JSON-able dict that a checkpoint must match to be resumed (include
      ``kind``; ``config`` is compared field by field and named in the refusal);
    - ``total``: iterations in all; ``chunk``: iterations per jitted chunk;
    - ``init() -> state``: the state at iteration 0 (a pytree of arrays);
    - ``advance(state, end) -> (state, metrics)``: one chunk of ``chunk`` iterations,
      where iterations from ``end`` on (an int32 [] passed as data) leave the state
      unchanged (metrics leaves have the chunk axis at ``metrics_axis``, junk from
      ``end`` on) — jitted, it is lowered and compiled once. ``end`` is the chunk's end:
      ``total`` for the last one, and less than ``start + chunk`` for the first chunk of
      a run resumed with another chunk length;
    - ``iteration(state) -> int``: iterations completed;
    - ``check(metrics, i0) -> str | None``: a message when a chunk starting at
      iteration `i0` went non-finite (None: fine);
    - ``finish(state, metrics) -> dict``: write the final files, return entries for
      run.json;
    - ``on_chunk(metrics, i0)``: called after each good chunk (e.g. TensorBoard);
    - ``inputs(i0) -> pytree``: data the chunk starting at iteration `i0` needs, made
      outside the compiled program and passed as ``advance(state, end, inputs(i0))``
      (None: ``advance(state, end)``). Meta-learning feeds its tasks this way.
    """

    identity: dict
    total: int
    chunk: int
    init: Callable[[], Any]
    advance: Callable[..., tuple[Any, dict]]
    iteration: Callable[[Any], int]
    finish: Callable[[Any, dict], dict]
    desc: str = "run"
    unit: str = "it"
    checkpoint_seconds: float = 30.0
    metrics_axis: int = 1
    check: Callable[[dict, int], str | None] | None = None
    on_chunk: Callable[[dict, int], None] | None = None
    inputs: Callable[[int], Any] | None = None


def package_versions() -> dict[str, str | None]:
    """Installed versions of uavmeta and the packages its numbers depend on (None for
    one that is not installed)."""
    from importlib import metadata

    versions = {}
    for dist in ("uavmeta", "jax", "jaxlib", "numpy", "optax", "pydantic", "scipy", "pandas"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    return versions


def environment_info() -> dict:
    """Package versions and the platform, recorded in every run.json and checkpoint."""
    return {
        "versions": package_versions(),
        "platform": {
            "python": platform.python_version(),
            "system": platform.platform(),
            "machine": platform.machine(),
            "cpus": cpu_count(),
            "cpu": cpu_info(),
            "jax_devices": [str(d) for d in jax.devices()],
        },
    }


RUN_MARKERS = ("run.json", "cell.json")
"""Files of which one is in every directory `create_run_dir` writes (a run; a sweep cell)."""


def check_replaceable(out, force: bool) -> None:
    """`RunError` when `create_run_dir(out, ..., force)` would have to delete a directory
    that is not its to delete (`replace_refusal`); call it before work that should not
    start for nothing. Nothing to say when `out` does not exist or `force` is off (then
    `create_run_dir` refuses an existing `out` by itself)."""
    out = Path(out)
    if out.is_dir() and force and (why := replace_refusal(out)):
        raise RunError(f"--out: {str(out)!r} {why}")


def replace_refusal(out: Path) -> str | None:
    """Why the existing directory `out` must not be deleted to make room for a new run,
    or None: `--force` replaces an empty directory or one this package wrote (it holds a
    `RUN_MARKERS` file), never the working directory or a folder above it."""
    try:
        here = Path.cwd().resolve()
    except OSError:  # the working directory was deleted: nothing of it to protect
        here = None
    target = out.resolve()
    if here is not None and (target == here or target in here.parents):
        return "is the working directory or a folder above it; name a new folder"
    if in_use(out):
        return (
            "is in use by another uavmeta process; --force replaces a run only once it has stopped"
        )
    names = {p.name for p in out.iterdir()} - {LOCK_FILE}  # the package's own marker
    if names and not names.intersection(RUN_MARKERS):
        return (
            "holds files but no run.json, so it is not a run directory, and --force "
            "replaces only a run directory; name a new folder"
        )
    return None


LOCK_FILE = ".lock"
# Run directories whose lock this process holds: (st_dev, st_ino) of the lock file -> fd.
# By inode, so that the lock taken in a new run's temporary directory is still known as
# ours once that directory has been renamed into place.
_HELD_LOCKS: dict[tuple[int, int], int] = {}


def _lock_key(fd: int) -> tuple[int, int]:
    st = os.fstat(fd)
    return st.st_dev, st.st_ino


def in_use(out) -> bool:
    """True when another process runs the directory `out` right now: it holds the lock
    of `run_dir_lock`."""
    try:
        fd = os.open(Path(out) / LOCK_FILE, os.O_RDONLY)
    except OSError:
        return False  # no lock file: an older run, or nobody ever ran here
    try:
        if _lock_key(fd) in _HELD_LOCKS:
            return False
        try:
            locked = lock_file(fd, _lock_note_folder(Path(out)), wait=False)
        except BlockingIOError:
            return True
        if locked:
            fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def _lock_note_folder(out: Path) -> Path:
    """The folder a no-locks note names for run directory `out`: the folder that holds
    it, so that a run being made under a temporary name (``.NAME.*.tmp``) is not named."""
    return out.absolute().parent


def _take_lock(out: Path) -> tuple[int, int]:
    """Lock run directory `out` for this process (re-entrant); RunError when another
    process holds it. Returns the lock's key in `_HELD_LOCKS`."""
    return _take_lock_anew(out)[0]


def _take_lock_anew(out: Path) -> tuple[tuple[int, int], bool]:
    """`_take_lock`, and whether this call took the lock (False: it was held already)."""
    fd = os.open(out / LOCK_FILE, os.O_RDWR | os.O_CREAT, umask_mode("file"))
    key = _lock_key(fd)
    if key in _HELD_LOCKS:
        os.close(fd)
        return key, False
    try:
        lock_file(fd, _lock_note_folder(out), wait=False)  # unlocked where the disk has none
    except BlockingIOError:
        os.close(fd)
        raise RunError(
            f"--out: {str(out)!r} is in use by another uavmeta process; wait for it to end "
            "or name another folder"
        ) from None
    _HELD_LOCKS[key] = fd
    return key, True


@contextlib.contextmanager
def run_dir_lock(out):
    """Hold the run directory `out` while the block runs: an exclusive ``flock`` on its
    ``.lock`` file, which the kernel drops when the process ends, SIGKILL included.
    A second process that would resume, replace (``--force``) or write into `out`
    meanwhile is refused (RunError) instead of mixing its files with this one's."""
    key = _take_lock(Path(out))
    try:
        yield
    finally:
        _release(key)


def _release(key: tuple[int, int]) -> None:
    fd = _HELD_LOCKS.pop(key, None)
    if fd is not None:
        os.close(fd)  # closing the last descriptor releases the lock


def release_run_dir(out) -> None:
    """Let go of the lock this process holds on run directory `out` (`create_run_dir`
    takes it, so that no other process can step in before the run starts); for a
    directory written whole, with no `run_job` to follow."""
    try:
        fd = os.open(Path(out) / LOCK_FILE, os.O_RDONLY)
    except OSError:
        return
    try:
        key = _lock_key(fd)
    finally:
        os.close(fd)
    _release(key)


def create_run_dir(out, files: dict[str, bytes], force: bool = False) -> None:
    """Create the directory `out` holding `files` atomically: a temporary sibling renamed
    into place. An existing `out` is replaced only when `force`, and only a run directory
    (`replace_refusal`); `RunError` otherwise, before anything is written, and also when
    another process takes or creates `out` meanwhile. Modes follow the user's umask."""
    out = Path(out)
    if out.is_symlink() and out.is_dir():  # a link to where runs are kept: replace there
        out = out.resolve()
    check_replaceable(out, force)
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_siblings(out)
    tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(out.name), suffix=".tmp", dir=out.parent))
    lock = None
    try:
        for name, data in files.items():
            write_bytes_atomic(data, tmp / name)  # fsynced, with the umask's mode
        tmp.chmod(umask_mode("dir"))
        lock = _take_lock(tmp)  # held from the first moment the run directory exists
        exists = out.exists() or out.is_symlink()
        if exists and not force:
            raise RunError(f"--out: {str(out)!r} exists; pass --force to replace it")
        if out.is_dir() and not out.is_symlink():
            _replace_run_dir(out, tmp)
        else:
            if exists:  # a file, or a link to no directory
                out.unlink()
            _rename_into_place(tmp, out)
    except BaseException:
        if lock is not None:
            _release(lock)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    fsync_folder(out.parent)  # the run directory's rename survives a power cut


def _replace_run_dir(out: Path, new: Path) -> None:
    """Put directory `new` where the run directory `out` is, holding `out`'s lock all the
    while: a second process replacing or resuming `out` at the same moment is refused
    as "in use" (RunError), and none sees a half-deleted run. The old tree is moved
    aside (one rename) before it is deleted, so `out` is missing only between two
    renames."""
    try:
        old_lock, taken = _take_lock_anew(out)
    except FileNotFoundError:  # another process moved it away between our looks
        raise _taken_meanwhile(out) from None
    try:
        if why := replace_refusal(out):  # again, now that nobody else can start in it
            raise RunError(f"--out: {str(out)!r} {why}")
        trash = Path(
            tempfile.mkdtemp(prefix=temp_prefix(out.name), suffix=".old.tmp", dir=out.parent)
        )
        os.rename(out, trash)  # onto the empty folder mkdtemp made: atomic on POSIX
        try:
            _rename_into_place(new, out)
        except BaseException:
            try:  # the old run back ...
                os.rename(trash, out)
            except OSError as err:  # ... unless another process's run is there now
                if err.errno not in _TAKEN_ERRNOS:
                    raise RunError(
                        f"--out: the run that {str(out)!r} held could not be put back "
                        f"after a failure ({err}); it is in {str(trash)!r}"
                    ) from None
                shutil.rmtree(trash, ignore_errors=True)
            raise
    except BaseException:
        if taken:
            _release(old_lock)
        raise
    _release(old_lock)  # the old directory is gone, whoever held its lock here
    shutil.rmtree(trash, ignore_errors=True)  # the new run is in place whatever is left


STALE_AFTER_S = 10.0
"""A temporary folder (``.NAME.*.tmp``) that no process holds is deleted as left by a
stopped process once it is this old: a younger one may belong to a process that has
just made it and is about to lock it."""


def remove_stale_siblings(out) -> list[Path]:
    """Delete the temporary folders beside `out` (``.NAME.*.tmp``: a run directory or a
    part being made, or an old one being deleted) that a stopped process left: held by
    no process and older than `STALE_AFTER_S`. Returns those that a live process holds."""
    out = Path(out)
    held = []
    # a name such as exp[1] is no pattern: escaped, it finds its own leftovers
    for other in out.parent.glob(f"{glob.escape(temp_prefix(out.name))}*.tmp"):
        if not other.is_dir() or other.is_symlink():
            continue
        if in_use(other):
            held.append(other)
            continue
        try:
            age = time.time() - other.stat().st_mtime
        except OSError:  # gone meanwhile: its process put it in place, or removed it
            continue
        if age > STALE_AFTER_S:
            shutil.rmtree(other, ignore_errors=True)
    return held


def _rename_into_place(tmp: Path, out: Path) -> None:
    """Rename directory `tmp` to the missing `out`; RunError when another process has
    created `out` meanwhile (the rename would replace its files)."""
    try:
        os.rename(tmp, out)
    except OSError as err:
        if err.errno in _TAKEN_ERRNOS:
            raise _taken_meanwhile(out) from None
        raise


_TAKEN_ERRNOS = (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR, errno.EISDIR)
"""What renaming a folder onto a path raises when another process has put one there."""


def _taken_meanwhile(out: Path) -> RunError:
    return RunError(
        f"--out: {str(out)!r} was created or replaced by another uavmeta process just now; "
        "name another folder, or wait for that run to end"
    )


def with_article(kind: str) -> str:
    """``a train``, ``an adapt``: a run kind with its English article, for messages."""
    return ("an " if kind[:1].lower() in "aeiou" else "a ") + kind


def read_run_json(path) -> dict:
    """run.json of a run directory; `RunError` naming the problem."""
    path = Path(path)
    try:
        doc = json.loads((path / "run.json").read_text())
    except FileNotFoundError:
        raise RunError(f"{str(path)!r} is not a run directory (no run.json)") from None
    except (OSError, ValueError) as err:
        raise RunError(f"{str(path / 'run.json')!r}: unreadable ({err})") from None
    if not isinstance(doc, dict) or "status" not in doc:
        raise RunError(f"{str(path / 'run.json')!r}: not a uavmeta run.json")
    _check_run_doc(doc, path / "run.json")
    return doc


RUN_STATUSES = ("running", "interrupted", "diverged", "failed", "complete")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _is_relative_file(v) -> bool:
    if not isinstance(v, str) or v == "":
        return False
    p = Path(v)
    return not p.is_absolute() and ".." not in p.parts


# The entries of run.json that the package reads back: what each must be. A run.json
# edited by hand (or damaged) is refused naming the entry, not met by a TypeError deep
# in a reader.
_RUN_JSON_ENTRIES = {
    "kind": (lambda v: isinstance(v, str), "a string"),
    "status": (lambda v: v in RUN_STATUSES, "one of " + ", ".join(RUN_STATUSES)),
    "algo": (lambda v: isinstance(v, str) and v != "", "a learner's name"),
    "seeds": (
        lambda v: isinstance(v, list) and len(v) > 0 and all(_is_int(s) for s in v),
        "a non-empty list of integers",
    ),
    "seed": (_is_int, "an integer"),
    CONFIG_DIGEST: (
        lambda v: isinstance(v, str) and len(v) == 64 and all(c in "0123456789abcdef" for c in v),
        "a sha256 digest (64 hexadecimal digits)",
    ),
    "iteration": (lambda v: _is_int(v) and v >= 0, "an integer of at least 0"),
    "iterations": (lambda v: _is_int(v) and v >= 0, "an integer of at least 0"),
    "metrics": (_is_relative_file, "a file name inside the run directory"),
    "command": (lambda v: isinstance(v, str), "a string"),
    "preset": (lambda v: isinstance(v, str), "a string"),
    "overrides": (
        lambda v: isinstance(v, list) and all(isinstance(s, str) for s in v),
        "a list of strings",
    ),
    "summary": (lambda v: isinstance(v, dict), "a mapping"),
    "decentralised": (lambda v: isinstance(v, bool), "true or false"),
    "wall_s": (_is_number, "a number"),
    "wall_s_before_resume": (_is_number, "a number"),
}


def _check_run_doc(doc: dict, file: Path) -> None:
    """RunError naming the first entry of run.json `doc` of the wrong type
    (`_RUN_JSON_ENTRIES`). A missing ``kind`` is a train run's (`save_run` wrote none
    before 2026-12-21)."""
    for key, (ok, what) in _RUN_JSON_ENTRIES.items():
        if key in doc and not ok(doc[key]):
            raise RunError(f"{str(file)!r}: {key!r} must be {what}, got {doc[key]!r}")


def require_entries(doc: dict, path, keys) -> None:
    """RunError naming the first of `keys` that run.json `doc` of run directory `path`
    lacks (its readers call it for the entries they index)."""
    for key in keys:
        if key not in doc:
            raise RunError(f"{str(Path(path) / 'run.json')!r}: the entry {key!r} is missing")


def flat_params(params) -> dict[str, np.ndarray]:
    """Parameter leaves named by their tree path (the ``params.npz`` convention)."""
    leaves = jax.tree_util.tree_flatten_with_path(params)[0]
    return {jax.tree_util.keystr(path): np.asarray(x) for path, x in leaves}


def unflat_params(stored: dict, template, where: str, source: str = "this config needs"):
    """The tree of `template` (e.g. ``jax.eval_shape`` output) filled from `stored`
    (`flat_params` names); RunError naming the first missing, misshapen or non-finite
    leaf, where it was read (`where`) and what asks for its shape (`source`, a subject
    and verb)."""
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    values = []
    for p, leaf in leaves:
        name = jax.tree_util.keystr(p)
        if name not in stored:
            raise RunError(f"{where}: leaf {name} missing; {source} it")
        if tuple(stored[name].shape) != tuple(leaf.shape):
            raise RunError(
                f"{where}: leaf {name} has shape {list(stored[name].shape)}, but "
                f"{source} {list(leaf.shape)}"
            )
        value = np.asarray(stored[name], dtype=leaf.dtype)
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            # saved parameters are finite (the guard stops a run first): this is damage
            raise RunError(f"{where}: leaf {name} holds NaN or inf")
        values.append(value)
    return jax.tree_util.tree_unflatten(treedef, values)


DIVERGED_ADVICE = "run it again with smaller step sizes and --force"
"""What to do with a diverged run: its resume would diverge again, bit for bit."""


def incomplete_refusal(doc: dict, path) -> str:
    """Why the run directory `path` (run.json `doc`, not complete) cannot be read as a
    finished run, and what to do, for a message: a diverged run is trained again (its
    resume would diverge again, bit for bit), a run another process holds is waited for,
    any other one is resumed with `stored_resume_command`."""
    status = doc.get("status")
    if status == "diverged":
        return (
            f"{str(path)!r} diverged: a non-finite value after iteration "
            f"{doc.get('iteration', '?')}, its last good checkpoint (docs/runs.md); "
            + DIVERGED_ADVICE
        )
    if in_use(path):
        return (
            f"{str(path)!r} is not complete: another uavmeta process is running it now; wait for it"
        )
    return (
        f"{str(path)!r} is not complete (status {status}); resume it with: "
        + stored_resume_command(doc, path)
    )


def stored_resume_command(doc: dict, path, flag: str = "--resume") -> str:
    """The command that resumes the run directory `path`, from its run.json `doc`.

    `doc["command"]` is the command line that created the run; its ``--out`` names the
    directory the run had then, so ``--out`` is set to `path`, where the run is now (it
    may have been moved or copied), and `flag` added (``--force``: the command that runs
    it again from the start, for a run that keeps no checkpoint). Without a stored
    command: ``uavmeta KIND ... --out PATH --resume``.
    """
    import shlex

    command = doc.get("command")
    try:
        argv = shlex.split(command) if command else []
    except ValueError:  # an unbalanced quote in a hand-edited run.json
        argv = []
    path = Path(path).resolve()  # the command works from any folder
    if not argv:
        return f"uavmeta {doc.get('kind', 'train')} ... --out {shlex.quote(str(path))} {flag}"
    out = []
    it = iter(argv)
    for arg in it:
        if arg == "--out" or arg.startswith("--out="):
            if arg == "--out":
                next(it, None)  # the old directory
            out += ["--out", str(path)]
        else:
            out.append(arg)
    if "--out" not in out:
        out += ["--out", str(path)]
    return shlex.join(out) + f" {flag}"


def open_for_resume(out, identity: dict) -> dict:
    """Check that `out` is an unfinished run of `identity`: every entry of it that
    run.json holds (kind, algorithm, seeds, ...) and the config without its ``run``
    section; return its run.json. `RunError` naming what differs, with both values."""
    from uavmeta.runner.checkpoints import config_differences, differ_phrase, spelled_value

    out = Path(out)
    doc = read_run_json(out)
    if doc.get("status") == "complete":
        raise RunError(f"--resume: {str(out)!r} is already complete")
    for key, value in identity.items():
        # every identity entry run.json holds, compared as JSON stores it (tuples as lists)
        if key == "config" or key not in doc or doc[key] == json.loads(to_json(value)):
            continue
        if key == "algo_source_sha256":  # two digests alone say neither which nor why
            file = str(identity.get("algo", "")).rpartition(":")[0]
            raise RunError(
                f"--resume: {str(out)!r}: the learner's source file {file!r} has changed "
                f"since the run started (sha256 {doc[key][:12]}... then, "
                f"{value[:12]}... now), so the run cannot resume and end as an "
                "uninterrupted run would; restore the file, or start the run again with "
                "--force"
            )
        then, now = spelled_value(doc[key]), spelled_value(value)
        if key == "seeds":  # a thousand seeds would make a line of 10,000 characters
            a, b = list(doc[key]), list(value)
            then, now = seed_phrase(a), seed_phrase(b)
            if then == now:  # lists that differ inside what the phrase leaves out
                i = next(i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y)
                now += f" (position {i}: seed {a[i]} then, {b[i]} now)"
        raise RunError(f"--resume: {str(out)!r} has {key} {then}, this command {now}")
    try:
        stored = run_config_tree(out, doc)
    except RunError as err:
        raise RunError(f"--resume: {err}") from None
    stored = {k: v for k, v in stored.items() if k != "run"}
    current = identity.get("config", {})
    diff = config_differences(stored, current)
    if diff:
        raise RunError(
            f"--resume: {str(out)!r} was run with another config "
            f"({differ_phrase(diff, trees=(stored, current))})"
        )
    return _with_versions_of_this_resume(doc, out)


def _with_versions_of_this_resume(doc: dict, out: Path) -> dict:
    """run.json `doc` of a run about to resume, with ``resumed_with`` listing this
    process's package versions when they differ from the ones it started with (a note
    on stderr says which): bit-for-bit resume holds with the same software only."""
    versions = package_versions()  # not the platform: jax.devices() and /proc need not run
    started = doc.get("versions")
    if not isinstance(started, dict) or started == versions:
        return doc
    changed = ", ".join(
        f"{k} {started.get(k)} then, {v} now" for k, v in versions.items() if started.get(k) != v
    )
    print(
        f"note: --resume: {str(out)!r} was started with other packages ({changed}); it may not "
        "end bit for bit as an uninterrupted run would; run.json records them under "
        "resumed_with",
        file=sys.stderr,
    )
    return {**doc, "resumed_with": [*doc.get("resumed_with", []), {"versions": versions}]}


def seed_phrase(seeds) -> str:
    """Seeds as a message says them: ``[0, 3, 7]``, ``0..999 (1000 seeds)`` for a run of
    consecutive seeds, ``[0, 1, 5, ..., 990] (200 seeds)`` for a long list."""
    seeds = [int(s) for s in seeds]
    n = len(seeds)
    if n > 1 and seeds == list(range(seeds[0], seeds[0] + n)):
        return f"{seeds[0]}..{seeds[-1]} ({n} seeds)"
    if n > 8:
        return "[" + ", ".join(map(str, seeds[:3])) + f", ..., {seeds[-1]}] ({n} seeds)"
    return repr(seeds)


def signal_name(signum: int) -> str:
    """``SIGINT`` for 2 and so on."""
    import signal

    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def concat_metrics(chunks: list[dict], axis: int = 1) -> dict:
    """Join per-chunk metric dicts along the iteration axis."""
    if not chunks:
        return {}
    return {k: np.concatenate([c[k] for c in chunks], axis=axis) for k in chunks[0]}


def _status_line(progress: bool, desc: str):
    """A callback showing ``desc: compiling N s`` on stderr while XLA compiles (redrawn
    on a terminal, one line every 10 s in a log); called with None to end the line."""
    if not progress:
        return None
    state = {"shown": False, "last": -1e9}
    tty = sys.stderr.isatty()

    def status(seconds):
        if seconds is None:
            if state["shown"] and tty:
                say("")
            return
        if not tty and seconds - state["last"] < 10.0:
            return
        state["shown"], state["last"] = True, seconds
        say(f"{desc}: compiling ... {seconds:.0f} s", end="\r" if tty else "\n")

    return status


CHECKPOINT_COST = 20.0
"""A run checkpoints every ``run.checkpoint_seconds``; once a checkpoint takes more than
`CHECKPOINT_SLOW_S` to write (it holds the metrics so far, which grow with the run),
every this many times that write time where that is longer: then at most about 5% of a
run goes to checkpoints."""

CHECKPOINT_SLOW_S = 0.5
"""Seconds of a checkpoint's write below which the cadence stays as configured."""


def run_job(
    job: Job,
    out,
    doc: dict,
    *,
    resume: bool,
    progress: bool = True,
    resume_command: str | None = None,
    load_state: Callable[[Path, dict], tuple[Any, dict]] | None = None,
) -> dict:
    """Run `job` in the run directory `out`, which the caller has created (new run) or
    checked (resume). `doc` is run.json's content so far. `load_state(path, identity)`
    loads a checkpoint as ``(state, metrics)`` (default: `load_checkpoint` against
    ``jax.eval_shape(job.init)``). Returns the final run.json document.
    """
    from uavmeta.runner.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
    from uavmeta.runner.loop import ChunkRunner, chunk_bounds

    out = Path(out)
    ckpt_path = out / CHECKPOINT_FILE
    chunks_done: list[dict] = []
    host: dict[str, Any] = {"state": None}
    start = 0
    stopped_at = int(doc.get("iteration") or 0) if resume else 0
    if stopped_at > 0 and not ckpt_path.is_file():
        raise RunError(
            f"--resume: {str(out)!r} stopped at iteration {stopped_at}/{job.total}, but its "
            f"{CHECKPOINT_FILE} is missing; to start it again from iteration 0, delete the "
            "directory or pass --force instead of --resume"
        )
    if resume and ckpt_path.is_file():
        try:
            if load_state is not None:
                state, metrics_np = load_state(ckpt_path, job.identity)
            else:
                template = jax.eval_shape(job.init)
                _, state, metrics_np = load_checkpoint(ckpt_path, job.identity, template)
        except CheckpointError as err:
            raise RunError(str(err)) from None
        host["state"], start = state, job.iteration(state)
        if start > 0 and metrics_np:
            chunks_done.append(metrics_np)
    saved = {"iteration": start if host["state"] is not None else -1}
    if resume_command is not None:
        hint = resume_command
    elif in_command_line():
        hint = f"uavmeta ... --out {out} --resume"
    else:  # called from Python: a stop raises there, and the same call resumes
        hint = "the same call with resume=True"
    bar = None
    run_json_lock = threading.Lock()

    def checkpoint(iteration: int) -> None:
        if host["state"] is None or saved["iteration"] == iteration:
            return
        header = {
            **job.identity,
            "iteration": iteration,
            "total": job.total,
            **environment_info(),
        }
        metrics = concat_metrics(chunks_done, job.metrics_axis)
        save_checkpoint(ckpt_path, header, host["state"], metrics)
        saved["iteration"] = iteration
        # run.json follows the checkpoint, so that after a SIGKILL it names the iteration
        # --resume starts from, and the time spent up to it; not once a stop has begun
        # (on_stop runs in the main thread, maybe while the worker is here, and its
        # "interrupted" must be the last word)
        with run_json_lock:
            if not host.get("stopping"):
                write_json_atomic(_running_doc(doc, iteration, t_start), out / "run.json")

    def on_stop(signum: int) -> None:
        with run_json_lock:
            host["stopping"] = True
        it = job.iteration(host["state"]) if host["state"] is not None else 0
        checkpoint(it)
        with run_json_lock:
            write_json_atomic(
                {**_running_doc(doc, it, t_start), "status": "interrupted"}, out / "run.json"
            )
        if bar is not None:
            bar.close()
        # `finish` may draw a bar of its own (adapt's oracle searches): end its line first
        after_bar = "\n" if progress and host.get("finishing") else ""
        # a stop before the first chunk saved iteration 0, unless it came before the
        # initial state existed; --resume takes either ("nothing to keep" read as a
        # contradiction of the resume hint beside it; trial 28)
        where = (
            f"checkpoint at iteration {it}/{job.total}"
            if saved["iteration"] >= 0
            else "before its first iteration"
        )
        say(f"{after_bar}{signal_name(signum)}: stopped, {where} in {out}; resume with: {hint}")

    def chunk_args(runner, i0: int, i1: int) -> tuple:
        # The chunk's end is data: a chunk that starts off the grid of multiples of
        # `chunk` (a resume with another chunk length) stops where it should.
        inputs = () if job.inputs is None else (runner.call(job.inputs, i0),)
        return (np.int32(i1), *inputs)

    t_start = time.perf_counter()
    with (
        run_dir_lock(out),
        _failure_marked(
            lambda: _running_doc(doc, max(saved["iteration"], 0), t_start), out, saved, hint
        ),
        ChunkRunner(on_stop) as runner,
    ):
        _remove_temporaries(out)
        if resume:  # no longer interrupted or failed while it runs again
            doc = {k: v for k, v in doc.items() if k != "error"}
            write_json_atomic(_running_doc(doc, start, None), out / "run.json")
        status = _status_line(progress, job.desc)
        if host["state"] is None:
            # One compiled program, not one per eager op: a run's setup would otherwise
            # compile dozens of tiny programs (seconds on a small world).
            host["state"] = _kept(runner.call(_ready(jax.jit(job.init)), status=status))
        bounds = chunk_bounds(start, job.total, job.chunk)
        if bounds:
            advance = jax.jit(job.advance)
            first = chunk_args(runner, *bounds[0])
            compiled = runner.call(
                lambda: advance.lower(host["state"], *first).compile(), status=status
            )
        if status is not None:
            status(None)
        if progress:
            from uavmeta._terminal import progress_bar

            bar = progress_bar(total=job.total, initial=start, desc=job.desc, unit=job.unit)
        last_ckpt = time.monotonic()
        interval = job.checkpoint_seconds
        for i0, i1 in bounds:
            args = chunk_args(runner, i0, i1)
            new_state, metrics = runner.call(_ready(compiled), host["state"], *args)
            metrics = jax.tree.map(np.asarray, metrics)
            n = i1 - i0
            metrics = {
                k: np.take(v, np.arange(n), axis=job.metrics_axis) for k, v in metrics.items()
            }
            problem = job.check(metrics, i0) if job.check is not None else None
            if problem is not None:
                checkpoint(i0)
                if bar is not None:
                    bar.close()
                kept = (
                    f"last good checkpoint: {ckpt_path} (iteration {i0})"
                    if saved["iteration"] == i0 and i0 > 0
                    else "no iteration completed cleanly (the checkpoint holds the initial state)"
                )
                diverged = {**_running_doc(doc, i0, t_start), "status": "diverged"}
                write_json_atomic(diverged, out / "run.json")
                raise NonFiniteError(f"{job.identity.get('kind', 'run')}: {problem}; {kept}")
            host["state"] = _kept(new_state)
            chunks_done.append(metrics)
            if job.on_chunk is not None:
                job.on_chunk(metrics, i0)
            if bar is not None:
                bar.update(n)
            if time.monotonic() - last_ckpt >= interval or i1 == job.total:
                t_ckpt = time.monotonic()
                runner.call(checkpoint, i1)
                last_ckpt = time.monotonic()
                # a checkpoint holds every metric so far: once writing it takes long, it
                # comes less often, so that it never takes more than a twentieth of a run
                took = last_ckpt - t_ckpt
                interval = job.checkpoint_seconds
                if took > CHECKPOINT_SLOW_S:  # again each time: one slow write, one wait
                    interval = max(interval, CHECKPOINT_COST * took)
        if bar is not None:
            bar.close()
            bar = None
        wall = time.perf_counter() - t_start
        host["finishing"] = True
        runner.finishing = True  # from Python a Ctrl-C now lets the results be written
        extra = runner.call(
            job.finish, host["state"], concat_metrics(chunks_done, job.metrics_axis)
        )
        final = {**doc, **extra, "status": "complete"}
        final["wall_s"] = wall + float(doc.get("wall_s_before_resume", 0.0))
        final.pop("iteration", None)
        final.pop("wall_s_before_resume", None)
        runner.call(write_json_atomic, final, out / "run.json")
    return final


def _remove_temporaries(out: Path) -> None:
    """Delete the temporary files (``.NAME.*.tmp``, `write_bytes_atomic`'s) that a process
    killed while writing one left in run directory `out`; call it holding the run's lock,
    when no other process can be writing there."""
    for tmp in out.glob(".*.tmp"):
        if tmp.is_file() and not tmp.is_symlink():
            with contextlib.suppress(OSError):
                tmp.unlink()


def _running_doc(doc: dict, iteration: int, t_start: float | None) -> dict:
    """run.json of a run going on from `doc` (its document when this session started):
    ``status: running`` at checkpoint `iteration`, with ``wall_s_before_resume`` the wall
    time of the earlier sessions plus this one's since `t_start` (`time.perf_counter`;
    None: none yet)."""
    spent = float(doc.get("wall_s_before_resume", 0.0))
    if t_start is not None:
        spent += time.perf_counter() - t_start
    return {**doc, "status": "running", "iteration": iteration, "wall_s_before_resume": spent}


def _kept(state):
    """The state as the run keeps it between chunks: the device's own arrays on CPU (a
    NumPy view of them, for a checkpoint, is free there, and a NumPy copy would be
    copied in again by the next chunk), a host copy elsewhere, so that a stop during a
    chunk can save it without waiting for the accelerator to finish that chunk."""
    if all(d.platform == "cpu" for x in jax.tree.leaves(state) for d in x.devices()):
        return state
    return jax.tree.map(np.asarray, state)


def _ready(fn: Callable) -> Callable:
    """`fn` that returns only once its results are computed (JAX dispatches
    asynchronously), so that `ChunkRunner.call` waits for the work itself.

    On CPU the state stays in the device's buffers from one chunk to the next
    (`_kept`; docs/scale.md, memory)."""

    def call(*args):
        return jax.block_until_ready(fn(*args))

    return call


def error_line(err: BaseException) -> str:
    """``Type: message`` of `err` on one line (at most 300 characters). An error from
    inside compiled code (a host callback's) carries a whole Python traceback in its
    message, whose last line names the cause: that line is kept, not the first."""
    lines = [line.strip() for line in str(err).strip().splitlines() if line.strip()]
    if not lines:
        return type(err).__name__
    if len(lines) > 1 and any("Traceback (most recent call" in line for line in lines):
        return lines[-1][:300]
    return f"{type(err).__name__}: {lines[0]}"[:300]


_OWN_LEARNER_NOTE = (
    " (a resume needs your learner's file as it was: if the cause was in that file, "
    "run again with --force instead)"
)


@contextlib.contextmanager
def _failure_marked(current_doc: Callable[[], dict], out: Path, saved: dict, hint: str):
    """Marks run.json ``status: failed`` when the block raises anything but a stop, a
    divergence (run.json says so already) or a refusal: a full disk or a bug in a
    learner, that would otherwise leave the run "running" ever after. `current_doc()`
    gives run.json as it stands (`_running_doc`: the wall time so far, kept for the
    resume)."""
    try:
        yield
    except (NonFiniteError, RunError):
        raise
    except Exception as err:
        it = max(saved["iteration"], 0)
        doc = current_doc()  # with the wall time up to now
        _mark_failed(doc, out, err, it)
        own = _OWN_LEARNER_NOTE if "algo_source_sha256" in doc else ""
        print(
            f"error: {doc.get('kind', 'run')} failed ({error_line(err)}); run.json marks "
            f"{str(out)!r} failed with its last checkpoint at iteration {it}; once the cause "
            f"is gone, resume with: {hint}{own}",
            file=sys.stderr,
        )
        mark_reported(err)
        raise


def _mark_failed(doc: dict, out: Path, err: Exception, iteration: int) -> None:
    """run.json says ``status: failed``, with `error_line` of the error and the
    iteration of the last checkpoint, if it can still be written."""
    failed = {**doc, "status": "failed", "error": error_line(err)}
    if iteration > 0:
        failed["iteration"] = iteration
    try:
        write_json_atomic(failed, out / "run.json")
    except OSError:
        pass  # the disk that failed the run may refuse this too; the error still shows


def config_digest(tree: dict) -> str:
    """sha256 of a config tree's content (what YAML reads from ``config.yaml``), in
    canonical JSON: the same for the file as written, its copy with other line endings
    (a git checkout on Windows) or with a comment added; another for any changed
    value."""
    canonical = json.dumps(tree, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(canonical.encode()).hexdigest()


def new_run_files(cfg, doc: dict) -> tuple[dict, dict[str, bytes]]:
    """The files of a new run directory for `create_run_dir`: ``config.yaml`` (every
    field of `cfg`) and ``run.json`` (`doc` with ``config_sha256``, the `config_digest`
    of that file's content, so that a later reader can tell an edited config.yaml:
    `run_config_tree`). Returns (the run.json document, {file name: bytes})."""
    from uavmeta.config import load_yaml_unique

    config = yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False).encode()
    # the digest of what a reader will parse from these bytes, not of the dump's input
    digest = config_digest(load_yaml_unique(config.decode()))
    doc = {**doc, CONFIG_DIGEST: digest}
    return doc, {CONFIG_FILE: config, "run.json": json_bytes(doc)}


def run_config_tree(path, doc: dict) -> dict:
    """The raw config tree of run directory `path` (its ``config.yaml``), whose run.json
    is `doc`. `RunError` naming the file when it is missing or damaged, or when its
    content has changed since the run wrote it (its `config_digest` differs from
    run.json's ``config_sha256``; line endings and comments do not count): the run's
    results belong to the config it ran with, and an edited file would silently
    describe another one. Runs written before the digest existed are read unchecked."""
    from uavmeta.config import ConfigError, read_config_tree

    file = Path(path) / CONFIG_FILE
    try:  # a damaged file first: that message says more than a digest's
        tree = read_config_tree(file, run_dir=True)
    except ConfigError as err:
        raise RunError(str(err)) from None
    written = doc.get(CONFIG_DIGEST)
    if written is None or written == _content_digest(tree):
        return tree
    # a run written while the digest was of the file's bytes (2026-12-21, within one
    # session's commits) matches by those
    if written != hashlib.sha256(file.read_bytes()).hexdigest():
        raise RunError(
            f"{str(file)!r} has changed since the run wrote it (its content's sha256 is "
            f"not the {CONFIG_DIGEST} of run.json), so it no longer says what the run ran "
            "with; restore it; a change belongs in a new run, or in --set where the "
            "command takes one"
        )
    return tree


def _content_digest(tree: dict) -> str | None:
    """`config_digest` of a tree read back from a file, or None for a hand edit that
    JSON cannot hold (a date, a numeric key): that is no tree the package wrote."""
    try:
        return config_digest(tree)
    except (TypeError, ValueError):
        return None


def new_run_doc(identity: dict, info: dict | None, **entries) -> dict:
    """run.json of a new run: identity entries (config aside), environment, the caller's
    entries and info, ``created`` and ``status: running``."""
    return {
        **{k: v for k, v in identity.items() if k != "config"},
        **entries,
        **environment_info(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        **(info or {}),
        "status": "running",
    }
