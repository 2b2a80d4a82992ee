"""The world of a seed: which part of a seed's key draws which part of the world.

A world (docs/model.md section 1.3) is one layout, one task and one realization. Seed
``s`` draws them from ``key = jax.random.key(s)``: the layout from
``fold_in(key, LAYOUT_STREAM)``, the task from ``fold_in(key, TASK_STREAM)`` and the
fixed realization from ``fold_in(key, REALIZATION_STREAM)``. Instance files, training
seeds, meta-training runs and the PettingZoo environment all take their worlds from
here, so one seed names one world in every command.
"""

from __future__ import annotations

import jax

from uavmeta.scenario.layout import Layout, sample_layout
from uavmeta.scenario.tasks import Realization, Task, sample_realization, sample_task

LAYOUT_STREAM = 0
TASK_STREAM = 1
REALIZATION_STREAM = 2


def seed_layout(key: jax.Array, cfg) -> Layout:
    """The layout of a seed's `key` (a typed PRNG key); leaves as `sample_layout`."""
    return sample_layout(jax.random.fold_in(key, LAYOUT_STREAM), cfg.world)


def seed_task(key: jax.Array, cfg) -> Task:
    """The task (request pattern, leaves [C]) of a seed's `key`."""
    return sample_task(jax.random.fold_in(key, TASK_STREAM), cfg)


def seed_realization(key: jax.Array, layout: Layout, task: Task, cfg) -> Realization:
    """The fixed realization of a seed's `key` on its `layout` and `task`; leaves [U] and
    [U, N] as `sample_realization`."""
    return sample_realization(jax.random.fold_in(key, REALIZATION_STREAM), layout, task, cfg)


def seed_world(key: jax.Array, cfg) -> tuple[Layout, Task, Realization]:
    """``(layout, task, realization)`` of a seed's `key`: the three draws above. Jittable
    and vmappable over keys."""
    layout = seed_layout(key, cfg)
    task = seed_task(key, cfg)
    return layout, task, seed_realization(key, layout, task, cfg)
