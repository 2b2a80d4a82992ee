"""uavmeta: trajectories of cooperating drone base stations by multi-agent RL and meta-learning.

Reference implementation of Hu, Chen, Saad, Poor and Cui, "Distributed Multi-agent Meta
Learning for Trajectory Design in Wireless Drone Networks", IEEE JSAC 2021. The public
API is re-exported here; see README.md and docs/ for the layers.
"""

from uavmeta.config import Config, ConfigError, load_config

__version__ = "0.1.0"

__all__ = ["Config", "ConfigError", "__version__", "load_config"]
