"""Scenario layer: layout, channel, tasks, realizations and instance files (pure functions)."""

from uavmeta.scenario.channel import (
    free_space_loss_db,
    link_rate,
    los_probability,
    sample_shadowing,
    user_rates,
)
from uavmeta.scenario.layout import Layout, cluster_slots, sample_layout
from uavmeta.scenario.tasks import Realization, Task, sample_realization, sample_task
from uavmeta.scenario.worlds import seed_world

__all__ = [
    "Layout",
    "Realization",
    "Task",
    "cluster_slots",
    "free_space_loss_db",
    "link_rate",
    "los_probability",
    "sample_layout",
    "sample_realization",
    "sample_shadowing",
    "sample_task",
    "seed_world",
    "user_rates",
]
