"""Terminal output that also reads well in a log file or a pipe: progress bars on
stderr and result tables on stdout.

On a terminal a tqdm bar redraws itself in place. When stderr is a file or a pipe (a
cluster job's log, ``2> log.txt``) those redraws, about ten a second, each begin with a
carriage return and no newline: the log gets one endless line. There, `progress_bar`
writes a whole line at most every `LOG_INTERVAL_S` seconds, as the compile status line
of `uavmeta.runner.jobs` does. A rich table printed to a file or pipe was cut to 80
columns, breaking words and numbers across lines; `table_console` gives it room.
"""

from __future__ import annotations

import contextlib
import errno
import signal
import sys
from typing import Any

__all__ = [
    "LOG_INTERVAL_S",
    "STOP_SIGNALS",
    "STREAM_GONE",
    "file_full",
    "in_command_line",
    "mark_reported",
    "reported",
    "mark_command_line",
    "progress_bar",
    "say",
    "stream_gone",
    "table_console",
]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""The signals that stop a command as Ctrl-C does (a checkpoint first, where there is
one; exit 128 + the signal): SIGINT (Ctrl-C), SIGTERM (``kill``, a job scheduler) and
SIGHUP (the terminal closed, an ssh session dropped)."""

LOG_INTERVAL_S = 30.0
"""Seconds between two lines of a progress bar written to a log (not a terminal)."""

_command_line = {"on": False}


def mark_command_line() -> None:
    """Say that this process is the ``uavmeta`` command (`uavmeta._entry.main` does): a
    stop then ends the process once its work is saved. In any other process (Python, a
    notebook's kernel) a stop raises instead, so that the caller's state survives."""
    _command_line["on"] = True


def in_command_line() -> bool:
    """Whether this process is the ``uavmeta`` command (`mark_command_line`)."""
    return _command_line["on"]


STREAM_GONE = (BrokenPipeError, ValueError)
"""What writing to a stream raises when its reader went away (a closed pipe) or it was
closed; a terminal that hung up raises an `OSError` of errno EIO (`stream_gone`)."""


def stream_gone(err: BaseException, terminal: bool = False) -> int | None:
    """The signal whose exit code a command writing to a stream whose reader is gone
    ends with, when writing raised `err` for that reason: SIGPIPE for a closed pipe or
    stream, SIGHUP for a `terminal` that hung up (EIO; on a file, EIO is a failing disk,
    no gone reader). None for any other error."""
    if isinstance(err, STREAM_GONE):
        return signal.SIGPIPE
    if terminal and isinstance(err, OSError) and err.errno == errno.EIO:
        return signal.SIGHUP
    return None


FILE_FULL_ERRNOS = frozenset(
    code
    for code in (getattr(errno, name, None) for name in ("ENOSPC", "EDQUOT", "EFBIG", "EIO"))
    if code is not None
)
"""The errors of a write to a file that cannot take more bytes: a full disk (ENOSPC), a
full quota (EDQUOT), a file-size limit (EFBIG, ``ulimit -f``) or a failing device (EIO)."""


def file_full(err: BaseException) -> bool:
    """Whether a write raised `err` because the file under the stream cannot grow
    (`FILE_FULL_ERRNOS`). On stderr that ends the notes and progress lines, not the work:
    a cluster job's log often sits in a full home quota while the run writes to scratch."""
    return isinstance(err, OSError) and err.errno in FILE_FULL_ERRNOS


def mark_reported(err: BaseException) -> BaseException:
    """Note on `err` that its `error:` line has been printed (a run driver says which run
    failed and how to resume it), so that the command line does not print another."""
    err.uavmeta_reported = True  # type: ignore[attr-defined]
    return err


def reported(err: BaseException) -> bool:
    """Whether `mark_reported` was called on `err`."""
    return getattr(err, "uavmeta_reported", False) is True


@contextlib.contextmanager
def _unless_gone():
    """Drop a diagnostic write (a note, a progress line) whose stream is gone
    (`stream_gone`) or whose file is full (`file_full`); raise any other error."""
    try:
        yield
    except (OSError, ValueError) as err:
        if stream_gone(err) is None and not file_full(err):
            raise


class _Lines:
    """A text stream for tqdm in a log: each in-place redraw becomes a line of its own,
    and what cannot be written is dropped (a progress bar is no reason to stop the work;
    the command line guards its streams itself, `uavmeta._entry`, this covers the Python
    API)."""

    def __init__(self, stream) -> None:
        self._stream = stream
        self.encoding = getattr(stream, "encoding", "utf-8")

    def write(self, text: str) -> None:
        line = text.replace("\r", "").rstrip()
        if line:
            with _unless_gone():
                self._stream.write(line + "\n")

    def flush(self) -> None:
        with _unless_gone():
            self._stream.flush()

    def __getattr__(self, name: str) -> Any:  # fileno, isatty, ...
        return getattr(self._stream, name)


def say(text: str, end: str = "\n") -> None:
    """Print `text` to stderr (a note, a status line), dropped if stderr is gone."""
    with _unless_gone():
        print(text, end=end, file=sys.stderr, flush=True)


def progress_bar(iterable=None, **kwargs: Any):
    """A `tqdm.tqdm` bar over `iterable` (or updated by hand) on stderr, with tqdm's
    keyword arguments (``total``, ``initial``, ``desc``, ``unit``, ``disable``). In a
    terminal or a notebook it redraws in place; in a log, one line at most every
    `LOG_INTERVAL_S` seconds, and one at the end."""
    from tqdm import tqdm

    # a notebook's stderr is no terminal, but it shows a bar redrawn in place; tqdm
    # sizes a bar to the terminal only when its file is sys.stderr itself
    if sys.stderr.isatty() or "ipykernel" in sys.modules:
        return tqdm(iterable, file=sys.stderr, **kwargs)
    # maxinterval too: tqdm's monitor thread would otherwise force a line every 10 s
    return tqdm(
        iterable,
        file=_Lines(sys.stderr),
        mininterval=LOG_INTERVAL_S,
        maxinterval=LOG_INTERVAL_S,
        **kwargs,
    )


def table_console():
    """A `rich.console.Console` on stdout for result tables: as wide as the terminal on
    one; 200 columns when stdout is a file or a pipe, which has no width (a table takes
    only the columns it needs)."""
    from rich.console import Console

    return Console(width=None if sys.stdout.isatty() else 200)
