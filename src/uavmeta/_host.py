"""XLA's host settings, made before XLA starts: the host device count, the fast-compile
flags and the persistent compilation cache; and what the host allows this process: its
CPUs (`cpu_count`) and the memory it may still allocate (`memory_left`). No JAX import
here, so that the command line can call it first and `uavmeta --help` stays free of JAX."""

from __future__ import annotations

import errno
import functools
import glob
import os
import re
import sys
import warnings

__all__ = [
    "COMPILATION_CACHE_MAX_BYTES",
    "FAST_COMPILE_XLA_FLAGS",
    "XLA_DEVICE_ADDRESS_SPACE",
    "XLA_START_ADDRESS_SPACE",
    "MemoryLeft",
    "compilation_cache",
    "cpu_count",
    "cpu_info",
    "gib_text",
    "remove_damaged_cache_entries",
    "say_cache_off",
    "watch_compilation_cache",
    "fast_compile",
    "host_devices",
    "memory_left",
    "memory_limits",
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


XLA_START_ADDRESS_SPACE = 584 * 2**20
"""Bytes of address space (virtual memory) JAX's CPU backend takes when it starts, beyond
what the process holds before, less `XLA_DEVICE_ADDRESS_SPACE` per host device; counted
only against ``ulimit -v``. Fitted to the smallest limit under which a tiny ``uavmeta
train`` runs on a 2-core machine with 2 devices: 1.875 GiB runs, 1.81 GiB fails (the
process at 0.75 GiB when it checks, then XLA, then the run's 0.5 GiB allowance; 2026-12-22).
Most of what XLA reserves at start (1.0 GiB there) is glibc's per-thread malloc arenas,
which give way under a limit, so the fit is below the reservation."""

XLA_DEVICE_ADDRESS_SPACE = 16 * 2**20
"""Bytes of address space XLA's CPU backend takes at start per host device (its threads):
measured 1.01, 1.10 and 1.48 GiB with 2, 8 and 32 devices (2026-12-22)."""


class MemoryLeft(int):
    """Bytes this process may still allocate (an int, >= 0), with what bounds it.

    `limit` names that bound in words for a message (``MemAvailable of /proc/meminfo``,
    a cgroup's files, ``ulimit -v ...``), None where nothing was readable (the int is
    then 0: unknown). `address_space` is ``(limit, taken, xla)`` in bytes where
    ``ulimit -v`` bounds it: RLIMIT_AS, the process's VmSize, and what XLA is still
    expected to take to start (0 once it has); None otherwise.
    """

    limit: str | None
    address_space: tuple[int, int, int] | None

    def __new__(cls, n: int, limit: str | None = None, address_space=None):
        self = super().__new__(cls, max(0, int(n)))
        self.limit = limit
        self.address_space = address_space
        return self


def gib_text(n: float) -> str:
    """`n` bytes as ``1.51 GiB``, as the memory check's messages write them."""
    return f"{n / 2**30:.2f} GiB"


def _read(root: str, path: str) -> str | None:
    """The stripped text of `path` under `root`, None where it cannot be read."""
    try:
        with open(os.path.join(root, path.lstrip("/")), encoding="ascii") as f:
            return f.read().strip()
    except (OSError, UnicodeError):
        return None


def _cgroup_paths(root: str) -> tuple[str | None, str | None]:
    """(cgroup v2 path, cgroup v1 memory controller's path) of this process, from
    ``/proc/self/cgroup`` (``0::/a/b``; ``4:memory:/a/b``), None where absent."""
    v2 = v1 = None
    for line in (_read(root, "/proc/self/cgroup") or "").splitlines():
        hier, _, rest = line.partition(":")
        controllers, _, path = rest.partition(":")
        if hier == "0" and not controllers:
            v2 = path
        elif "memory" in controllers.split(","):
            v1 = path
    return v2, v1


def _levels(base: str, path: str | None) -> list[str]:
    """`base`, then each folder of `path` under it down to the process's own cgroup:
    without a cgroup namespace (a Slurm job) the job's limit is on one of these, with
    one (a container) the process sees its own cgroup at `base`."""
    out = [base]
    for part in (path or "").strip("/").split("/"):
        if part and part not in (".", ".."):
            out.append(f"{out[-1]}/{part}")
    return out


def _stat_value(text: str | None, key: str) -> int:
    """The value of `key` in a cgroup ``memory.stat`` file's text (``key value`` lines),
    0 where the file or the key is missing or malformed."""
    for line in (text or "").splitlines():
        name, _, value = line.partition(" ")
        if name == key:
            try:
                return int(value)
            except ValueError:
                return 0
    return 0


def _cgroup_left(
    root: str, base: str, path: str | None, max_file: str, used_file: str, reclaimable: str
):
    """MemoryLeft of each level of `_levels` with a limit: `max_file` less `used_file`,
    less the page cache the kernel gives back under pressure (`reclaimable` of the
    level's ``memory.stat``, its inactive file pages: what ``docker stats`` and the
    kubelet leave out of a container's use). The usage files count that cache, so a job
    that has read a few GB of data would otherwise be refused a run that fits. Each level
    is a bound, since an ancestor's usage counts its descendants'."""
    found = []
    for level in _levels(base, path):
        limit, used = _read(root, f"{level}/{max_file}"), _read(root, f"{level}/{used_file}")
        if limit is None or used is None or limit == "max":
            continue
        try:
            limit_b, used_b = int(limit), int(used)
        except ValueError:
            continue
        if limit_b >= 2**62:  # cgroup v1 writes "no limit" as a page-rounded 2^63 - 1
            continue
        cache = min(_stat_value(_read(root, f"{level}/memory.stat"), reclaimable), used_b)
        source = f"the cgroup {level}: {max_file} less {used_file}"
        found.append(MemoryLeft(limit_b - used_b + cache, f"{source} less {reclaimable}"))
    return found


def _host_device_count() -> int:
    """Host devices XLA will make: XLA_FLAGS' count, else 1 (XLA's default)."""
    found = re.search(
        r"--xla_force_host_platform_device_count=(\d+)", os.environ.get("XLA_FLAGS", "")
    )
    return int(found.group(1)) if found else 1


def _xla_started() -> bool:
    """Whether JAX has started a backend in this process (read without importing JAX;
    False where the private registry is not where JAX 0.4-0.10 keeps it)."""
    bridge = sys.modules.get("jax._src.xla_bridge")
    return bool(getattr(bridge, "_backends", None))


def _address_space_left(root: str, xla_started: bool | None) -> MemoryLeft | None:
    """RLIMIT_AS (``ulimit -v``) less the process's VmSize (``/proc/self/status``) and,
    before JAX has started a backend, what XLA takes to start; None where there is no
    limit or the process's size cannot be read (macOS: its /proc is absent)."""
    try:
        import resource
    except ImportError:  # Windows
        return None
    limit = resource.getrlimit(resource.RLIMIT_AS)[0]
    if limit == resource.RLIM_INFINITY or limit < 0:
        return None
    taken = None
    for line in (_read(root, "/proc/self/status") or "").splitlines():
        if line.startswith("VmSize:"):
            try:
                taken = int(line.split()[1]) * 1024  # kB
            except (IndexError, ValueError):
                pass
    if taken is None:
        return None
    if xla_started is None:
        xla_started = _xla_started()
    xla = 0
    if not xla_started:
        xla = XLA_START_ADDRESS_SPACE + XLA_DEVICE_ADDRESS_SPACE * _host_device_count()
    to_start = f" and {gib_text(xla)} for XLA to start" if xla else ""
    return MemoryLeft(
        limit - taken - xla,
        f"ulimit -v: {gib_text(limit)} of address space, "
        f"less the {gib_text(taken)} taken{to_start}",
        (limit, taken, xla),
    )


def memory_limits(root: str = "/", xla_started: bool | None = None) -> list[MemoryLeft]:
    """Every bound on what this process may still allocate that the host lets it read,
    in bytes (`MemoryLeft`, each naming its source), under `root` (``/``; a fake tree in
    tests):

    - MemAvailable of ``/proc/meminfo`` (on the real root where that is unreadable, the
      free pages of `os.sysconf`, where the system has them);
    - cgroup v2: ``memory.max`` less ``memory.current`` of ``/sys/fs/cgroup`` and of each
      folder down to the process's cgroup (``/proc/self/cgroup``), where not ``max``;
    - cgroup v1: ``memory.limit_in_bytes`` less ``memory.usage_in_bytes`` likewise under
      ``/sys/fs/cgroup/memory``, where not unlimited;
    - ``ulimit -v`` (RLIMIT_AS, `resource.getrlimit`) less the process's VmSize and, until
      JAX has started (`xla_started`, None: look), `XLA_START_ADDRESS_SPACE` and
      `XLA_DEVICE_ADDRESS_SPACE` per host device. JAX reserves far more address space
      than it uses, so this is a bound only where a limit is set.

    Empty where none is readable (macOS has none of these files and no free page count).
    """
    found = []
    for line in (_read(root, "/proc/meminfo") or "").splitlines():
        if line.startswith("MemAvailable:"):
            try:
                found.append(
                    MemoryLeft(int(line.split()[1]) * 1024, "MemAvailable of /proc/meminfo")
                )
            except (IndexError, ValueError):
                pass
            break
    if not found and root == "/":
        try:
            pages = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
            found.append(MemoryLeft(pages, "the free pages (os.sysconf)"))
        except (ValueError, OSError, AttributeError):
            pass
    v2, v1 = _cgroup_paths(root)
    found += _cgroup_left(
        root, "/sys/fs/cgroup", v2, "memory.max", "memory.current", "inactive_file"
    )
    found += _cgroup_left(
        root,
        "/sys/fs/cgroup/memory",
        v1,
        "memory.limit_in_bytes",
        "memory.usage_in_bytes",
        "total_inactive_file",  # v1's memory.stat gives the level and, total_, its subtree
    )
    space = _address_space_left(root, xla_started)
    if space is not None:
        found.append(space)
    return found


def memory_left(root: str = "/", xla_started: bool | None = None) -> MemoryLeft:
    """Bytes this process may still allocate: the tightest of `memory_limits` (its
    `limit` names which), or 0 with no `limit` where none is readable."""
    return min(memory_limits(root, xla_started), default=MemoryLeft(0))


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


_cache_off: list[str] = []  # why the cache is off, until `say_cache_off` says it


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
            _cache_off[:] = [
                f"note: JAX_COMPILATION_CACHE_DIR={chosen!r} is not a folder; "
                "compiling without the cache"
            ]
            os.environ["JAX_COMPILATION_CACHE_DIR"] = ""
            return None
        return chosen or None
    base = os.environ.get("XDG_CACHE_HOME", "")
    if not os.path.isabs(base):  # the XDG rule: a relative path is to be ignored
        home = os.path.expanduser("~")
        if not os.path.isdir(home):  # HOME=/nonexistent (a service account, a batch job)
            return _no_cache(f"the home folder {home!r} does not exist")
        base = os.path.join(home, ".cache")
    folder = os.path.join(base, "uavmeta", "jax")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as err:
        return _no_cache(f"{folder!r} cannot be made ({err.strerror or err})")
    if not os.access(folder, os.W_OK):
        return _no_cache(f"{folder!r} is not writable")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = folder
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    os.environ.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(COMPILATION_CACHE_MAX_BYTES))
    return folder


def _no_cache(why: str) -> None:
    """Keep why the default compilation cache is off, for `say_cache_off`."""
    _cache_off[:] = [
        f"note: no compilation cache: {why}; JAX_COMPILATION_CACHE_DIR=DIR names a folder "
        "(empty: no cache, and no note)"
    ]


def say_cache_off() -> None:
    """Say once, on stderr, why the compilation cache is off, where `compilation_cache`
    found it so (no default folder could be made, or ``JAX_COMPILATION_CACHE_DIR`` names
    a file): each command then compiles every program, several
    times slower than loading it. The command line calls it for the commands that
    compute (not for help, ``--version``, ``config`` or ``docs``); a notebook's
    `enable_compilation_cache` at once."""
    if _cache_off:
        print(_cache_off.pop(), file=sys.stderr)


def enable_compilation_cache() -> str | None:
    """Turn on the persistent compilation cache of the ``uavmeta`` command in this Python
    process (a script, a notebook), whether JAX is imported yet or has compiled already:
    programs compiled from now on are kept in the folder `compilation_cache` chooses,
    with its rules, and later sessions load them instead of compiling again. Returns
    the folder, or None where the environment turns the cache off or no folder can be
    made. A ``JAX_COMPILATION_CACHE_DIR`` set before JAX was imported is JAX's already,
    with JAX's own rules (docs/cli.md)."""
    folder = compilation_cache()
    say_cache_off()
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


_CACHE_ENTRY_ERROR = re.compile(
    r"Error (reading|writing) persistent compilation cache entry for '([^']+)': (.*)", re.S
)
_CUT_SHORT = {
    # reading: the entry's bytes end too soon (zlib, zstandard)
    "reading": re.compile(r"truncated|incomplete|decompress|zstd|unexpected end", re.I),
    # writing: the file could not grow, so what is there is cut short
    "writing": re.compile(
        "|".join(
            rf"\[Errno {code}\]|{re.escape(os.strerror(code))}"
            for code in (getattr(errno, n, None) for n in ("EFBIG", "ENOSPC", "EDQUOT"))
            if code is not None
        ),
        re.I,
    ),
}
"""The causes, in JAX's cache warnings, that leave an entry cut short; any other (a lock
that timed out, an access-time file missing) says nothing about the entry, which is
kept, and the warning is shown as JAX gives it."""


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
    """Repair the persistent compilation cache when JAX finds a damaged entry, or fails
    to write one: its warning (``Error reading persistent compilation cache entry for
    'jit_rollout': ... truncated stream``, at every command from then on; ``Error writing
    ... File too large``, which leaves the entry cut short) becomes one ``note:`` per
    program naming the folder, and the entries are deleted
    (`remove_damaged_cache_entries`), so the program's next compile writes them anew.
    Other warnings are shown as before, and this never raises. Idempotent."""
    shown = warnings.showwarning
    if getattr(shown, "uavmeta_cache_watch", False):
        return
    said: set[str] = set()

    def showwarning(message, category, filename, lineno, file=None, line=None):
        found = _CACHE_ENTRY_ERROR.search(str(message))
        if found is not None and not _CUT_SHORT[found.group(1)].search(found.group(3)):
            found = None  # the entry is not cut short: JAX's own warning, as it is
        folder = _cache_folder() if found is not None else ""
        if not folder:  # any other warning, also one JAX gives during its own import
            return shown(message, category, filename, lineno, file, line)
        action, name, cause = found.groups()
        removed = remove_damaged_cache_entries(name, folder)
        if name in said:
            return None  # one note per program, however many of its entries were damaged
        said.add(name)
        if action == "reading":
            what, then = "held a damaged entry", "compiling again"
        else:
            what, then = "could not take an entry", "the next command compiles it again"
        cause = " ".join(cause.split())[:120]
        print(
            f"note: the compilation cache {folder!r} {what} for {name!r} ({cause}); "
            + ("removed it; " if removed else "")
            + then,
            file=sys.stderr,
        )
        return None

    showwarning.uavmeta_cache_watch = True  # type: ignore[attr-defined]
    warnings.showwarning = showwarning
    # JAX names the program, not the entry: a second entry of a program gives the same
    # text from the same line, which the default filter would drop before it is seen
    warnings.filterwarnings(
        "always", message="Error (reading|writing) persistent compilation cache entry"
    )


def _cache_folder() -> str:
    """The folder JAX writes its compilation cache to: JAX's setting where JAX is imported
    (and done importing) and has one, else the environment's; "" for none."""
    config = getattr(sys.modules.get("jax"), "config", None)
    folder = getattr(config, "jax_compilation_cache_dir", None) if config is not None else None
    return folder or os.environ.get("JAX_COMPILATION_CACHE_DIR", "")


def _add_xla_flags(setting: str, flags: str) -> None:
    """Append `flags` to XLA_FLAGS unless XLA_FLAGS already mentions `setting` (a flag the
    user chose wins)."""
    current = os.environ.get("XLA_FLAGS", "")
    if setting not in current:
        os.environ["XLA_FLAGS"] = f"{current} {flags}".strip()
