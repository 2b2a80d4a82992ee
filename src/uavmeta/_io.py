"""File input and output: atomic writes, permission bits from the umask, checks of
output paths, and reading .npz archives that may be damaged.

A crash or a bad value never leaves a half-written file (`write_bytes_atomic`), files
get the permission bits the user's umask gives like any other file (`umask_mode`), an
output path given on the command line is checked before any work is done
(`prepare_output`), a truncated or foreign .npz gives one error naming the file
(`read_npz`), and every JSON the package writes is strict JSON (`to_json`: a value that
is not finite, such as the mean convergence iteration of a run where no seed converged,
is written as ``null``, never as the ``NaN`` that strict parsers refuse).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import math
import os
import sys
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import Any, Literal

__all__ = [
    "NPZ_UNREADABLE",
    "OutputPathError",
    "check_writable",
    "exclusive_lock",
    "lock_file",
    "prepare_output",
    "json_bytes",
    "json_safe",
    "npz_bytes",
    "parquet_bytes",
    "read_npz",
    "read_parquet",
    "temp_prefix",
    "to_json",
    "umask_mode",
    "fsync_folder",
    "write_atomic",
    "write_bytes_atomic",
    "write_json_atomic",
]


class OutputPathError(ValueError):
    """An output path that cannot be used; the message names the option and the value."""


NPZ_UNREADABLE = (
    OSError,
    ValueError,
    EOFError,
    zipfile.BadZipFile,
    NotImplementedError,
    zlib.error,
)
"""What numpy raises on reading a damaged .npz (NotImplementedError: zipfile on a
corrupted version or compression field; zlib.error: a damaged compressed member)."""


NO_LOCKS_ERRNOS = frozenset(
    code
    for code in (getattr(errno, n, None) for n in ("ENOLCK", "ENOSYS", "EOPNOTSUPP", "ENOTSUP"))
    if code is not None
)
"""What ``flock`` raises on a file system that has no file locks (Lustre mounted without
``-o flock``, some FUSE and SMB mounts)."""

_warned_no_locks: set[str] = set()


def lock_file(fd: int, folder: str | os.PathLike, wait: bool) -> bool:
    """Take an exclusive ``flock`` on the open file `fd`, a file on the file system of
    `folder` (the folder a note names): wait for it with `wait`, else raise
    `BlockingIOError` when another process holds it. True once locked; False where the
    file system has no locks (`NO_LOCKS_ERRNOS`), after one ``note:`` on stderr per
    folder: the work goes on unlocked, since refusing every run on such a cluster disk
    would help nobody, but two processes are then not kept apart."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        if err.errno not in NO_LOCKS_ERRNOS:
            raise
        folder = str(folder)
        if folder not in _warned_no_locks:
            _warned_no_locks.add(folder)
            print(
                f"note: the file system of {folder!r} has no file locks ({err.strerror}): "
                "two uavmeta processes using it at once are not kept apart",
                file=sys.stderr,
            )
        return False
    return True


@contextlib.contextmanager
def exclusive_lock(path: str | os.PathLike):
    """Hold an exclusive ``flock`` on the file `path` (created if missing) while the
    block runs, waiting for another process that holds it: for work that two processes
    must not do at once, such as computing one cache entry. The kernel drops the lock
    when the process ends, SIGKILL included. Its folder is created if missing."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, umask_mode("file"))
    try:
        lock_file(fd, Path(path).parent, wait=True)
        yield
    finally:
        os.close(fd)


def temp_prefix(name: str) -> str:
    """The prefix of a temporary sibling of the file or folder `name`: ``.NAME.`` with
    NAME cut to 64 characters, so that the temporary name of a 255-character name (the
    file system's limit) is still a legal name."""
    return f".{name[:64]}."


def read_npz(path: str | os.PathLike) -> dict:
    """Every array of the .npz archive at `path`, read at once: ``{name: np.ndarray}``.

    No pickled objects are loaded. ValueError naming the file when it is missing,
    truncated or not an .npz archive, instead of the zipfile or zlib error underneath.
    """
    import numpy as np

    try:
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise ValueError("a single .npy array, not an .npz archive")
        with z:
            return {name: z[name] for name in z.files}
    except FileNotFoundError:
        raise ValueError(f"{str(path)!r}: no such file") from None
    except NPZ_UNREADABLE as err:
        why = str(err) if type(err) is ValueError else type(err).__name__
        raise ValueError(f"{str(path)!r}: unreadable (truncated or not an .npz: {why})") from None


def _current_umask() -> int:
    """The process's umask, read without changing it where the platform allows."""
    try:  # Linux >= 4.7: no window in which another thread sees a different umask
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def umask_mode(kind: Literal["file", "dir"] = "file") -> int:
    """Permission bits a new file (``0o666 & ~umask``) or directory (``0o777 & ~umask``)
    gets from the user's umask, e.g. ``0o644`` and ``0o755`` under umask 022."""
    base = 0o777 if kind == "dir" else 0o666
    return base & ~_current_umask()


def write_bytes_atomic(data: bytes, path: str | os.PathLike, durable: bool = False) -> None:
    """Write `data` to `path` via a temporary file in the same folder, fsynced and renamed
    into place (`write_atomic`)."""
    write_atomic(path, lambda fh: fh.write(data), durable=durable)


def write_atomic(path: str | os.PathLike, write, durable: bool = False) -> None:
    """Write the file `path` with ``write(fh)`` (a binary file object) via a temporary
    file in the same folder, fsynced and renamed into place, so that `path` holds the old
    content or the new, never part of either. The file gets the mode the umask gives
    (`umask_mode`), not the 0600 of a temporary file. With `durable` the folder is fsynced
    too, so the rename itself survives a power cut (checkpoints, run directories).
    Missing parent folders are created (the CLI checks output paths first with
    `prepare_output`)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=temp_prefix(p.name), suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), umask_mode("file"))
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except OSError as err:
        Path(tmp).unlink(missing_ok=True)
        if err.filename is None and err.errno is not None:  # a write names no file: `path`
            raise OSError(err.errno, err.strerror, str(p)) from err
        raise
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if durable:
        fsync_folder(p.parent)


def fsync_folder(folder: str | os.PathLike) -> None:
    """fsync a folder, making the renames and creations inside it durable."""
    dir_fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def npz_bytes(arrays: dict) -> bytes:
    """An ``.npz`` file (``numpy.savez``, uncompressed) of `arrays` (name -> array) as
    bytes, for `write_bytes_atomic` or a run directory's files."""
    import io

    import numpy as np

    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def read_parquet(path: str | os.PathLike, columns: list[str] | None = None):
    """The Parquet file at `path` as a pandas DataFrame (only `columns`, if given). The
    file is opened here and pyarrow reads the open file: given the path, pyarrow encodes
    it as UTF-8 and fails on a folder name that is not (``lat\\xe9``, made on another
    system)."""
    import pandas as pd

    with open(path, "rb") as fh:
        return pd.read_parquet(fh, columns=columns)


def parquet_bytes(table) -> bytes:
    """A Parquet file of the pandas DataFrame `table` (without its index) as bytes."""
    import io

    buf = io.BytesIO()
    table.to_parquet(buf, index=False)
    return buf.getvalue()


def json_safe(x: Any) -> Any:
    """`x` with every non-finite float made ``None`` and NumPy scalars made Python's
    (dicts, lists and tuples walked; dict keys made strings; tuples become lists)."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if hasattr(x, "item") and getattr(x, "shape", None) == ():  # NumPy or JAX scalar
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def to_json(doc: Any, indent: int | None = None, default: Any = None) -> str:
    """`doc` as strict JSON (RFC 8259): non-finite floats become ``null`` (`json_safe`),
    so any parser reads it; `indent` and `default` as in `json.dumps`."""
    return json.dumps(json_safe(doc), indent=indent, default=default, allow_nan=False)


def json_bytes(doc: Any, default: Any = None) -> bytes:
    """`doc` as the bytes of a JSON file: indented strict JSON (`to_json`), a trailing
    newline; `default` as in `json.dumps`."""
    return (to_json(doc, indent=1, default=default) + "\n").encode()


def write_json_atomic(doc: Any, path: str | os.PathLike) -> None:
    """Write `doc` as a JSON file (`json_bytes`) atomically."""
    write_bytes_atomic(json_bytes(doc), path)


def _kind_of(path: Path) -> str:
    return "directory" if path.is_dir() else "file" if path.is_file() else "special file"


def prepare_output(
    path: str | os.PathLike, kind: Literal["file", "dir"], option: str, force: bool
) -> Path:
    """Check an output path before any work is done; create its missing parent folders.

    path: where a command will write a file (``kind="file"``) or a directory
    (``kind="dir"``); option: the command-line option or argument that named it
    (``--out``, ``-o``), quoted in messages; force: whether an existing target of the
    right kind may be replaced.

    Raises `OutputPathError` (one line naming `option` and the value) when the target
    exists as the wrong kind (a file where a directory is expected or the reverse), when
    it exists and `force` is False, or when its parent is not a writable directory. A
    missing parent is created, with one ``note: created directory X`` line on stderr.
    Returns `path` as a `Path`. Call it after the other arguments are validated, so that
    a refused command creates nothing.
    """
    p = Path(path)
    value = f"{option} {str(p)!r}"
    try:
        return _prepare_output(p, value, kind, force)
    except OSError as err:  # a path the system cannot even look up (too long, say)
        raise OutputPathError(f"{value}: {err.strerror or err}") from None


def _prepare_output(p: Path, value: str, kind: str, force: bool) -> Path:
    want = "directory" if kind == "dir" else "file"
    if p.exists() or p.is_symlink():
        if not p.exists():
            raise OutputPathError(f"{value}: is a broken symbolic link")
        have = _kind_of(p)
        if have != want:
            raise OutputPathError(f"{value}: is a {have}, expected a {want}")
        if not force:
            raise OutputPathError(f"{value}: exists; pass --force to replace it")
    parent = p.parent
    missing = []
    probe = parent
    while not probe.exists() and not probe.is_symlink() and probe != probe.parent:
        missing.append(probe)
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise OutputPathError(f"{value}: {str(probe)!r} is a {_kind_of(probe)}, not a directory")
    if missing:
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise OutputPathError(
                f"{value}: cannot create directory {str(parent)!r} ({err.strerror})"
            ) from None
        print(f"note: created directory {parent}", file=sys.stderr)
    check_writable(parent, value, p.name)
    return p


def check_writable(folder: str | os.PathLike, value: str, name: str = "x") -> None:
    """`OutputPathError` (``"{value}: directory ... is not writable"``) unless a file can
    be created in `folder` now: the permission bits, then a real file (`name`'s temp
    prefix), since access() says yes to root everywhere, /proc included."""
    folder = Path(folder)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputPathError(f"{value}: directory {str(folder)!r} is not writable")
    try:
        fd, probe_file = tempfile.mkstemp(dir=folder, prefix=temp_prefix(name), suffix=".probe")
    except OSError as err:
        raise OutputPathError(
            f"{value}: cannot write in directory {str(folder)!r} ({err.strerror})"
        ) from None
    os.close(fd)
    os.unlink(probe_file)
