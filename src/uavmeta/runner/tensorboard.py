"""Optional TensorBoard logs of a run (``--tensorboard DIR``).

The metrics table in the run directory stays the source of truth; these event files are
a live view of the same numbers. One scalar per metric and iteration: the mean over
seeds (and, for per-drone metrics such as ``served``, each drone's mean), written after
every chunk by `uavmeta.runner.jobs.run_job`'s ``on_chunk`` hook. tensorboardX writes the
files (no TensorFlow or PyTorch needed); view them with ``tensorboard --logdir DIR``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["TensorBoardLog", "read_scalars"]


class TensorBoardLog:
    """Write chunk metrics (leaves [S, n] or [S, n, N]) as scalars under ``logdir``.

    Use ``log(metrics, i0)`` as a job's ``on_chunk`` callback (iterations are 1-based
    steps), and ``close()`` at the end. Metrics named in `skip` are not logged.
    """

    def __init__(self, logdir, skip: tuple[str, ...] = ("nonfinite",)):
        from tensorboardX import SummaryWriter

        self.writer = SummaryWriter(logdir=str(logdir))
        self.skip = skip

    def log(self, metrics: dict, i0: int) -> None:
        for name, values in metrics.items():
            if name in self.skip:
                continue
            v = np.asarray(values, dtype=float)
            if v.ndim < 2:
                continue
            mean = np.nanmean(v, axis=0) if np.isfinite(v).any() else None
            if mean is None:
                continue
            for off in range(v.shape[1]):
                step = i0 + off + 1
                if mean.ndim == 1:
                    if np.isfinite(mean[off]):
                        self.writer.add_scalar(name, float(mean[off]), step)
                else:
                    for n, x in enumerate(mean[off]):
                        if np.isfinite(x):
                            self.writer.add_scalar(f"{name}/{n}", float(x), step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


def read_scalars(logdir) -> dict[str, list[tuple[int, float]]]:
    """Every scalar in the event files under `logdir`: tag -> [(step, value), ...].

    A small TFRecord reader (length, CRC, payload, CRC framing) over tensorboardX's own
    protobuf, for tests and quick checks without installing TensorBoard.
    """
    import struct
    from pathlib import Path

    from tensorboardX.proto import event_pb2

    out: dict[str, list[tuple[int, float]]] = {}
    for f in sorted(Path(logdir).rglob("events.out.tfevents.*")):
        data = f.read_bytes()
        pos = 0
        while pos + 12 <= len(data):
            (length,) = struct.unpack("<Q", data[pos : pos + 8])
            payload = data[pos + 12 : pos + 12 + length]
            pos += 12 + length + 4
            event = event_pb2.Event()
            event.ParseFromString(payload)
            for value in event.summary.value:
                out.setdefault(value.tag, []).append((int(event.step), float(value.simple_value)))
    return out
