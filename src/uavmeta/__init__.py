"""uavmeta: trajectories of cooperating drone base stations by multi-agent RL and meta-learning.

Reference implementation of Hu, Chen, Saad, Poor and Cui, "Distributed Multi-agent Meta
Learning for Trajectory Design in Wireless Drone Networks", IEEE JSAC 2021. The public
API is re-exported here; see README.md and docs/ for the layers.
"""

from __future__ import annotations

TYPE_CHECKING = False  # not `from typing`: that import alone costs 25 ms of start-up
if TYPE_CHECKING:
    from uavmeta.config import Config, ConfigError, load_config

__version__ = "0.1.0"

__all__ = ["Config", "ConfigError", "__version__", "load_config"]

_FROM_CONFIG = ("Config", "ConfigError", "load_config")


def __getattr__(name: str):
    """``uavmeta.Config`` and the like, imported on first use: the ``uavmeta`` command
    installs its Ctrl-C handler on importing this package, before pydantic loads."""
    if name in _FROM_CONFIG:
        from uavmeta import config

        return getattr(config, name)
    raise AttributeError(f"module 'uavmeta' has no attribute {name!r}")
