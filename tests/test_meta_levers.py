"""benchmarks/meta_levers.py shares a run between rows only where the commands agree."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
# A plain import: the script is part of the repository, so failing to import it is a bug,
# not a reason to skip.
import meta_levers  # noqa: E402


def _all_commands(out=Path("runs")):
    return {
        name: meta_levers.lever_commands(lever, out, ["--unseen-tasks", "10"])
        for name, lever in meta_levers.LEVERS.items()
    }


def test_one_directory_is_one_command():
    seen: dict[Path, list[str]] = {}
    for cmds in _all_commands().values():
        for run, argv in cmds.values():
            assert seen.setdefault(run, argv) == argv, f"{run} names two commands"


def test_rows_share_what_they_may():
    c = _all_commands()
    default = c[meta_levers.DEFAULT]
    only_adapt = c["bonus 0.03 in adaptation only"]
    bonus = c["bonus 0.03"]
    alpha = c["bonus 0.03, alpha_a 1"]
    # the adaptation-only row adapts the default initialisations
    assert only_adapt["meta"][0] == default["meta"][0]
    assert only_adapt["adapt-meta"][0] != default["adapt-meta"][0]
    # pre-training never reads MAML's step size: one pre-training run for both rows
    assert alpha["pre"][0] == bonus["pre"][0] and alpha["meta"][0] != bonus["meta"][0]
    # random initialisation with the same adaptation bonus is one study
    assert alpha["adapt-random"][0] == bonus["adapt-random"][0] == only_adapt["adapt-random"][0]
    # a bonus in training only: the adaptation turns it off, as the default's random does
    train_only = c["bonus 0.03 in meta- and pre-training only"]
    assert train_only["adapt-random"][0] == default["adapt-random"][0]
    assert "train.entropy_coef=0" in train_only["adapt-meta"][1]
