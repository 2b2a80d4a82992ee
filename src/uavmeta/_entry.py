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
import os
import signal
import sys
from collections.abc import Iterator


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

    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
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
        if arg == "--" and not expand_next:  # the rest are arguments, not options
            return out + argv[i:]
        option, eq, value = arg.partition("=")
        if expand_next:
            out.append(os.path.expanduser(arg))
            expand_next = False
            continue
        if eq and option in path_options:
            arg = f"{option}={os.path.expanduser(value)}"
        expand_next = arg in path_options
        out.append(arg)
    return out


def _check_jax_platforms() -> None:
    """Exit 2 with one line when ``JAX_PLATFORMS`` names a platform JAX cannot start
    here (``cuda`` on a machine without a GPU, a cluster's node of another kind): JAX
    answers its first computation with a bare AssertionError deep in a traceback. Only
    when the variable names something other than ``cpu``, the package's platform."""
    platforms = os.environ.get("JAX_PLATFORMS", "").strip()
    if platforms.lower() in ("", "cpu"):
        return
    import jax

    try:
        jax.devices()
    except Exception as err:  # noqa: BLE001 (JAX raises AssertionError, RuntimeError, ...)
        why = " ".join(str(err).split())[:200] or type(err).__name__
        print(
            f"error: JAX_PLATFORMS={platforms!r}: JAX cannot start it on this machine "
            f"({why}); unset it (JAX then takes what it finds) or install JAX for that "
            "platform",
            file=sys.stderr,
        )
        sys.exit(2)


def main() -> None:
    """Run the command line (the ``[project.scripts]`` entry point).

    Besides the signal handlers: a reader that closes the pipe (``uavmeta ... | head``)
    ends the process as it ends other Unix tools, by SIGPIPE (exit 141), not with exit 1
    and no word; text that the terminal's encoding cannot show (a path with ``ü`` under
    ``PYTHONIOENCODING=ascii``) is written with backslash escapes, not a traceback after
    the work is done; and a ``~`` in a path option means the home folder
    (`_expand_home`)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop)
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, ValueError):  # not a TextIOWrapper
            stream.reconfigure(errors="backslashreplace")
    from uavmeta.cli import app  # sets XLA's flags, which must come before JAX starts
    from uavmeta.cli._app import PATH_OPTIONS

    _check_jax_platforms()
    sys.argv[1:] = _expand_home(sys.argv[1:], PATH_OPTIONS)
    app(prog_name="uavmeta")
