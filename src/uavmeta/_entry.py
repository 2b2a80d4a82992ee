"""The ``uavmeta`` executable: the Typer app, with Ctrl-C and SIGTERM outside a long
command answered by one line and exit code 128 + signal (130 for Ctrl-C) instead of a
traceback or Click's "Aborted!".

Long commands (training, meta-training, ...) install their own handler that saves a
checkpoint first (`uavmeta.runner.loop.ChunkRunner`) and restore this one afterwards;
this covers the moments before and after them (imports, parsing, loading a config).
Every file the CLI writes goes to a temporary name first and is renamed into place, so
stopping at once never leaves a half-written file under its real name.

It lives outside `uavmeta.cli`, whose package imports the whole Typer app (and pydantic
with the config): importing it first would leave those 0.4 s without the handlers.
"""

from __future__ import annotations

import contextlib
import errno
import os
import signal
import sys
from collections.abc import Iterator

from uavmeta._terminal import (
    FILE_FULL_ERRNOS,
    STOP_SIGNALS,
    file_full,
    mark_command_line,
    reported,
    stream_gone,
)


def _exit_on(signum: int, after: str = "") -> None:
    """Print ``SIGINT: stopped`` (and `after`) on a line of its own, exit 128 + signum."""
    print(f"\n{signal.Signals(signum).name}: stopped{after}", file=sys.stderr, flush=True)
    sys.stdout.flush()
    os._exit(128 + signum)


def _stop(signum, frame) -> None:  # noqa: ARG001
    _exit_on(signum)


@contextlib.contextmanager
def stopped_with_hint(hint: str) -> Iterator[None]:
    """While the block runs, Ctrl-C or SIGTERM print ``SIGINT: stopped; resume with:
    HINT`` and exit with 128 + signal: for a command that can always be continued (the
    parts of ``uavmeta reproduce``), also in the moments between the long steps that
    install their own checkpointing handler (`uavmeta.runner.loop.ChunkRunner`)."""

    def stop(signum, frame) -> None:  # noqa: ARG001
        _exit_on(signum, f"; resume with: {hint}")

    old = {sig: signal.signal(sig, stop) for sig in STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _expand_home(argv: list[str], path_options) -> list[str]:
    """`argv` with a leading ``~`` of every value of `path_options` (``--out=~/x``,
    ``--out '~/x'``) expanded to the home folder. The shell leaves those two forms alone;
    a literal ``~`` folder would take the run, while the recorded resume command, made
    absolute, named the home folder."""
    out, expand_next = [], False
    for i, arg in enumerate(argv):
        if expand_next:
            out.append(os.path.expanduser(arg))
            expand_next = False
            continue
        if arg == "--":  # the rest are arguments, not options
            return out + argv[i:]
        option, eq, value = arg.partition("=")
        if eq and option in path_options:
            arg = f"{option}={os.path.expanduser(value)}"
        expand_next = arg in path_options
        out.append(arg)
    return out


ENVIRONMENT_ERRNOS = FILE_FULL_ERRNOS | {
    code
    for code in (getattr(errno, n, None) for n in ("EROFS", "EACCES", "EPERM", "ENAMETOOLONG"))
    if code is not None
}
"""Errors of the machine, not of the program (a full disk or quota, a file-size limit, a
failing device, a read-only or forbidden folder, a name too long): the command line says
them in one ``error:`` line, exit code 1, without the traceback."""


def os_error_text(err: OSError) -> str:
    """``No space left on device: '/scratch/runs/a/run.json'``: the error and its file."""
    what = err.strerror or str(err)
    files = [repr(str(f)) for f in (err.filename, err.filename2) if f is not None]
    return f"{what}: {' -> '.join(files)}" if files else what


class _GuardedStream:
    """sys.stdout or sys.stderr of the command line, whose reader may go away
    (``uavmeta ... | head``, ``2>&1 | head``, a log reader that dies).

    A write to a broken pipe, a stream closed under it, or a terminal that hung up
    (EIO, after SIGHUP) points the file descriptor at /dev/null, so that everything
    after it (the bytes the stream still holds, later notes, progress bars) goes nowhere
    instead of raising. On stderr the work then goes on: a progress line is no reason to
    stop a run. On stdout, where a command writes its results once its work is saved,
    the command ends with exit code 141 (129 for the terminal), as a Unix tool killed by
    SIGPIPE (SIGHUP) does, not with typer's silent 1 or a traceback.

    A write to a file that cannot grow (a full disk or quota, ``ulimit -f``: `file_full`)
    does the same on stderr: the notes stop, the run goes on. On stdout the results are
    lost, so the command says so on stderr and ends with exit code 1."""

    def __init__(self, stream, fd: int) -> None:
        self._stream, self._fd = stream, fd
        try:  # asked now: once a terminal has hung up, the question fails
            self._terminal = os.isatty(fd)
        except OSError:
            self._terminal = False

    def _gone(self, err: BaseException) -> None:
        signum = stream_gone(err, terminal=self._terminal)
        full = signum is None and file_full(err)
        if signum is None and not full:
            raise err
        self._to_devnull()
        if self._fd != 1:
            return  # stderr: the notes end, the work goes on
        if full:  # the results cannot be written: say so where it can still be read
            sys.stderr.write(f"error: cannot write to standard output: {err.strerror}\n")
            sys.stderr.flush()
            raise SystemExit(1) from None
        raise SystemExit(128 + signum) from None

    def _to_devnull(self) -> None:
        # the bytes the stream still buffers, and every later write, go nowhere
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, self._fd)
        os.close(null)

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except (OSError, ValueError) as err:
            self._gone(err)
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except (OSError, ValueError) as err:
            self._gone(err)

    def __getattr__(self, name: str):  # encoding, isatty, fileno, buffer ...
        return getattr(self._stream, name)


_NO_JAX = ("--help", "-h", "--version")
"""Arguments of a command line that runs no computation (with ``config`` and ``docs``)."""


def _computes(argv: list[str]) -> bool:
    """Whether the command line `argv` runs a computation: not help, ``--version``,
    ``config`` or ``docs``, which stay fast and quiet on a login node."""
    return bool(argv) and argv[0] not in ("config", "docs") and not any(a in _NO_JAX for a in argv)


def _check_jax_platforms(argv: list[str]) -> None:
    """Exit 2 with one line when ``JAX_PLATFORMS`` names a platform JAX cannot start
    here (``cuda`` on a machine without a GPU, a cluster's node of another kind): JAX
    answers its first computation with a bare AssertionError deep in a traceback. Only
    when the variable is set to something other than ``cpu``, and not for the command
    lines that compute nothing (help, version, ``config``, ``docs``), so that those
    stay fast and work on a login node."""
    platforms = os.environ.get("JAX_PLATFORMS", "")
    if platforms in ("", "cpu"):  # JAX's names are case-sensitive: "CPU" is checked
        return
    if not _computes(argv):
        return
    import jax

    try:
        jax.devices()
    except Exception as err:  # noqa: BLE001 (JAX raises AssertionError, RuntimeError, ...)
        why = " ".join(str(err).split()) or type(err).__name__
        print(
            f"error: JAX_PLATFORMS={platforms!r}: JAX cannot start it on this machine "
            f"({why}); unset it (JAX then takes what it finds) or install JAX for that "
            "platform",
            file=sys.stderr,
        )
        sys.exit(2)


def _open_closed_std_streams() -> list[str]:
    """Point each of file descriptors 0, 1 and 2 that the command was started without
    (``uavmeta ... >&-``; Python then sets that `sys` stream to None) at /dev/null, and
    give `sys` a stream on it. Else the first file the command opens (a checkpoint, a
    log) takes the free number, and whatever a library writes to stdout or stderr lands
    in it; and the first print is an AttributeError (exit 120). Returns the names of the
    streams so opened."""
    opened = []
    for fd, name, mode in ((0, "stdin", "r"), (1, "stdout", "w"), (2, "stderr", "w")):
        if getattr(sys, name) is not None:
            continue
        null = os.open(os.devnull, os.O_RDONLY if mode == "r" else os.O_WRONLY)
        if null != fd:
            os.dup2(null, fd)
            os.close(null)
        setattr(sys, name, open(fd, mode, encoding="utf-8", closefd=False))  # noqa: SIM115
        opened.append(name)
    return opened


def main() -> None:
    """Run the command line (the ``[project.scripts]`` entry point).

    Besides the signal handlers: a reader that goes away ends the command, if it read
    stdout, with exit code 141 as it ends other Unix tools, and leaves the work running,
    if it read stderr (`_GuardedStream`); text that the terminal's encoding cannot show
    (a path with ``ü`` under ``PYTHONIOENCODING=ascii``) is written with backslash
    escapes, not a traceback after the work is done; a standard stream the command was
    started without reads or writes /dev/null (`_open_closed_std_streams`); a ``~`` in a
    path option means the home folder (`_expand_home`); and a ``JAX_PLATFORMS`` JAX
    cannot start is one line (`_check_jax_platforms`)."""
    mark_command_line()  # a stop ends this process once its work is saved
    closed = _open_closed_std_streams()
    if "stdout" in closed and "stderr" not in closed:
        print("note: stdout is closed: what this command prints there is lost", file=sys.stderr)
    for sig in STOP_SIGNALS:
        signal.signal(sig, _stop)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, ValueError):  # not a TextIOWrapper
            stream.reconfigure(errors="backslashreplace")
    sys.stdout = _GuardedStream(sys.stdout, 1)
    sys.stderr = _GuardedStream(sys.stderr, 2)
    from uavmeta._host import say_cache_off
    from uavmeta.cli import app  # sets XLA's flags, which must come before JAX starts
    from uavmeta.cli._app import PATH_OPTIONS

    _check_jax_platforms(sys.argv[1:])
    if _computes(sys.argv[1:]):
        say_cache_off()  # why it compiles every program, where the cache is off
    sys.argv[1:] = _expand_home(sys.argv[1:], PATH_OPTIONS)
    try:
        app(prog_name="uavmeta")
    except OSError as err:
        if err.errno not in ENVIRONMENT_ERRNOS:
            raise  # a bug: its traceback is what a report needs
        if not reported(err):
            print(f"error: {os_error_text(err)}", file=sys.stderr)
        raise SystemExit(1) from None
    finally:  # a broken stdout shows here, not in the interpreter's last flush (exit 120)
        sys.stdout.flush()
