"""Long-running commands as loops of jitted chunks that stay interruptible.

A jitted scan over thousands of iterations holds the interpreter until it ends: no
progress, no Ctrl-C, no checkpoints, no NaN checks (and a SIGINT that reaches XLA while
it compiles can crash the process). So every long command here runs its work in
chunks, each chunk in a worker thread, while the main thread watches for SIGINT, SIGTERM
and SIGHUP (`uavmeta._terminal.STOP_SIGNALS`). A signal is answered within a fraction
of a second, compilation included: the command's ``on_stop`` saves the last completed
state and the process exits with 128 + the signal number (130 for Ctrl-C) without
waiting for XLA. Called from Python instead (a script, a notebook's kernel: any
process but the ``uavmeta`` command, `uavmeta._terminal.in_command_line`), the stop
saves the state and raises `Stopped`, a KeyboardInterrupt, and the caller's session goes
on; a Ctrl-C first lets the step in progress end, so that nothing runs or writes after
it (`ChunkRunner` has the rules).

`ChunkRunner` is shared by training, meta-training, adaptation and figure regeneration.
Commands whose driver only waits on Ray (sweeps, decentralised training) use
`stop_raises` instead: a signal becomes an exception, so Ray is shut down on the way
out.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from uavmeta._terminal import STOP_SIGNALS, say

__all__ = ["ChunkRunner", "StopSignal", "Stopped", "chunk_bounds", "stop_raises"]


class Stopped(KeyboardInterrupt):
    """A signal of `STOP_SIGNALS` that arrived inside `stop_raises`, or inside a
    `ChunkRunner` outside the command line; `signum` says which."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


class StopSignal:
    """What `stop_raises` yields: ``signum``, the signal that arrived, or None."""

    def __init__(self) -> None:
        self.signum: int | None = None


@contextlib.contextmanager
def stop_raises() -> Iterator[StopSignal]:
    """While inside, `STOP_SIGNALS` (SIGINT, SIGTERM, SIGHUP) raise `Stopped` in the main
    thread instead of ending the process at once, so the ``finally`` blocks on the way
    out run (Ray tasks cancelled, a local Ray instance shut down) before the command
    prints its line.

    Read the signal from the yielded `StopSignal`, not from the exception: a signal that
    lands inside a Ray call comes out as a plain KeyboardInterrupt. The first signal puts
    the previous handlers back, so a second one stops at once. Ray replaces the SIGTERM
    handler when it connects; `uavmeta.runner.ray_session` puts this one back (it
    carries ``keep_over_ray_init``). Outside the main thread signals are left alone."""
    stop = StopSignal()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    old = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}

    def restore() -> None:
        for sig, handler in old.items():
            signal.signal(sig, handler)

    def handler(signum, frame):  # noqa: ARG001
        restore()
        stop.signum = signum
        raise Stopped(signum)

    handler.keep_over_ray_init = True
    for sig in old:
        signal.signal(sig, handler)
    try:
        yield stop
    finally:
        restore()


def chunk_bounds(start: int, total: int, chunk: int) -> list[tuple[int, int]]:
    """Absolute chunk boundaries ``[(i0, i1), ...]`` covering iterations start..total.

    Boundaries are multiples of `chunk`, whatever `start` is, so a resumed run cuts its
    iterations exactly where an uninterrupted one does.
    """
    if chunk < 1:
        raise ValueError(f"chunk must be at least 1, got {chunk}")
    out, i = [], start
    while i < total:
        end = min(total, (i // chunk + 1) * chunk)
        out.append((i, end))
        i = end
    return out


class ChunkRunner:
    """Run callables in a worker thread while `STOP_SIGNALS` stay answerable.

    Use as a context manager (it installs the signal handlers and restores the old
    ones). ``call(fn, *args, status=None)`` returns ``fn(*args)``; while it waits,
    ``status(seconds_waited)`` is called about every 0.5 s.

    When a signal arrives and `exit_process` holds (the ``uavmeta`` command), it stops
    at once: ``on_stop(signum)`` runs in the main thread (it should save what can be
    saved and print one line), then the process exits with ``128 + signum`` without
    waiting for the worker. Otherwise (Python, a notebook's kernel, which must not die of
    a stop) `Stopped` is raised after ``on_stop``, with the handlers restored:

    - SIGTERM and SIGHUP (a scheduler, a closed terminal: a kill may follow) and a
      second SIGINT stop at once, leaving the call in progress to end in the background;
    - a first SIGINT (Ctrl-C) lets the call in progress end, so that nothing runs or
      writes after the stop, and stops at the next `call`;
    - once `finishing` is set (the work is done and its results are being written), a
      first SIGINT lets them be written and the run complete, then raises `Stopped`
      (without ``on_stop``: nothing is left to save), so that a loop over runs stops.

    `exit_process` defaults to whether this process is the ``uavmeta`` command
    (`uavmeta._terminal.in_command_line`).
    """

    def __init__(self, on_stop: Callable[[int], None], exit_process: bool | None = None):
        from uavmeta._terminal import in_command_line

        self.on_stop = on_stop
        self.exit_process = in_command_line() if exit_process is None else exit_process
        self.signum: int | None = None
        self.finishing = False  # set by the caller once only the results remain to write
        self._signals = 0  # how many arrived: a second one stops at once
        self._said = False
        self._old: dict[int, Any] = {}
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)

    def _handler(self, signum, frame):  # noqa: ARG002
        self.signum = signum
        self._signals += 1

    def __enter__(self) -> ChunkRunner:
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, exc_type, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._pool.shutdown(wait=False)
        if self.exit_process:
            self.check()
        elif self.signum is not None and exc_type is None:
            # the work completed before the stop could take effect: it is saved whole,
            # and the caller still stops (a Ctrl-C is not lost in a loop over runs)
            signum, self.signum = self.signum, None
            say(f"{signal.Signals(signum).name}: stopped after the run completed")
            raise Stopped(signum)

    def _at_once(self) -> bool:
        """Whether the signal that arrived stops now, from Python, mid-call."""
        return self.signum != signal.SIGINT or self._signals > 1

    def check(self, between_calls: bool = True) -> None:
        """Stop (``on_stop``, then exit or raise `Stopped`) if a signal has arrived: at
        once from the command line; from Python as the class docstring says
        (`between_calls` False: a call is in progress)."""
        if self.signum is None:
            return
        if not self.exit_process and not self._at_once():
            if between_calls and not self.finishing:
                pass  # the call Ctrl-C waited for has ended: stop now
            else:
                if not self._said:
                    self._said = True
                    what = "the run completes" if self.finishing else "the step in progress ends"
                    say(f"\nSIGINT: stopping once {what} (again to stop now)")
                return
        signum, self.signum = self.signum, None
        try:
            self.on_stop(signum)
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            if self.exit_process:
                os._exit(128 + signum)  # XLA may still be busy in the worker thread
        raise Stopped(signum) from None

    def call(self, fn: Callable, *args, status: Callable[[float], None] | None = None):
        """``fn(*args)`` in the worker thread; exceptions propagate; signals stop."""
        self.check()
        fut = self._pool.submit(fn, *args)
        t0 = last = time.monotonic()
        while True:
            try:
                return fut.result(timeout=0.05)
            except concurrent.futures.TimeoutError:
                self.check(between_calls=False)
                now = time.monotonic()
                if status is not None and now - last >= 0.5:
                    status(now - t0)
                    last = now
