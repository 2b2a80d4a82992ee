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

import os
import signal
import sys


def _stop(signum, frame) -> None:  # noqa: ARG001
    name = signal.Signals(signum).name
    print(f"\n{name}: stopped", file=sys.stderr, flush=True)
    sys.stdout.flush()
    os._exit(128 + signum)


def main() -> None:
    """Run the command line (the ``[project.scripts]`` entry point)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop)
    from uavmeta.cli import app

    app(prog_name="uavmeta")
