"""XLA's host settings, made before XLA starts: the host device count, the fast-compile
flags and the persistent compilation cache (no JAX import here, so that the command line
can call it first and `uavmeta --help` stays free of JAX)."""

from __future__ import annotations

import functools
import glob
import os
import re
import sys
import warnings

__all__ = [
    "COMPILATION_CACHE_MAX_BYTES",
    "FAST_COMPILE_XLA_FLAGS",
    "compilation_cache",
    "cpu_count",
    "cpu_info",
    "remove_damaged_cache_entries",
    "watch_compilation_cache",
    "fast_compile",
    "host_devices",
]

COMPILATION_CACHE_MAX_BYTES = 2 * 1024**3
"""Size bound of the command line's default compilation cache: beyond it, JAX evicts the
least recently used programs."""

FAST_COMPILE_XLA_FLAGS = (
    "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
)
"""XLA flags for programs that run for seconds but compile for longer (`uavmeta reproduce
--quick`, the test suite): about 40% less compile time (docs/reproduce.md). The numbers
agree with the default build's to rounding, not bit for bit (measured: a 30-iteration
training run's parameters differ by up to 1e-5 relative), so results that are compared
bit for bit must all come from one setting."""


_XLA_ISA_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_bf16", "amx_tile")
"""CPU features that decide which vector code XLA emits (hence its float rounding)."""


@functools.cache  # the CPU does not change under a process; checkpoints ask again
def cpu_info(cpuinfo: str = "/proc/cpuinfo") -> dict:
    """The host CPU as far as it moves XLA's numbers: ``{"model": str | None, "family":
    str | None, "model_id": str | None, "isa": [feature, ...]}`` (`_XLA_ISA_FLAGS` the
    CPU has). Read from Linux's `cpuinfo` (first processor); elsewhere the model is
    `platform.processor()` and the rest None / empty.

    The same seed, config and software give the same numbers bit for bit on one kind of
    CPU, not across kinds: XLA compiles for the CPU it runs on, and wider vectors sum in
    another order. Run records keep this so that two runs can be told apart. Read once
    per path and process: the dict is shared, so callers copy it before changing it.
    """
    fields: dict[str, str] = {}
    try:
        with open(cpuinfo, encoding="utf-8", errors="replace") as f:
            for line in f:
                if not line.strip():
                    break  # the first processor's block is enough
                key, _, value = line.partition(":")
                fields.setdefault(key.strip(), value.strip())
    except OSError:
        import platform

        return {"model": platform.processor() or None, "family": None, "model_id": None, "isa": []}
    flags = set(fields.get("flags", "").split())
    return {
        "model": fields.get("model name"),
        "family": fields.get("cpu family"),
        "model_id": fields.get("model"),
        "isa": [f for f in _XLA_ISA_FLAGS if f in flags],
    }


def cpu_count() -> int:
    """CPUs this process may run on (>= 1): ``os.process_cpu_count()`` (Python 3.13+),
    else the size of ``os.sched_getaffinity(0)`` where the system has it (Linux), else
    ``os.cpu_count()``.

    Not the machine's count: a job given 4 cores of a 128-core node (Slurm, taskset,
    a container's cpuset) may run on 4, and one device or process per machine core
    would share them. The host device count, ``reproduce --jobs`` and run records all
    take it from here.
    """
    counter = getattr(os, "process_cpu_count", None)
    if counter is not None:
        return counter() or 1
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):  # macOS and Windows have no affinity call
        return os.cpu_count() or 1


def host_devices(n: int | None = None) -> None:
    """Ask XLA for `n` host devices (default: `cpu_count`, the CPUs this process may
    use), one per core.

    Takes effect only before XLA's first computation (importing jax is fine); does
    nothing if XLA_FLAGS already sets a count.
    """
    n = n or cpu_count()
    _add_xla_flags(
        "xla_force_host_platform_device_count", f"--xla_force_host_platform_device_count={n}"
    )


def fast_compile() -> None:
    """Add `FAST_COMPILE_XLA_FLAGS` to XLA_FLAGS, unless XLA_FLAGS already sets an
    optimisation level. Takes effect only before XLA's first computation."""
    _add_xla_flags("xla_backend_optimization_level", FAST_COMPILE_XLA_FLAGS)


def compilation_cache() -> str | None:
    """Turn on JAX's persistent compilation cache in a per-user folder, unless the
    environment already decides (docs/cli.md, Compilation cache).

    A program compiled once is then loaded by later processes instead of compiled again
    (the same executable, so the same numbers). The folder is
    ``$XDG_CACHE_HOME/uavmeta/jax`` (``~/.cache/uavmeta/jax`` where that is unset or
    relative); every program is kept, however short its compile (a command's eager
    set-up compiles many small ones), within `COMPILATION_CACHE_MAX_BYTES`.
    ``JAX_COMPILATION_CACHE_DIR`` set, even empty (which turns the cache off), wins
    (set to a file, it is turned off with one note on stderr); so does a folder that
    cannot be created (no cache). Returns the folder used, or None.
    Takes effect only before JAX's first compilation.
    """
    if "JAX_COMPILATION_CACHE_DIR" in os.environ:
        chosen = os.environ["JAX_COMPILATION_CACHE_DIR"]
        if chosen and os.path.exists(chosen) and not os.path.isdir(chosen):
            # JAX would warn at every compile; say it once, in our words, and go without
            print(
                f"note: JAX_COMPILATION_CACHE_DIR={chosen!r} is not a folder; "
                "compiling without the cache",
                file=sys.stderr,
            )
            os.environ["JAX_COMPILATION_CACHE_DIR"] = ""
            return None
        return chosen or None
    base = os.environ.get("XDG_CACHE_HOME", "")
    if not os.path.isabs(base):  # the XDG rule: a relative path is to be ignored
        base = os.path.join(os.path.expanduser("~"), ".cache")
    folder = os.path.join(base, "uavmeta", "jax")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError:
        return None
    if not os.access(folder, os.W_OK):
        return None
    os.environ["JAX_COMPILATION_CACHE_DIR"] = folder
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    os.environ.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(COMPILATION_CACHE_MAX_BYTES))
    return folder


def enable_compilation_cache() -> str | None:
    """Turn on the persistent compilation cache of the ``uavmeta`` command in this Python
    process (a script, a notebook), whether JAX is imported yet or has compiled already:
    programs compiled from now on are kept in the folder `compilation_cache` chooses,
    with its rules, and later sessions load them instead of compiling again. Returns
    the folder, or None where the environment turns the cache off or no folder can be
    made. A ``JAX_COMPILATION_CACHE_DIR`` set before JAX was imported is JAX's already,
    with JAX's own rules (docs/cli.md)."""
    folder = compilation_cache()
    if folder is not None:
        watch_compilation_cache()
    if folder is None or "jax" not in sys.modules:
        return folder  # JAX reads the environment when it is imported
    import jax

    if jax.config.jax_compilation_cache_dir:  # JAX has a folder already (its import's)
        return jax.config.jax_compilation_cache_dir
    # the environment as it is now (the variables set after JAX's import, by
    # `compilation_cache` or the user), JAX's own defaults where unset
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update(
        "jax_persistent_cache_min_compile_time_secs",
        float(os.environ.get("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")),
    )
    jax.config.update(
        "jax_compilation_cache_max_size",
        int(os.environ.get("JAX_COMPILATION_CACHE_MAX_SIZE", "-1")),
    )
    return folder


_DAMAGED_CACHE_ENTRY = re.compile(r"Error reading persistent compilation cache entry for '([^']+)'")


def remove_damaged_cache_entries(name: str, folder: str) -> list[str]:
    """Delete the compilation cache entries of program `name` in `folder`: the files
    ``NAME-cache``, ``NAME-<hash>-cache`` and their ``-atime`` twins. JAX writes an entry
    in place, not atomically, and never replaces one: an entry cut short by a full disk
    or ``ulimit -f`` made every later command warn and compile that program again. A
    program's other entries go too (a recompile), since JAX's warning names the program
    only. Returns the paths removed."""
    removed = []
    stem = glob.escape(os.path.join(folder, name))
    for pattern in (f"{stem}-cache", f"{stem}-*-cache", f"{stem}-atime", f"{stem}-*-atime"):
        for path in glob.glob(pattern):
            try:
                os.unlink(path)
            except OSError:
                continue  # another process removed it, or the folder is read-only
            removed.append(path)
    return removed


def watch_compilation_cache() -> None:
    """Repair the persistent compilation cache when JAX finds a damaged entry: its
    warning (``Error reading persistent compilation cache entry for 'jit_rollout': ...
    truncated stream``, at every command from then on) becomes one ``note:`` naming the
    folder, and the entry is deleted (`remove_damaged_cache_entries`), so the program's
    next compile writes it anew. Other warnings are shown as before. Idempotent."""
    shown = warnings.showwarning
    if getattr(shown, "uavmeta_cache_watch", False):
        return
    said: set[str] = set()

    def showwarning(message, category, filename, lineno, file=None, line=None):
        found = _DAMAGED_CACHE_ENTRY.search(str(message))
        folder = os.environ.get("JAX_COMPILATION_CACHE_DIR", "")
        if "jax" in sys.modules:  # the folder JAX writes to, where it was set in Python
            folder = sys.modules["jax"].config.jax_compilation_cache_dir or folder
        if found is None or not folder:
            return shown(message, category, filename, lineno, file, line)
        removed = remove_damaged_cache_entries(found.group(1), folder)
        if found.group(1) in said:
            return None  # one note per program, however many of its entries were damaged
        said.add(found.group(1))
        print(
            f"note: the compilation cache {folder!r} held a damaged entry for "
            f"{found.group(1)!r} (a write cut short by a full disk?); "
            + ("removed it, compiling again" if removed else "compiling again"),
            file=sys.stderr,
        )
        return None

    showwarning.uavmeta_cache_watch = True  # type: ignore[attr-defined]
    warnings.showwarning = showwarning


def _add_xla_flags(setting: str, flags: str) -> None:
    """Append `flags` to XLA_FLAGS unless XLA_FLAGS already mentions `setting` (a flag the
    user chose wins)."""
    current = os.environ.get("XLA_FLAGS", "")
    if setting not in current:
        os.environ["XLA_FLAGS"] = f"{current} {flags}".strip()
