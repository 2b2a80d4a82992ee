"""The pre-trained baseline: VD-RL trained on exactly the tasks of meta-training.

Meta-iteration i of a meta-training run uses the J tasks `training_tasks(key, i)` and
``(inner_steps + 1)`` experiences on each. The pre-trainer walks the same tasks in the
same order and spends the same number of experiences: for i = 0..M-1, for j = 0..J-1,
``inner_steps + 1`` ordinary VD-RL iterations (collect E episodes, one update with the
learner's own optimiser and step sizes, `uavmeta.algos.train.make_trainer`) on task
(i, j). So pre-training makes ``M J (inner_steps + 1)`` updates from the same initial
parameters as meta-training (``fold_in(key, 3)``); its final parameters are the
pre-trained initialisation. The step-size schedule counts VD-RL iterations, as in any
VD-RL run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial

import jax
import jax.numpy as jnp

__all__ = ["PreTrainer", "make_pretrainer", "updates_per_meta_iteration"]


def updates_per_meta_iteration(cfg) -> int:
    """VD-RL updates (= experiences) per meta-iteration: ``J (inner_steps + 1)``."""
    return cfg.meta.tasks * (cfg.meta.inner_steps + 1)


@dataclasses.dataclass(frozen=True)
class PreTrainer:
    """Pre-training of one run as two pure, jittable functions.

    - ``init(key) -> TrainState`` (`uavmeta.algos.train.TrainState`, iteration 0);
    - ``tasks(key, start, count)``: the training tasks, exactly those of
      `uavmeta.meta.maml.MetaTrainer.tasks`;
    - ``run(state, layout, tasks, limit=None) -> (state, metrics)``: the VD-RL updates of
      one meta-iteration per row of `tasks` [n, J]; `limit` counts meta-iterations as in
      `uavmeta.meta.maml.MetaTrainer`. metrics have leaves [n, U, ...], U =
      `updates_per_meta_iteration`, one entry per VD-RL update, as `make_trainer`'s, plus
      ``task_fingerprint`` [n, U] (the task that update trained on).
    """

    init: Callable
    run: Callable
    tasks: Callable
    iterations: int  # meta.meta_iterations
    updates_per_iteration: int  # J (inner_steps + 1)


def make_pretrainer(cfg, algo=None) -> PreTrainer:
    """Build the `PreTrainer` of config `cfg` (the meta-training run it mirrors; VD-RL
    with `uavmeta.meta.maml.learning_config`'s entropy bonus, as meta-training's)."""
    from uavmeta.algos.train import make_trainer
    from uavmeta.meta.maml import learning_config
    from uavmeta.meta.tasks import sample_training_tasks, task_fingerprint

    cfg = learning_config(cfg)
    mc = cfg.meta
    steps = mc.inner_steps + 1
    per = updates_per_meta_iteration(cfg)
    base = make_trainer(cfg, algo)

    def on_task(layout, st, task):
        world = (layout, task.pattern, task.env)
        st, m = make_trainer(cfg, algo, world=world).run(st, steps)
        m["task_fingerprint"] = jnp.broadcast_to(task_fingerprint(task), (steps,))
        return st, m

    def meta_iteration(layout, st, tasks):
        st, m = jax.lax.scan(partial(on_task, layout), st, tasks)
        return st, jax.tree.map(lambda x: x.reshape(per, *x.shape[2:]), m)

    def run(state, layout, tasks, limit=None):
        body = partial(meta_iteration, layout)
        if limit is not None:

            def body(carry, x, _inner=body):
                new, metrics = _inner(carry, x)
                keep = carry.iteration < limit * per
                return jax.tree.map(lambda a, b: jnp.where(keep, a, b), new, carry), metrics

        return jax.lax.scan(body, state, tasks)

    def tasks(key, start: int, count: int):
        return sample_training_tasks(cfg, key, start, count)

    return PreTrainer(
        init=base.init,
        run=run,
        tasks=tasks,
        iterations=int(mc.meta_iterations),
        updates_per_iteration=per,
    )
