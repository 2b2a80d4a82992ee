"""Meta layer: MAML over tasks, the pre-trained baseline and adaptation to unseen tasks.

- `uavmeta.meta.tasks`: one layout per run, tasks from p(Z), disjoint key streams;
- `uavmeta.meta.maml`: one meta-iteration (inner VD-RL step, outer step), jitted, J
  tasks vmapped (`make_meta_trainer`);
- `uavmeta.meta.pretrain`: VD-RL on exactly the meta-training tasks (`make_pretrainer`);
- `uavmeta.meta.adapt`: VD-RL from an initialisation on unseen tasks, and the summary
  (`make_adapter`, `adaptation_summary`);
- `uavmeta.meta.runs`: the three as checkpointed, resumable run directories.

docs/meta.md describes the commands and the choices.
"""

from uavmeta.meta.adapt import adaptation_summary, make_adapter
from uavmeta.meta.maml import MetaState, MetaTrainer, make_meta_trainer, meta_objective
from uavmeta.meta.pretrain import make_pretrainer
from uavmeta.meta.tasks import MetaTask, training_tasks, unseen_tasks

__all__ = [
    "MetaState",
    "MetaTask",
    "MetaTrainer",
    "adaptation_summary",
    "make_adapter",
    "make_meta_trainer",
    "make_pretrainer",
    "meta_objective",
    "training_tasks",
    "unseen_tasks",
]
