"""The `uavmeta` command line (Typer). One module per command group, registered here.

Every command that builds a world takes ``--preset NAME`` and repeatable
``--set section.field=value`` (``uavmeta config fields`` lists the fields). Errors in
user input exit with code 2 and a one-line message naming the offending field, key or
argument; nothing is written on failure. Output paths are checked before any work
(`uavmeta._io.prepare_output`): a missing parent folder is created and said so.
"""

from __future__ import annotations

from uavmeta._host import compilation_cache, host_devices, watch_compilation_cache

host_devices()  # one XLA host device per usable CPU; must run before XLA's first computation
if compilation_cache() is not None:  # later runs load what earlier ones compiled (docs/cli.md)
    watch_compilation_cache()  # and a damaged entry is removed, not warned of ever after

# Importing a command module registers its commands on `app`.
from uavmeta.cli import (  # noqa: F401
    bench,
    config,
    docs,
    learn,
    meta,
    oracle,
    reproduce,
    scale,
    sim,
)
from uavmeta.cli._app import app

__all__ = ["app"]
