"""``uavmeta sweep`` (grids on Ray), ``uavmeta bench scale`` (big worlds) and
``uavmeta bench comms`` (what decentralised learners exchange); docs/scale.md."""

from __future__ import annotations

import json
import signal
import sys
import tempfile
from pathlib import Path
from typing import Annotated

import typer

from uavmeta.cli._app import (
    PresetOpt,
    SetOpt,
    TensorBoardOpt,
    app,
    bench_app,
    fail,
    load_cfg,
    output_path,
    recorded_command,
)

AddressOpt = Annotated[
    str | None,
    typer.Option(
        "--address",
        metavar="HOST:PORT",
        help="A running Ray cluster to use; without it a local Ray instance is started "
        "for the command and stopped after.",
    ),
]


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


@app.command("sweep")
def sweep_cmd(
    grid_file: Annotated[
        Path,
        typer.Argument(
            metavar="GRID",
            help="The grid: a .yaml file, or a bundled grid's name (tiny); docs/scale.md "
            "shows one.",
        ),
    ],
    address: AddressOpt = None,
    out: Annotated[  # a str: as a Path, '' would be "." and fill the working directory
        str, typer.Option("--out", help="Sweep folder: cells/, results.parquet/.csv, PNG.")
    ] = "runs/sweep",
    tensorboard: TensorBoardOpt = None,
) -> None:
    """Train a grid (algorithms x drone counts x presets x seeds x config fields) as Ray
    tasks, one vmapped batch of seeds per cell; merge one table and a summary PNG.

    Finished cells (OUT/cells/) are skipped when the same command runs again, so an
    interrupted sweep continues where it stopped.
    """
    from uavmeta.runner.ray_session import RayUnavailable, check_address, resolve_address
    from uavmeta.runner.ray_sweep import (
        SweepError,
        expand_cells,
        load_grid,
        pending_cells,
        run_sweep,
    )

    try:
        grid = load_grid(grid_file)  # its errors name the file
        try:
            cells = expand_cells(grid)
        except SweepError as err:
            raise SweepError(f"{grid_file}: {err}") from None
        check_address(address)  # before anything is written; Ray would retry for minutes
    except (SweepError, RayUnavailable) as err:
        fail(str(err))
    if not out:
        fail(f"--out: {out!r} is empty; name a folder")
    out = Path(out)
    if tensorboard is not None:
        output_path(tensorboard, "dir", "--tensorboard", force=True)
    output_path(out, "dir", "--out", force=True)
    if (out / "run.json").exists():
        # A sweep adds to its own folder (sweep.json, cells/); its files must not mix
        # into a train or meta-train run, which `evaluate` and `--resume` read.
        fail(
            f"--out {str(out)!r}: is a run directory (it holds run.json), not a sweep "
            "folder; name a new folder or an earlier sweep's"
        )
    todo = pending_cells(cells, out)
    if resolve_address(address)[0] is None and todo:  # a local instance: this machine's memory
        _check_sweep_memory(todo, grid_file)
    from uavmeta.runner.jobs import RunError, signal_name
    from uavmeta.runner.loop import stop_raises

    stop = None
    try:
        with stop_raises() as stop:  # a signal unwinds: tasks cancelled, local Ray shut down
            doc = run_sweep(
                grid, out, address=address, log=_stderr, tensorboard=tensorboard, cells=cells
            )
    except (RayUnavailable, RunError) as err:  # RunError: another sweep runs in `out`
        fail(str(err))
    except KeyboardInterrupt:
        signum = (stop.signum if stop is not None else None) or signal.SIGINT
        kept = len(cells) - len(pending_cells(cells, out))
        # the same command skips the finished cells (sweep.json need not exist yet)
        command = recorded_command(drop=(), files=(str(grid_file),))
        _stderr(
            f"{signal_name(signum)}: stopped, {kept}/{len(cells)} cells finished in "
            f"{out / 'cells'}; continue with: {command}"
        )
        raise typer.Exit(code=128 + signum) from None
    _print_sweep(doc)
    if doc["diverged"]:
        # a diverged cell is kept (running it again diverges again, bit for bit)
        _stderr(
            f"error: {len(doc['diverged'])} cell(s) diverged (non-finite values; their "
            "seeds' final_G is NaN and diverged_at names the iteration in the results); "
            "smaller step sizes may train them"
        )
    if doc["failed"]:
        _stderr(f"error: {len(doc['failed'])} cell(s) failed; run the command again to retry them")
    if doc["failed"] or doc["diverged"]:
        raise typer.Exit(code=1)


def _check_sweep_memory(cells, grid_file) -> None:
    """`fail` when the largest cell would not fit in this machine's memory (cells with
    the same world, networks and episodes share one estimate)."""
    from uavmeta.config import config_from_dict
    from uavmeta.runner.scale import MemoryRefusal, check_memory, estimate_memory

    largest, need, seen = None, -1, {}
    for cell in cells:
        c = cell.config
        key = json.dumps([cell.algo, c["world"], c["network"], c["train"], c["tasks"]])
        if key not in seen:
            seen[key] = estimate_memory(config_from_dict(c), 1, algo=cell.algo)
        if seen[key] * len(cell.seeds) > need:
            largest, need = cell, seen[key] * len(cell.seeds)
    try:
        check_memory(
            config_from_dict(largest.config),
            len(largest.seeds),
            algo=largest.algo,
            seeds_name="seeds (the grid's seeds:)",
            iterations_name="train.iterations",
        )
    except MemoryRefusal as err:
        fail(f"{grid_file}: cell {largest.label()}: {err}")


def _print_sweep(doc: dict) -> None:
    from rich.table import Table

    from uavmeta._terminal import table_console
    from uavmeta.stats import G_BOUNDS, mean_ci95

    table = doc["table"]
    if table.empty:
        return
    view = Table(title=f"sweep: {doc['ran']} ran, {doc['skipped']} skipped ({doc['address']})")
    for col in ("cell", "final G [95% CI]", "converged", "wall s"):
        view.add_column(col, justify="left" if col == "cell" else "right")
    from uavmeta.runner.ray_sweep import row_label

    for _, grp in table.groupby("cell", sort=False):
        finals = grp["final_G"].dropna()  # a diverged seed has no final G
        m, lo, hi = mean_ci95(finals, bounds=G_BOUNDS)
        conv = int(grp["convergence_iteration"].notna().sum())
        n_div = int(grp["diverged_at"].notna().sum())
        view.add_row(
            row_label(grp.iloc[0], table.columns),
            f"{m:.3f} [{lo:.3f}, {hi:.3f}]" if len(finals) else "n/a (diverged)",
            f"{conv}/{len(grp)}" + (f" ({n_div} diverged)" if n_div else ""),
            f"{grp['wall_s'].iloc[0]:.1f}",
        )
    table_console().print(view)
    print(f"wrote {doc['results']}, {doc['csv']} and {doc['summary']}")


@bench_app.command("scale")
def bench_scale_cmd(
    preset: PresetOpt = "paper",
    overrides: SetOpt = None,
    quick: Annotated[
        bool,
        typer.Option(
            "--quick", help="Only the base world, each size at its largest, and the big world."
        ),
    ] = False,
    episodes: Annotated[int, typer.Option("--episodes", help="Episodes per iteration.")] = 8,
    iterations: Annotated[int, typer.Option("--iterations", help="Iterations timed.")] = 3,
    png: Annotated[Path, typer.Option("--png", help="Figure to write.")] = Path(
        "runs/bench/scale.png"
    ),
) -> None:
    """Training episodes/s and memory as N, C, U and K grow one at a time from the preset
    to N=50, C=100, U=10,000, K=20, and all at once (VD-RL, one seed). A world whose
    estimated memory exceeds what is available is skipped, with its estimate."""
    from uavmeta.config import MAX_EPISODES_PER_ITERATION as most

    if not 1 <= episodes <= most:  # train.episodes_per_iteration's bound: each point sets it
        fail(f"--episodes: must be in 1..{most}, got {episodes}")
    if iterations < 1:
        fail(f"--iterations: must be at least 1, got {iterations}")
    cfg = load_cfg(preset, list(overrides or []))
    png = output_path(png, "file", "--png", force=True)
    from rich.table import Table

    from uavmeta._terminal import table_console
    from uavmeta.runner.scale import bench_scale, plot_scale, rows_json

    rows = bench_scale(cfg, quick=quick, episodes=episodes, iterations=iterations, log=_stderr)
    view = Table(title=f"uavmeta bench scale ({preset}, 1 seed x {episodes} episodes/iteration)")
    for col in (
        "varied",
        "world",
        "episodes/s",
        "s/iteration",
        "estimate MiB",
        "XLA MiB",
        "compile s",
    ):
        view.add_column(col, justify="left" if col in ("varied", "world") else "right")
    for r in rows:
        if "skipped" in r:
            view.add_row(
                r["axis"],
                r["world"],
                "skipped",
                "-",
                f"{r['estimate_bytes'] / 2**20:.1f}",
                "-",
                "-",
            )
            continue
        view.add_row(
            r["axis"],
            r["world"],
            f"{r['episodes_per_s']:.1f}",
            f"{r['iteration_s']:.3f}",
            f"{r['estimate_bytes'] / 2**20:.1f}",
            f"{(r['xla_bytes'] or 0) / 2**20:.1f}",
            f"{r['compile_s']:.1f}",
        )
    table_console().print(view)
    plot_scale(rows, png)
    _stderr(f"wrote {png}")
    print(rows_json(rows))


@bench_app.command("comms")
def bench_comms_cmd(
    preset: PresetOpt = "paper",
    overrides: SetOpt = None,
    iterations: Annotated[
        int, typer.Option("--iterations", help="Decentralised iterations measured.")
    ] = 3,
    address: AddressOpt = None,
    in_process: Annotated[
        bool,
        typer.Option(
            "--in-process",
            help="Learners as objects in this process "
            "(every message still pickled) instead of Ray actors.",
        ),
    ] = False,
) -> None:
    """Messages and bytes per iteration of decentralised VD-RL (measured on a short run)
    beside what QMIX and a centralised critic would need to exchange (counted)."""
    if iterations < 1:
        fail(f"--iterations: must be at least 1, got {iterations}")
    cfg = load_cfg(preset, [*(overrides or []), f"train.iterations={iterations}"])
    from uavmeta.algos.decentral import check_decomposable

    try:
        check_decomposable(cfg)
    except ValueError as err:
        fail(str(err))
    from rich.table import Table

    from uavmeta._terminal import table_console
    from uavmeta.algos.networks import net_spec
    from uavmeta.runner.decentral import (
        actor_param_count,
        comms_formulas,
        comms_sizes,
        train_decentralised,
    )
    from uavmeta.runner.ray_session import RayUnavailable

    with tempfile.TemporaryDirectory(prefix="uavmeta-comms-") as tmp:
        try:
            doc = train_decentralised(
                cfg, [0], Path(tmp) / "run", address=address, in_process=in_process, progress=False
            )
        except RayUnavailable as err:
            fail(str(err))
    spec = net_spec(cfg)
    n, e, k, d = spec.n_drones, cfg.train.episodes_per_iteration, cfg.world.max_steps, spec.obs_dim
    sizes = comms_sizes(n, e, k, d, spec.n_locations, actor_param_count(cfg))
    shared = sizes["experience"] + sizes["policy"]
    measured = doc["comms_per_iteration"]
    wire = measured["bytes_to_drones"] + measured["bytes_from_drones"]
    view = Table(
        title=f"bytes per iteration, 1 world: N={n}, E={e}, K={k}, D={d} "
        f"(transport: {doc['transport']})"
    )
    for col in (
        "method",
        "signal messages",
        "signal B",
        "formula",
        "+ simulator B",
        "measured messages",
        "measured B",
    ):
        view.add_column(col, justify="left" if col in ("method", "formula") else "right")
    rows = comms_formulas(n, e, k, d)
    for r in rows:
        ours = r["method"].startswith("vdrl")
        view.add_row(
            r["method"],
            str(r["messages"]),
            f"{r['bytes']:,}",
            r["formula"],
            f"{r['bytes'] + shared:,}",
            f"{measured['messages']:.0f}" if ours else "-",
            f"{wire:,.0f}" if ours else "-",
        )
    table_console().print(view)
    print(
        f"simulator traffic, the same for every method: own trajectories "
        f"{sizes['experience']:,} B down, actors {sizes['policy']:,} B up; "
        f"measured VD-RL parts: credit {measured['credit_bytes']:,.0f} B, experience "
        f"{measured['experience_bytes']:,.0f} B, policy {measured['policy_bytes']:,.0f} B, "
        f"metrics {measured['metrics_bytes']:,.0f} B",
        file=sys.stderr,
    )
    print(
        json.dumps(
            {
                "bench": "comms",
                "formulas": rows,
                "measured": measured,
                "transport": doc["transport"],
                "sizes": sizes,
            }
        )
    )
