"""meta.entropy_coef: the bonus of meta- and pre-training, never of the adaptation."""

from __future__ import annotations

import pytest

from uavmeta import load_config
from uavmeta.config import ConfigError
from uavmeta.meta.maml import learning_config


class _Built(Exception):
    """Raised by a stand-in builder to stop once it has seen its config."""


def test_learning_config_replaces_only_the_bonus():
    cfg = load_config("paper", ["meta.entropy_coef=0.1"])
    got = learning_config(cfg)
    assert got.train.entropy_coef == 0.1
    assert cfg.train.entropy_coef == 0.0  # the run's own config, which adapt reads
    assert got.model_copy(update={"train": cfg.train}) == cfg
    plain = load_config("paper", ["train.entropy_coef=0.03"])
    assert learning_config(plain) is plain  # unset: train's bonus everywhere


def test_meta_training_and_pretraining_build_with_the_meta_bonus(monkeypatch):
    import uavmeta.algos.train as train_mod
    import uavmeta.meta.maml as maml
    from uavmeta.meta.pretrain import make_pretrainer

    seen = []

    def stop(algorithm, cfg, spec=None, *rest, **kw):
        seen.append(cfg.train.entropy_coef)
        raise _Built

    cfg = load_config("paper", ["meta.entropy_coef=0.3"])
    monkeypatch.setattr(maml, "bound_loss", stop)
    with pytest.raises(_Built):
        maml.make_meta_trainer(cfg)
    monkeypatch.setattr(train_mod, "make_trainer", lambda cfg, *a, **kw: stop(None, cfg))
    with pytest.raises(_Built):
        make_pretrainer(cfg)
    assert seen == [0.3, 0.3]


@pytest.mark.parametrize("value", ["-0.1", "nan", "11"])
def test_a_bad_meta_bonus_is_refused_by_name(value):
    with pytest.raises(ConfigError, match="meta.entropy_coef"):
        load_config("paper", [f"meta.entropy_coef={value}"])
