"""XLA's host settings, made before XLA starts: the host device count and the fast-compile
flags (no JAX import here, so that the command line can call it first and `uavmeta
--help` stays free of JAX)."""

from __future__ import annotations

import os

__all__ = ["FAST_COMPILE_XLA_FLAGS", "fast_compile", "host_devices"]

FAST_COMPILE_XLA_FLAGS = (
    "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
)
"""XLA flags for programs that run for seconds but compile for longer (`uavmeta reproduce
--quick`, the test suite): about 40% less compile time (docs/reproduce.md). The numbers
agree with the default build's to rounding, not bit for bit (measured: a 30-iteration
training run's parameters differ by up to 1e-5 relative), so results that are compared
bit for bit must all come from one setting."""


def host_devices(n: int | None = None) -> None:
    """Ask XLA for `n` host devices (default: the CPU count), one per core.

    Takes effect only before XLA's first computation (importing jax is fine); does
    nothing if XLA_FLAGS already sets a count.
    """
    n = n or os.cpu_count() or 1
    _add_xla_flags(
        "xla_force_host_platform_device_count", f"--xla_force_host_platform_device_count={n}"
    )


def fast_compile() -> None:
    """Add `FAST_COMPILE_XLA_FLAGS` to XLA_FLAGS, unless XLA_FLAGS already sets an
    optimisation level. Takes effect only before XLA's first computation."""
    _add_xla_flags("xla_backend_optimization_level", FAST_COMPILE_XLA_FLAGS)


def _add_xla_flags(setting: str, flags: str) -> None:
    """Append `flags` to XLA_FLAGS unless XLA_FLAGS already mentions `setting` (a flag the
    user chose wins)."""
    current = os.environ.get("XLA_FLAGS", "")
    if setting not in current:
        os.environ["XLA_FLAGS"] = f"{current} {flags}".strip()
