"""Shared fixtures: small configs and random small worlds for any test module.

The generators themselves live in `_instances.py` (plain functions, importable from
subprocess scripts too); the fixtures here only wrap them.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

# A persistent compilation cache shared by the xdist workers and by the CLI subprocesses
# the tests start (they inherit the environment); set before anything imports JAX.
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR",
    str(Path(tempfile.gettempdir()) / f"uavmeta-test-jax-cache-{os.getuid()}"),
)

# Cache every program, not only those that compile for over a second (JAX's default): the
# workers and the subprocesses compile many of the same small ones.
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

from uavmeta._host import cpu_count, fast_compile  # noqa: E402  (imports no JAX)

# The suite's programs run for milliseconds and compile for seconds: compile them as
# `uavmeta reproduce --quick` does (numbers equal to rounding; every process of the suite,
# subprocesses included, inherits the setting, so bit-for-bit checks compare like with like).
fast_compile()

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import _instances  # noqa: E402
from uavmeta.config import load_config  # noqa: E402

TINY_WORLD = (
    "world.n_drones=2",
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=4",
)


@pytest.fixture(scope="session")
def paper_config():
    """The `paper` preset, unmodified."""
    return load_config("paper")


@pytest.fixture(scope="session")
def tiny_config():
    """The `paper` preset shrunk to N=2, C=3, 4 users per cluster, K=4 (fast to jit)."""
    return load_config("paper", TINY_WORLD)


@pytest.fixture
def make_instance():
    """Factory: ``make_instance(seed, n_drones=2, n_clusters=3, max_steps=4,
    users_per_cluster=3)`` -> a random small `Instance` with plans (see `_instances`)."""

    def make(
        seed: int,
        n_drones: int = 2,
        n_clusters: int = 3,
        max_steps: int = 4,
        users_per_cluster: int = 3,
    ):
        rng = np.random.default_rng(seed)
        return _instances.random_instance(rng, n_drones, n_clusters, max_steps, users_per_cluster)

    return make


# The files that take longest (their `--durations` summed), heaviest first. xdist's
# `--dist loadfile` hands files to the workers in collection order, so a heavy file left
# to the end keeps one worker busy while the other idles; collecting the heavy files
# first (longest-processing-time-first) lets the many small files fill in at the end.
# (addopts' --no-loadscope-reorder keeps this order: xdist's default sorts files by their
# number of tests, which put the few long tests of the subprocess files last.) Within a
# file the order is unchanged; a file not named here keeps its place after them.
HEAVY_FIRST = (
    "test_meta_runs.py",
    "test_runs_resume.py",
    "test_learn_losses.py",
    "test_ppo.py",
    "test_learn_runs.py",
    "test_meta_maml.py",
    "test_core_vs_reference.py",
    "test_decentral.py",
    "test_reproduce.py",
    "test_cli_sim.py",
    "test_fast_paths.py",
)


@pytest.hookimpl(optionalhook=True)  # a hook of pytest-xdist, absent under -p no:xdist
def pytest_xdist_auto_num_workers(config):
    """`-n auto`: one worker per CPU this process may use (`uavmeta._host.cpu_count`,
    as the command line counts them), not per core of the machine; the environment's
    PYTEST_XDIST_AUTO_NUM_WORKERS is left to xdist."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None
    return cpu_count()


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
