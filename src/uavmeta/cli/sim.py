"""Commands of the simulator layer: `instance`, `simulate`, `info`."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated

import typer

from uavmeta._io import json_bytes, to_json
from uavmeta.cli._app import (
    STDIO,
    PresetOpt,
    SetOpt,
    app,
    check_seed,
    fail,
    load_cfg,
    load_instance_or_fail,
    output_path,
    plural,
)
from uavmeta.config import MAX_EPISODES


@app.command("instance")
def instance_cmd(
    output: Annotated[
        Path,
        typer.Option(
            "-o",
            "--output",
            help="Instance file to write (replaced if it exists; a missing folder is "
            "created), or - for stdout.",
        ),
    ],
    preset: PresetOpt = "paper",
    overrides: SetOpt = None,
    seed: Annotated[int, typer.Option(help="Seed of the layout, task and realization.")] = 0,
    plans: Annotated[
        str | None, typer.Option(help="Attach plans: 'random' (random feasible flights).")
    ] = None,
) -> None:
    """Write a random instance of a preset to FILE (JSON; format in docs/cli.md)."""
    cfg = load_cfg(preset, overrides)
    if plans not in (None, "random"):
        fail(f"--plans: unknown value {plans!r}; allowed: random")
    check_seed("--seed", seed)
    to_stdout = str(output) == STDIO
    if not to_stdout:
        output_path(output, "file", "-o", force=True)
    from uavmeta.scenario.instance import generate_instance, instance_to_dict, save_instance

    inst = generate_instance(cfg, seed)
    if cfg.tasks.mode == "resample":  # an instance is one realization, whatever the mode
        typer.echo(
            f"note: tasks.mode=resample: an instance holds one realization; this is seed "
            f"{seed}'s fixed one (what fixed mode trains on), not one of the realizations "
            "resample mode draws per episode",
            err=True,
        )
    if plans == "random":
        import numpy as np

        from uavmeta.env.plans import random_feasible_plans

        rng = np.random.default_rng(seed)
        inst = inst.with_plans(random_feasible_plans(inst, rng, count=1)[0])
    if to_stdout:
        # as text, through the command line's guarded stdout (a reader may go away)
        sys.stdout.write(json_bytes(instance_to_dict(inst)).decode())
        sys.stdout.flush()
    else:
        save_instance(inst, output)
    typer.echo(
        f"wrote {'stdout' if to_stdout else output}: {plural(inst.n_drones, 'drone')}, "
        f"{plural(inst.n_clusters, 'cluster')}, {plural(inst.n_users, 'user')} "
        f"({int(inst.active.sum())} active)" + (", random plans" if plans else ""),
        err=True,
    )


@app.command("simulate")
def simulate_cmd(
    file: Annotated[
        Path, typer.Argument(help="Instance file (JSON; format in docs/cli.md), or - for stdin.")
    ],
    engine: Annotated[str, typer.Option(help="jax (fast core) or reference (plain Python).")] = (
        "jax"
    ),
) -> None:
    """Execute the plans of an instance file and print the outcome JSON."""
    from uavmeta.env.plans import ENGINES, simulate_instance

    if engine not in ENGINES:
        fail(f"--engine: unknown engine {engine!r}; allowed: {', '.join(ENGINES)}")
    inst = load_instance_or_fail(file)
    if inst.plans is None:
        typer.echo("note: the instance has no plans; every drone stays home", err=True)
    outcome = simulate_instance(inst, engine)
    plans = inst.plans if inst.plans is not None else [()] * inst.n_drones
    for n, (plan, drone) in enumerate(zip(plans, outcome["drones"], strict=True)):
        flown = [v["cluster"] for v in drone["visits"]]
        if flown != list(plan):  # a step the rules refuse sends the drone home
            typer.echo(
                f"note: drone {n} flew {len(flown)} of the {len(plan)} clusters of its plan "
                f"({flown} of {list(plan)}); at the first step the rules refuse (a masked "
                "cluster, the one it is at, or past K-1 visits) it flew home (docs/rules.md)",
                err=True,
            )
    typer.echo(to_json(outcome))


@app.command("info")
def info_cmd(
    preset: PresetOpt = "paper",
    overrides: SetOpt = None,
    episodes: Annotated[int, typer.Option(help="Random-policy episodes, each a new world.")] = (
        2000
    ),
    seed: Annotated[int, typer.Option(help="Seed of the worlds and the policy.")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Scenario statistics of a preset over many random-feasible episodes."""
    cfg = load_cfg(preset, overrides)
    if not 2 <= episodes <= MAX_EPISODES:
        fail(f"--episodes: must be in 2..{MAX_EPISODES:,}, got {episodes}")
    check_seed("--seed", seed)
    from uavmeta.env.stats import degenerate_reasons, scenario_statistics

    stats = scenario_statistics(cfg, episodes, seed)
    reasons = degenerate_reasons(stats)
    if reasons:  # on stderr with --json too: a script reading the JSON still sees it
        typer.echo(f"warning: degenerate preset: {'; '.join(reasons)}", err=True)
    if as_json:
        typer.echo(to_json({**stats, "degenerate": reasons}))
        return
    from rich.table import Table

    from uavmeta._terminal import table_console

    def shown(value: float, fmt: str, unit: str = "") -> str:
        return "n/a" if math.isnan(value) else format(value, fmt) + unit  # a mean over nothing

    g, lo, hi = stats["G_random"]
    sets = "".join(f" --set {o}" for o in overrides or [])
    table = Table(
        title=f"preset {preset}{sets}: {plural(episodes, 'random-feasible episode')}, fresh worlds"
    )
    table.add_column("statistic")
    table.add_column("value", justify="right")
    rows = [
        ("mean flight leg (distinct locations)", shown(stats["mean_flight_leg_s"], ".1f", " s")),
        ("share of zero-length flights (stay)", shown(stats["share_zero_length_flights"], ".1%")),
        ("mean hover per visit", shown(stats["mean_hover_s"], ".1f", " s")),
        ("share of visits with hover > 0", shown(stats["share_visits_hovering"], ".1%")),
        (
            "decisions where the energy mask removes a cluster",
            f"{stats['share_decisions_energy_masked']:.1%}",
        ),
        ("active users A (mean)", f"{stats['mean_active_users']:.1f}"),
        ("G of the random feasible policy", f"{g:.3f} [{lo:.3f}, {hi:.3f}]"),
    ]
    for name, value in rows:
        table.add_row(name, value)
    table_console().print(table)
