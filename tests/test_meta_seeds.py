"""benchmarks/meta_seeds.py: one directory per meta-training seed, and the pooled row."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
# A plain import: the script is part of the repository, so failing to import it is a bug,
# not a reason to skip.
import meta_seeds  # noqa: E402


def test_each_seed_has_its_own_runs_and_random_takes_its_config():
    a = meta_seeds.seed_commands(0, Path("runs"), ["--unseen-tasks", "20"])
    b = meta_seeds.seed_commands(1, Path("runs"), ["--unseen-tasks", "20"])
    assert not {d for d, _ in a.values()} & {d for d, _ in b.values()}
    assert b["meta"][1][-2:] == ["--seed", "1"]
    assert b["adapt-random"][1][:5] == ["adapt", "--init", "random", "--like", str(b["meta"][0])]
    assert b["pre"][1] == ["pretrain", "--meta", str(b["meta"][0])]
    assert all(argv[-2:] == ["--unseen-tasks", "20"] for k, (_, argv) in b.items() if "adapt" in k)


def _study(rng, level: float) -> dict:
    from uavmeta.meta.adapt import adaptation_summary

    t = np.linspace(0.0, 1.0, 100)
    curves = level * (1.0 - np.exp(-5 * t)) + 0.01 * rng.standard_normal((2, 3, 100))
    return adaptation_summary(curves, np.array([0.9, 0.9]), "x")


def test_one_seed_has_no_pooled_row_and_two_have_one():
    rng = np.random.default_rng(0)

    def seed_studies():
        return {
            i: {**_study(rng, lvl), "init": i}
            for i, lvl in zip(meta_seeds.INITS, (0.8, 0.7, 0.75), strict=True)
        }

    per_seed = {0: seed_studies(), 3: seed_studies()}
    ent = {s: dict.fromkeys(meta_seeds.INITS, 0.5) for s in per_seed}
    one = meta_seeds.summarise({0: per_seed[0]}, ent)
    assert one["pooled"] == {} and set(one["seeds"]) == {"0"}
    two = meta_seeds.summarise(per_seed, ent)
    assert set(two["pooled"]) == {"meta/random", "meta/pre", "pre/random"}
    d = two["pooled"]["meta/random"]["final_G"]["difference_mean"]
    each = [
        two["seeds"][s]["pairs"]["meta/random"]["final_G"]["difference_mean"] for s in ("0", "3")
    ]
    assert d == pytest.approx(np.mean(each))  # equal curve counts: the mean of the seeds'
    doc = {"rows": two, "study": {"tasks": 2, "seeds": 3, "iterations": 100, "oracle_nodes": 5}}
    md = meta_seeds.seeds_markdown(doc)
    assert "| pooled (2 seeds) |" in md and "| 3 | meta |" in md
