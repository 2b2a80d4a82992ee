"""`uavmeta bench env` and `uavmeta bench train`: throughput, each with a baseline run in
the same process (implementations in `uavmeta.runner.bench`)."""

from __future__ import annotations

from typing import Annotated

import typer

from uavmeta.cli._app import PresetOpt, SetOpt, bench_app, load_cfg

QuickOpt = Annotated[
    bool,
    typer.Option(
        "--quick",
        help="Shorter measurement: fewer timed calls (about a minute on 2 cores from a cold "
        "compilation cache, most of it compiling; too few calls to compare designs on).",
    ),
]


@bench_app.command("env")
def bench_env_cmd(preset: PresetOpt = "paper", overrides: SetOpt = None, quick: QuickOpt = False):
    """Episodes/s of the jitted batched rollout (fixed and resample) vs the reference."""
    cfg = load_cfg(preset, overrides)
    from uavmeta.runner.bench import bench_env

    bench_env(cfg, preset=preset, quick=quick)


@bench_app.command("train")
def bench_train_cmd(preset: PresetOpt = "paper", overrides: SetOpt = None, quick: QuickOpt = False):
    """VD-RL iterations/s (32 seeds; 1 and 64 episodes per iteration), episodes/s at
    32 seeds x 64 episodes against the previous design, and the wall time of 10 seeds x
    2000 iterations (compile included, then again without)."""
    cfg = load_cfg(preset, overrides)
    from uavmeta.runner.bench import bench_train

    bench_train(cfg, quick=quick)
