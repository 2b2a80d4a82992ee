"""`uavmeta.env.plans` as a library: random feasible plans are replayed as written, and
an unknown engine is refused (the CLI tests run both engines on files)."""

from __future__ import annotations

import numpy as np
import pytest

from uavmeta import load_config
from uavmeta.env.plans import random_feasible_plans, simulate_instance
from uavmeta.scenario.instance import generate_instance


@pytest.fixture(scope="module")
def small_instance():
    cfg = load_config(
        "paper",
        ["world.n_drones=3", "world.n_clusters=4", "world.users_per_cluster=5"],
    )
    return generate_instance(cfg, 3)


def test_random_feasible_plans_are_reproducible_and_flown_as_written(small_instance):
    plans = random_feasible_plans(small_instance, np.random.default_rng(5), 4)
    again = random_feasible_plans(small_instance, np.random.default_rng(5), 4)
    assert plans == again and len(plans) == 4
    assert all(len(p) == small_instance.n_drones for p in plans)
    assert len(set(plans)) > 1  # four draws of the heuristic are not all one plan
    for plan in plans:
        out = simulate_instance(small_instance.with_plans(plan), "reference")
        assert tuple(tuple(v["cluster"] for v in d["visits"]) for d in out["drones"]) == plan


def test_no_plans_keeps_every_drone_home_and_unknown_engine_is_refused(small_instance):
    out = simulate_instance(small_instance, "reference")
    assert out["G"] == 0.0 and all(d["visits"] == [] for d in out["drones"])
    with pytest.raises(ValueError, match="engine: unknown engine 'fortran'"):
        simulate_instance(small_instance, "fortran")
