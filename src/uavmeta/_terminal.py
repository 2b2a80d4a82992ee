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

import sys
from typing import Any

__all__ = ["LOG_INTERVAL_S", "progress_bar", "table_console"]

LOG_INTERVAL_S = 30.0
"""Seconds between two lines of a progress bar written to a log (not a terminal)."""


class _Lines:
    """A text stream for tqdm that turns each in-place redraw into a line of its own."""

    def __init__(self, stream) -> None:
        self._stream = stream
        self.encoding = getattr(stream, "encoding", "utf-8")

    def write(self, text: str) -> None:
        line = text.replace("\r", "").rstrip()
        if line:
            self._stream.write(line + "\n")

    def flush(self) -> None:
        self._stream.flush()


def progress_bar(iterable=None, **kwargs: Any):
    """A `tqdm.tqdm` bar over `iterable` (or updated by hand) on stderr, with tqdm's
    keyword arguments (``total``, ``initial``, ``desc``, ``unit``, ``disable``). In a
    terminal it redraws in place; in a log, one line at most every `LOG_INTERVAL_S`
    seconds, and one at the end."""
    from tqdm import tqdm

    if sys.stderr.isatty():
        return tqdm(iterable, file=sys.stderr, **kwargs)
    return tqdm(iterable, file=_Lines(sys.stderr), mininterval=LOG_INTERVAL_S, **kwargs)


def table_console():
    """A `rich.console.Console` on stdout for result tables: as wide as the terminal on
    one; 200 columns when stdout is a file or a pipe, which has no width (a table takes
    only the columns it needs)."""
    from rich.console import Console

    return Console(width=None if sys.stdout.isatty() else 200)
