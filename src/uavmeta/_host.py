"""XLA's host device count, set before XLA starts (no JAX import here, so that the
command line can call it first and `uavmeta --help` stays free of JAX)."""

from __future__ import annotations

import os

__all__ = ["host_devices"]


def host_devices(n: int | None = None) -> None:
    """Ask XLA for `n` host devices (default: the CPU count), one per core.

    Takes effect only before XLA's first computation (importing jax is fine); does
    nothing if XLA_FLAGS already sets a count.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = n or os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
