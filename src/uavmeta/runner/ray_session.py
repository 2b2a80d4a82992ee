"""Connecting to Ray, shared by the sweeps and the decentralised learners.

Ray is an optional dependency (``pip install -e .[ray]``); nothing here imports it at
module level, so the rest of the package works without it.

Two ways to run:

- no address: a local Ray instance is started for the command (``num_cpus=2``, no
  dashboard) and stopped when it ends. It is kept on the loopback interface: Ray would
  otherwise register the machine's first network address and talk to itself through it.
- an address (``HOST:PORT`` of a running head, or ``auto``; without one, Ray's own
  ``RAY_ADDRESS`` variable when it is set, as in a Ray Job's entrypoint): the command joins that
  cluster as a driver and leaves it running when it ends. A head on this machine's
  loopback (``127.0.0.1:PORT``, started with ``--node-ip-address=127.0.0.1``) is joined
  through loopback too, with token authentication when ``~/.ray/auth_token`` exists (as
  ``ray start --head`` decides); elsewhere set Ray's ``RAY_AUTH_MODE=token`` (and
  ``RAY_AUTH_TOKEN_PATH``) for a cluster that uses tokens.

Workers import the same uavmeta as the driver: the driver's source folder goes first on
their ``PYTHONPATH`` (a cluster whose nodes lack it falls back to the installed
package), and the ``JAX_*``/``XLA_*`` variables of the driver travel with them, so a
shared ``JAX_COMPILATION_CACHE_DIR`` or ``JAX_ENABLE_X64=1`` holds in every worker.
"""

from __future__ import annotations

import contextlib
import os
import pickle
from collections.abc import Iterator
from pathlib import Path

__all__ = [
    "RayUnavailable",
    "check_address",
    "ray_session",
    "resolve_address",
    "serialized_size",
    "worker_env",
]

LOCAL_NUM_CPUS = 2
"""CPUs of the local instance a command starts when no address is given."""

CONNECT_TIMEOUT_S = 5.0
"""Seconds `check_address` waits for a cluster's head to accept a connection."""


class RayUnavailable(RuntimeError):
    """Ray is not installed, or the cluster at the given address cannot be reached
    (one-line message)."""


def worker_env() -> dict[str, str]:
    """Environment variables every Ray worker gets: ``PYTHONPATH`` with the driver's
    uavmeta source folder first, and the driver's ``JAX_*`` and ``XLA_*`` variables."""
    import uavmeta

    src = str(Path(uavmeta.__file__).resolve().parents[1])
    paths = [src] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    env = {"PYTHONPATH": os.pathsep.join(dict.fromkeys(paths))}
    for name, value in os.environ.items():
        if name.startswith(("JAX_", "XLA_")):
            env[name] = value
    return env


def resolve_address(address: str | None) -> tuple[str | None, str]:
    """The cluster a command joins and where it was named: `address` (``--address``)
    when given, else Ray's ``RAY_ADDRESS`` variable when set and not empty, else
    ``(None, "--address")``, a local instance. Ray's ``ray.init`` reads ``RAY_ADDRESS``
    by itself, and refuses a local instance's ``num_cpus`` when it is set."""
    if address is not None:
        return address, "--address"
    if named := os.environ.get("RAY_ADDRESS"):
        return named, "RAY_ADDRESS"
    return None, "--address"


def check_address(address: str | None, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """Raise `RayUnavailable` (one line naming ``--address``, or ``RAY_ADDRESS`` when
    `address` is None and that names the cluster, and the value) unless the head at the
    address (``HOST:PORT`` or ``ray://HOST:PORT``) accepts a TCP connection within
    `timeout` seconds, or when it is not of that form. No address, ``auto`` and
    ``local`` are left to Ray. ``ray.init`` has no timeout of its own: given a port
    where nothing listens it retries for minutes, deaf to SIGTERM."""
    import socket

    address, flag = resolve_address(address)
    if address is None or address in ("auto", "local"):  # Ray's own words: left to Ray
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        # Ray would fail on it only after the command has started writing
        raise RayUnavailable(
            f"{flag} {address!r}: expected HOST:PORT of a Ray head (or ray://HOST:PORT, "
            "auto or local)"
        )
    host = host.strip("[]")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as err:  # refused, unknown host, timed out, no route
        if isinstance(err, TimeoutError):
            why = f"no answer within {timeout:g} s"
        else:
            why = err.strerror or str(err)
        raise RayUnavailable(
            f"{flag} {address!r}: cannot reach a Ray head there ({why}); start one "
            "with `ray start --head` or check HOST:PORT"
        ) from None


def _is_loopback(address: str) -> bool:
    host = address.removeprefix("ray://").rsplit(":", 1)[0].strip("[]")
    return host in ("localhost", "::1") or host.startswith("127.")


@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int = LOCAL_NUM_CPUS) -> Iterator:
    """Yield the `ray` module, connected: to a new local instance when `address` is None
    and ``RAY_ADDRESS`` is not set (stopped on exit), else to the cluster at the address
    (`resolve_address`; left running on exit). Inside an already connected process (a
    test, a notebook) the connection is reused and left open. Raises `RayUnavailable`
    when Ray is missing or the address does not answer."""
    check_address(address)  # named as given: --address, or RAY_ADDRESS
    address, flag = resolve_address(address)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address is None or _is_loopback(address):
        # Resolve "this node" to 127.0.0.1 rather than the first network interface, so
        # that a local instance never leaves loopback and a driver finds a head bound to
        # 127.0.0.1. Ray reads it when it is imported.
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    if address is not None and _is_loopback(address) and "RAY_AUTH_MODE" not in os.environ:
        # `ray start --head` turns token authentication on when ~/.ray/auth_token exists
        # (a local instance creates it), but a driver given an address does not follow;
        # for a head on this machine, follow what the head did.
        if (Path.home() / ".ray" / "auth_token").is_file():
            os.environ["RAY_AUTH_MODE"] = "token"
    try:
        import ray
    except ModuleNotFoundError:
        raise RayUnavailable(
            "ray is not installed; install the extra: pip install -e '.[ray]'"
        ) from None
    if ray.is_initialized():
        yield ray
        return
    import logging

    options = {
        "runtime_env": {"env_vars": worker_env()},
        "log_to_driver": False,
        "logging_level": logging.ERROR,
    }
    import signal
    import threading
    import warnings

    main = threading.current_thread() is threading.main_thread()
    before = signal.getsignal(signal.SIGTERM) if main else None
    try:
        with warnings.catch_warnings():
            # Ray starts its processes by fork + exec, which JAX's fork warning cannot
            # tell from a bare fork; nothing of JAX runs in the child.
            warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
            if address is None:
                ray.init(num_cpus=num_cpus, include_dashboard=False, **options)
            else:
                ray.init(address=address, **options)
    except (ConnectionError, ValueError, RuntimeError) as err:
        ray.shutdown()
        where = "a local Ray instance" if address is None else f"the Ray cluster at {address!r}"
        text = " ".join(str(err).split())[:200]
        raise RayUnavailable(f"{flag}: cannot connect to {where} ({text})") from None
    except BaseException:  # a stop while Ray starts: stop what it started so far
        ray.shutdown()
        raise
    finally:
        # ray.init installs its own SIGTERM handler (sys.exit); a command's handler
        # that shuts Ray down and says how to continue (`loop.stop_raises`) wins.
        if getattr(before, "keep_over_ray_init", False):
            signal.signal(signal.SIGTERM, before)
    try:
        yield ray
    finally:
        ray.shutdown()


def serialized_size(obj) -> int:
    """Bytes of `obj` serialized as Ray serializes task arguments and results: pickle
    protocol 5 with numpy buffers out of band (in-band bytes + buffer bytes). Ray's own
    framing (tens of bytes per object) is not counted."""
    buffers: list[pickle.PickleBuffer] = []
    data = pickle.dumps(obj, protocol=5, buffer_callback=buffers.append)
    return len(data) + sum(b.raw().nbytes for b in buffers)
