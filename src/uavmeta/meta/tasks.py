"""The tasks of a meta-training run: one layout, tasks drawn from p(Z), disjoint streams.

A meta-training run is named by one integer seed. Its key ``jax.random.key(seed)``
fixes the layout exactly as an ordinary training seed does (``fold_in(key, 0)``, see
`uavmeta.algos.train`), so the run's world can be exported with ``uavmeta instance``.
Every task is a pure function of a *task key*:

- the pattern (``p_c, m_c, s_c`` per cluster) is ``sample_task(fold_in(task_key, 0))``;
- its realization is ``sample_realization(fold_in(task_key, 1), layout, pattern)``.

In ``fixed`` mode (the paper) a task *is* that one realization: every episode on it
replays it. In ``resample`` mode a task is the pattern: every episode draws a fresh
realization of it (`uavmeta.algos.train.episode_batch`); the stored realization then
only serves the oracle and fingerprints.

Task keys come from three streams of the run key that never meet:

- training task j of meta-iteration i: ``fold_in(fold_in(fold_in(key, 20), i), j)``;
- unseen task t of the adaptation study: ``fold_in(fold_in(key, 21), t)``;
- the VD-RL randomness of adaptation seed s on unseen task t:
  ``fold_in(fold_in(unseen_task_key(t), 2), s)``;
- (not tasks) meta-iteration i's episodes use ``fold_in(fold_in(key, 22), i)``, and the
  initial parameters ``fold_in(key, 3)`` as for a training seed.

Different fold-in paths give independent keys (threefry is a pseudo-random function), so
an unseen task coincides with a training task only with probability ~2^-64; the run
directories store every training task's key and fingerprint and the adaptation study
refuses to start if one of its tasks is among them (`check_unseen`).

One compiled sampler. XLA compiles the same float arithmetic a little differently in
different programs (measured: a realization's request times and delays differ in the
last bit between an eager evaluation, a jitted one and one fused into the training
loop). So the commands never sample tasks inside their training programs: the jitted
samplers `sample_run_layout`, `sample_training_tasks` and `sample_unseen_tasks` (one
compiled program per config) produce them, and meta-training, pre-training and the
tests receive the very same arrays.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from uavmeta._pytree import pytree_dataclass
from uavmeta.config import check_seed_value
from uavmeta.env.core import EnvParams, make_env_params
from uavmeta.scenario import (
    Layout,
    Realization,
    Task,
    sample_realization,
    sample_task,
)
from uavmeta.scenario.worlds import seed_layout

__all__ = [
    "ADAPT_STREAM",
    "TRAIN_STREAM",
    "UNSEEN_STREAM",
    "MetaTask",
    "check_unseen",
    "run_key",
    "run_layout",
    "sample_run_layout",
    "sample_training_tasks",
    "sample_unseen_tasks",
    "task_fingerprint",
    "task_from_key",
    "task_instance",
    "task_realization",
    "training_task_keys",
    "training_tasks",
    "unseen_task_keys",
    "unseen_tasks",
]

TRAIN_STREAM = 20
"""``fold_in`` index of the training-task stream of a run key."""
UNSEEN_STREAM = 21
"""``fold_in`` index of the unseen-task stream of a run key (adaptation study)."""
ADAPT_STREAM = 2
"""``fold_in`` index, under an unseen task's key, of its adaptation seeds' keys."""


@pytree_dataclass
class MetaTask:
    """One task of a run: its request pattern and one realization of it on the layout.

    Vmapped, every leaf gains a leading task axis [J, ...].
    """

    pattern: Task  # request pattern, leaves [C]
    env: EnvParams  # the realization drawn from the pattern, laid out for the env


def run_key(seed: int) -> jax.Array:
    """The typed PRNG key ``jax.random.key(seed)`` of a run; seed: an integer in
    0..2**32-1, else `ValueError`."""
    return jax.random.key(check_seed_value(seed))


def run_layout(key: jax.Array, cfg) -> Layout:
    """The layout of a run: the same as an ordinary training seed's (`seed_layout`)."""
    return seed_layout(key, cfg)


def task_realization(task_key: jax.Array, layout: Layout, cfg) -> tuple[Task, Realization]:
    """(pattern, realization) of a task key: ``sample_task(fold_in(task_key, 0))`` and
    ``sample_realization(fold_in(task_key, 1), layout, pattern)``. Vmappable."""
    pattern = sample_task(jax.random.fold_in(task_key, 0), cfg)
    real = sample_realization(jax.random.fold_in(task_key, 1), layout, pattern, cfg)
    return pattern, real


def task_from_key(task_key: jax.Array, layout: Layout, cfg) -> MetaTask:
    """The `MetaTask` of a task key (`task_realization`, laid out for the env)."""
    pattern, real = task_realization(task_key, layout, cfg)
    return MetaTask(pattern=pattern, env=make_env_params(layout, real, cfg))


def task_instance(task_key: jax.Array, layout: Layout, cfg):
    """The task's realization as an `uavmeta.scenario.instance.Instance` (for the oracle)."""
    from uavmeta.scenario.instance import instance_from_arrays

    _, real = task_realization(task_key, layout, cfg)
    return instance_from_arrays(layout=layout, realization=real, world=cfg.world)


def training_task_keys(key: jax.Array, iteration, n_tasks: int) -> jax.Array:
    """Keys [J] of the J training tasks of meta-iteration `iteration` (int or [] int32)."""
    k_i = jax.random.fold_in(jax.random.fold_in(key, TRAIN_STREAM), iteration)
    return jax.vmap(lambda j: jax.random.fold_in(k_i, j))(jnp.arange(n_tasks, dtype=jnp.uint32))


def training_tasks(key: jax.Array, layout: Layout, cfg, iteration, n_tasks: int) -> MetaTask:
    """The J tasks of meta-iteration `iteration`, a `MetaTask` with leaves [J, ...]."""
    keys = training_task_keys(key, iteration, n_tasks)
    return jax.vmap(task_from_key, in_axes=(0, None, None))(keys, layout, cfg)


def unseen_task_keys(key: jax.Array, n_tasks: int) -> jax.Array:
    """Keys [T] of the first `n_tasks` unseen tasks (the adaptation study's stream)."""
    k_u = jax.random.fold_in(key, UNSEEN_STREAM)
    return jax.vmap(lambda t: jax.random.fold_in(k_u, t))(jnp.arange(n_tasks, dtype=jnp.uint32))


def unseen_tasks(key: jax.Array, layout: Layout, cfg, n_tasks: int) -> MetaTask:
    """The first `n_tasks` unseen tasks, a `MetaTask` with leaves [T, ...]."""
    keys = unseen_task_keys(key, n_tasks)
    return jax.vmap(task_from_key, in_axes=(0, None, None))(keys, layout, cfg)


def task_fingerprint(task: MetaTask) -> jax.Array:
    """A number [] uint32 that tells tasks apart: a weighted sum, modulo 2^32, of the bit
    patterns (as float32) of the pattern and of the request times and delays of its
    realization. Integer sums are exact in any order, so the same task gives the same
    fingerprint in any compiled program; two different draws coincide with probability
    about 2^-32. Vmappable."""
    parts = (
        task.pattern.activity,
        task.pattern.peak,
        task.pattern.spread,
        task.env.request_time,
        task.env.delay,
    )
    total = jnp.zeros((), jnp.uint32)
    for k, x in enumerate(parts):
        bits = jax.lax.bitcast_convert_type(jnp.ravel(x).astype(jnp.float32), jnp.uint32)
        idx = jnp.arange(bits.size, dtype=jnp.uint32)
        weights = (idx * jnp.uint32(2654435761) + jnp.uint32(40503 * (2 * k + 1))) | 1
        total = total + jnp.sum(bits * weights, dtype=jnp.uint32)
    return total


def check_unseen(unseen_keys, unseen_prints, trained_keys, trained_prints) -> None:
    """Raise ValueError naming the first unseen task that appeared in training.

    unseen_keys [T, 2] uint32 (raw key data), unseen_prints [T] uint32; trained_keys
    [..., 2], trained_prints [...] (e.g. [M, J] from a run's ``tasks.npz``). A task counts as seen
    when its key or its fingerprint matches a training task's.
    """
    uk = np.asarray(unseen_keys, np.uint32).reshape(-1, 2)
    tk = np.asarray(trained_keys, np.uint32).reshape(-1, 2)
    seen_keys = {tuple(k) for k in tk.tolist()}
    seen_prints = set(np.asarray(trained_prints, np.uint32).ravel().tolist())
    prints = np.asarray(unseen_prints, np.uint32).ravel().tolist()
    for t, (k, fp) in enumerate(zip(uk.tolist(), prints, strict=True)):
        if tuple(k) in seen_keys or fp in seen_prints:
            raise ValueError(f"unseen task {t}: it was used in training (key {k})")


# ------------------------------------------------------------- the compiled samplers


@functools.lru_cache(maxsize=16)
def _layout_sampler(cfg):
    return jax.jit(lambda key_data: run_layout(jax.random.wrap_key_data(key_data), cfg))


@functools.lru_cache(maxsize=16)
def _task_samplers(cfg, n_tasks: int):
    def training(key_data, layout, iteration):
        return training_tasks(jax.random.wrap_key_data(key_data), layout, cfg, iteration, n_tasks)

    def unseen(key_data, layout):
        return unseen_tasks(jax.random.wrap_key_data(key_data), layout, cfg, n_tasks)

    return jax.jit(training), jax.jit(unseen)


def _key_data(key) -> jax.Array:
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return jnp.asarray(key, jnp.uint32)


def sample_run_layout(cfg, key) -> Layout:
    """The run's layout (`run_layout`) from the one compiled sampler (module docstring)."""
    return _layout_sampler(cfg)(_key_data(key))


def sample_training_tasks(cfg, key, start: int, count: int) -> MetaTask:
    """The ``meta.tasks`` training tasks of meta-iterations ``start .. start+count-1``
    (`training_tasks` on `sample_run_layout`) from the one compiled sampler: a
    `MetaTask` with leaves [count, J, ...]."""
    one = _task_samplers(cfg, cfg.meta.tasks)[0]
    kd = _key_data(key)
    layout = sample_run_layout(cfg, kd)
    batches = [one(kd, layout, np.int32(i)) for i in range(int(start), int(start) + int(count))]
    return jax.tree.map(lambda *x: jnp.stack(x), *batches)


def sample_unseen_tasks(cfg, key, n_tasks: int) -> MetaTask:
    """The first `n_tasks` unseen tasks (`unseen_tasks` on `sample_run_layout`) from the
    one compiled sampler, leaves [T, ...]."""
    kd = _key_data(key)
    return _task_samplers(cfg, int(n_tasks))[1](kd, sample_run_layout(cfg, kd))
