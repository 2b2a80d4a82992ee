"""The `uavmeta` command line (Typer). One module per command group, registered here.

Every command that builds a world takes ``--preset NAME`` and repeatable
``--set section.field=value``. Errors in user input exit with code 2 and a one-line
message naming the offending field, key or argument; nothing is written on failure.
"""

from __future__ import annotations

from uavmeta.algos.devices import host_devices

host_devices()  # one XLA host device per core; must run before XLA's first computation

# Importing a command module registers its commands on `app`.
from uavmeta.cli import bench, sim  # noqa: F401  bench env, train; instance, simulate, info
from uavmeta.cli._app import app

for _optional in ("learn", "oracle"):  # command groups of later layers
    try:
        __import__(f"uavmeta.cli.{_optional}")
    except ModuleNotFoundError as _err:  # only while a layer is absent
        if _err.name != f"uavmeta.cli.{_optional}":
            raise

__all__ = ["app"]
