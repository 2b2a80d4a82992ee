"""Optional TensorBoard logs of a run (``--tensorboard DIR``).

The metrics table in the run directory stays the source of truth; these event files are
a live view of the same numbers, written as each chunk finishes. Two ways in:

- `TensorBoardLog.log`: a trainer's chunk metrics (leaves [S, n] or [S, n, N]): one
  scalar per metric and iteration, the mean over seeds (and, for per-drone metrics such
  as ``served``, each drone's mean as ``served/n``). ``uavmeta train`` and the cells of
  ``uavmeta sweep`` log this way.
- `TensorBoardLog.log_table`: a chunk's rows of a metrics table: one scalar per metric
  column (the tag is the column name) and iteration (the step), the mean over the rows
  of that iteration (seeds, tasks). The meta-learning commands log this way.

With ``resume=True`` a step already in the event files under the directory is not
written again, so a run resumed after a hard kill (whose last chunks ran, and were
logged, after its last checkpoint) logs every step once. To learn which steps those are
it reads the event files from the latest session back (by the time in their names),
only as far as the first step it is about to log: the earlier sessions of a long run are not
read again. tensorboardX writes the files (no TensorFlow or PyTorch needed); view them
with ``tensorboard --logdir DIR``.
"""

from __future__ import annotations

import os
import struct
import time
import uuid
from pathlib import Path

import numpy as np
from tensorboardX.event_file_writer import EventsWriter
from tensorboardX.proto import event_pb2
from tensorboardX.summary import scalar

__all__ = ["INDEX_COLUMNS", "TensorBoardLog", "last_steps", "read_scalars"]

# Columns of a metrics table that say which row it is, not what was measured.
INDEX_COLUMNS = ("seed", "task", "iteration", "meta_iteration", "task_fingerprint")


class TensorBoardLog:
    """Scalars of a run under ``logdir`` (module docstring).

    Use `log` or `log_table` after each chunk and `close` at the end (or use it as a
    context manager). Metrics named in `skip` are not logged. The event file is created
    at the first scalar, so a command refused before its first chunk leaves no trace.
    `resume`: skip the (tag, step) pairs at or below each tag's last step already logged
    under ``logdir`` (`last_steps`, read at the first scalar).
    """

    def __init__(self, logdir, skip: tuple[str, ...] = ("nonfinite",), resume: bool = False):
        self.logdir = Path(logdir)
        self.skip = skip
        self.writer = None
        self.logged_through: dict[str, int] | None = None if resume else {}

    def _add(self, tag: str, value: float, step: int) -> None:
        if self.logged_through is None:  # the first step of a resumed run: what precedes
            self.logged_through = last_steps(self.logdir, since=step)
        if not np.isfinite(value) or step <= self.logged_through.get(tag, 0):
            return
        if self.writer is None:
            # tensorboardX's synchronous writer, not its SummaryWriter: that one queues
            # events for a thread, and its flush() does not wait for the queue, so a run
            # killed after a checkpoint could lose steps it had logged
            self.logdir.mkdir(parents=True, exist_ok=True)
            # its file name holds the second and host only: a unique tail keeps a second
            # writer in the same second (a resume, another cell) from truncating it
            tail = f".{os.getpid()}.{uuid.uuid4().hex[:8]}"
            self.writer = EventsWriter(str(self.logdir / "events"), tail)
        event = event_pb2.Event(wall_time=time.time(), step=int(step))
        event.summary.CopyFrom(scalar(tag, float(value)))
        self.writer.write_event(event)

    def _flush(self) -> None:
        # on disk (fsync) before run_job writes the checkpoint that follows the chunk
        if self.writer is not None:
            self.writer.flush()

    def log(self, metrics: dict, i0: int) -> None:
        """Chunk metrics (leaves [S, n] or [S, n, N]) of iterations i0+1 .. i0+n."""
        for name, values in metrics.items():
            if name in self.skip:
                continue
            v = np.asarray(values, dtype=float)
            if v.ndim < 2 or not np.isfinite(v).any():
                continue
            mean = np.nanmean(v, axis=0)
            for off in range(v.shape[1]):
                step = i0 + off + 1
                if mean.ndim == 1:
                    self._add(name, mean[off], step)
                else:
                    for n, x in enumerate(mean[off]):
                        self._add(f"{name}/{n}", x, step)
        self._flush()

    def log_table(self, rows, step: str = "iteration") -> None:
        """A chunk's rows of a metrics table (a DataFrame): every column but `step`,
        `INDEX_COLUMNS` and `skip`, averaged over the rows of each value of `step`."""
        cols = [c for c in rows.columns if c != step and c not in INDEX_COLUMNS + self.skip]
        means = rows.groupby(step, sort=True)[cols].mean()
        for it, row in means.iterrows():
            for col in cols:
                self._add(col, float(row[col]), int(it))
        self._flush()

    def close(self) -> None:
        """Flush and close the event file (nothing to do when TensorBoard is off)."""
        if self.writer is not None:
            self.writer.close()

    def __enter__(self) -> TensorBoardLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_scalars(logdir) -> dict[str, list[tuple[int, float]]]:
    """Every scalar in the event files under `logdir`: tag -> [(step, value), ...], in
    write order within a file, files in name order (their creation time, to the second).

    A small TFRecord reader (length, CRC, payload, CRC framing) over tensorboardX's own
    protobuf, for tests and quick checks without installing TensorBoard. A record cut
    short at the end of a file (a process killed while writing) is ignored, as
    TensorBoard ignores it.
    """
    out: dict[str, list[tuple[int, float]]] = {}
    for f in sorted(Path(logdir).rglob(EVENT_FILES)):
        for tag, step, value in _scalars(f):
            out.setdefault(tag, []).append((step, value))
    return out


def last_steps(logdir, since: int) -> dict[str, int]:
    """tag -> the last step logged under `logdir`, for a run resumed at step `since`.

    Each session of a run writes its own event file, and logs only steps after those of
    the sessions before it. The files are read from the latest session back: by the
    creation time in their names (``events.out.tfevents.<seconds>...``, which a copy
    keeps, unlike the files' own times), then within a second by their first step. The
    reading stops after the first file that starts at or before `since`: every file
    before it holds only steps before it, which the resumed run does not log again.
    Memory: one entry per tag."""
    order = []
    for f in Path(logdir).rglob(EVENT_FILES):
        first = next(_scalars(f), None)  # reads the file's first records only
        if first is not None:
            order.append((_created(f), first[1], str(f), f))
    last: dict[str, int] = {}
    for _, first, _, f in sorted(order, reverse=True):
        for tag, step, _ in _scalars(f):
            last[tag] = max(last.get(tag, step), step)
        if first <= since:
            break
    return last


def _created(file: Path) -> int:
    """The creation time (seconds) in an event file's name; its modification time where
    the name holds none."""
    parts = file.name.split(".")
    if len(parts) > 3 and parts[3].isdigit():
        return int(parts[3])
    return int(file.stat().st_mtime)


EVENT_FILES = "events.out.tfevents.*"


def _scalars(file: Path):
    """(tag, step, value) of every scalar in one event file, in write order, read as they
    come; a record cut short at the end is ignored."""
    with open(file, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        while len(head := fh.read(12)) == 12:
            (length,) = struct.unpack("<Q", head[:8])
            if fh.tell() + length + 4 > size:  # cut short, or a damaged length
                return
            payload = fh.read(length)
            if len(payload) < length or len(fh.read(4)) < 4:
                return
            event = event_pb2.Event()
            event.ParseFromString(payload)
            for value in event.summary.value:
                yield value.tag, int(event.step), float(value.simple_value)
