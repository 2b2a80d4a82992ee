"""The `uavmeta` command line (Typer). One module per command group, registered here.

Every command that builds a world takes ``--preset NAME`` and repeatable
``--set section.field=value`` (``uavmeta config fields`` lists the fields). Errors in
user input exit with code 2 and a one-line message naming the offending field, key or
argument; nothing is written on failure. Output paths are checked before any work
(`uavmeta._io.prepare_output`): a missing parent folder is created and said so.
"""

from __future__ import annotations

from uavmeta.bench_env import host_devices

host_devices()  # one XLA host device per core; must run before anything imports jax

# Importing a command module registers its commands on `app`.
from uavmeta.cli import bench, config, scale, sim  # noqa: F401  bench env; config; sweep; ...
from uavmeta.cli._app import app

for _optional in ("learn", "oracle"):  # command groups of later layers
    try:
        __import__(f"uavmeta.cli.{_optional}")
    except ModuleNotFoundError as _err:  # only while a layer is absent
        if _err.name != f"uavmeta.cli.{_optional}":
            raise

from uavmeta.cli import meta  # noqa: F401  meta-train, pretrain, adapt, bench meta

__all__ = ["app"]
