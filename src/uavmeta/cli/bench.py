"""`uavmeta bench env`: the simulator's throughput (the other layers add their rows)."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from uavmeta.cli._app import PresetOpt, SetOpt, bench_app, load_cfg


@bench_app.command("env")
def bench_env_cmd(
    preset: PresetOpt = "paper",
    overrides: SetOpt = None,
    quick: Annotated[
        bool, typer.Option("--quick", help="Shorter measurement (well under 60 s).")
    ] = False,
) -> None:
    """Episodes/s of the jitted batched rollout (fixed and resample) vs the reference."""
    cfg = load_cfg(preset, overrides)
    from uavmeta.bench_env import run_env_benchmark

    seconds = 2.0 if quick else 8.0
    r = run_env_benchmark(cfg, seconds=seconds, ref_seconds=seconds)
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"uavmeta bench env ({preset}, batch {r['batch']}, {r['devices']} host device(s))"
    )
    for col in ("engine", "episodes/s", "vs reference", "compile s"):
        table.add_column(col, justify="right" if col != "engine" else "left")
    ref = r["reference_episodes_per_s"]
    table.add_row(
        "jax fixed (64 realizations x 64 episodes)",
        f"{r['jax_episodes_per_s']:,.0f}",
        f"{r['ratio']:.1f}x",
        f"{r['compile_s']:.1f}",
    )
    table.add_row(
        "jax resample (fresh realization each)",
        f"{r['resample_episodes_per_s']:,.0f}",
        f"{r['resample_episodes_per_s'] / ref:.1f}x",
        f"{r['resample_compile_s']:.1f}",
    )
    table.add_row("reference (plain Python)", f"{ref:,.0f}", "1.0x", "-")
    Console().print(table)
    keys = (
        "jax_episodes_per_s",
        "resample_episodes_per_s",
        "reference_episodes_per_s",
        "ratio",
        "compile_s",
    )
    typer.echo(json.dumps({k: round(r[k], 3) for k in keys}))
