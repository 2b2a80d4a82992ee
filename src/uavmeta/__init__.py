"""uavmeta: trajectories of cooperating drone base stations by multi-agent RL and meta-learning.

Reference implementation of Hu, Chen, Saad, Poor and Cui, "Distributed Multi-agent Meta
Learning for Trajectory Design in Wireless Drone Networks", IEEE JSAC 2021. The config
API (`Config`, `ConfigError`, `load_config`) is re-exported here, with
`enable_compilation_cache` (the command line's compilation cache, for a script or a
notebook); the rest lives in its
layer: `uavmeta.env` (the simulator's reset/step), `uavmeta.algos.train` (`make_train`,
`train_seeds`), `uavmeta.algos.base` (`Algorithm`), `uavmeta.meta`, `uavmeta.oracle`
(README.md and docs/ say which does what).
"""

from __future__ import annotations

import sys

if sys.platform == "win32":  # fcntl's locks, SIGHUP and the rest fail later, one by one
    raise ImportError(
        "uavmeta runs on Linux and macOS (it needs POSIX file locks and signals); on "
        "Windows, install and run it inside WSL"
    )

TYPE_CHECKING = False  # not `from typing`: that import alone costs 25 ms of start-up
if TYPE_CHECKING:
    from uavmeta.config import Config, ConfigError, load_config

__version__ = "0.1.0"

__all__ = ["Config", "ConfigError", "__version__", "enable_compilation_cache", "load_config"]

_FROM_CONFIG = ("Config", "ConfigError", "load_config")


def __getattr__(name: str):
    """``uavmeta.Config`` and the like, imported on first use: the ``uavmeta`` command
    installs its Ctrl-C handler on importing this package, before pydantic loads."""
    if name in _FROM_CONFIG:
        from uavmeta import config

        return getattr(config, name)
    if name == "enable_compilation_cache":
        from uavmeta._host import enable_compilation_cache

        return enable_compilation_cache
    raise AttributeError(f"module 'uavmeta' has no attribute {name!r}")


def __dir__() -> list[str]:
    """The module's names with the ones `__getattr__` imports on first use, so that
    ``dir(uavmeta)`` and a notebook's tab completion list them."""
    return sorted({*globals(), *__all__})
