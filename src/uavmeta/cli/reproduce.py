"""``uavmeta reproduce FIGURE|all`` (docs/reproduce.md)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from uavmeta._host import cpu_count, fast_compile
from uavmeta.cli._app import app, check_fits, fail, output_path, plural, recorded_command
from uavmeta.reproduce.names import FIGURE_LABELS


@app.command("reproduce")
def reproduce_cmd(
    figure: Annotated[
        str,
        typer.Argument(
            metavar="FIGURE|all",
            help=f"One of {', '.join(FIGURE_LABELS)}, or all (every figure and REPORT.md).",
        ),
    ],
    out: Annotated[
        str,
        typer.Option("--out", metavar="DIR", help="Folder of the figures, REPORT.md and parts/."),
    ] = "results",
    seeds: Annotated[
        int | None,
        typer.Option("--seeds", help="Seeds 0..S-1 (default: 10, or 2 with --quick)."),
    ] = None,
    quick: Annotated[
        bool, typer.Option("--quick", help="Tiny budgets (small world, few iterations): for CI.")
    ] = False,
    resume: Annotated[
        bool,
        typer.Option("--resume", help="Continue interrupted parts from their checkpoints."),
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bars.")] = False,
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs",
            help="Processes computing parts at once: 1 or 2 (default: 2 on a machine with 2 "
            "cores or more; a second process takes the training figures and the "
            "ablation, this one the meta-learning figures).",
        ),
    ] = None,
) -> None:
    """Reproduce a figure of the paper (PNG and PDF with 95% bands, tidy CSV, JSON summary), or
    all of them and REPORT.md with every claim beside our measurement.

    Work is saved in parts under OUT/parts: re-running skips finished parts, and
    --resume continues an interrupted one. Ctrl-C stops with one line, exit 130.
    docs/reproduce.md describes every figure, the budgets and the report.
    """
    valid = [*FIGURE_LABELS, "all"]
    if figure not in valid:
        fail(f"FIGURE: unknown figure {figure!r}; valid: {', '.join(valid)}")
    if seeds is not None and seeds < 1:
        fail(f"--seeds: must be at least 1, got {seeds}")
    if jobs is not None and jobs not in (1, 2):
        fail(f"--jobs: must be 1 or 2, got {jobs}")
    if not out:  # as a Path it would be "." and fill the working directory
        fail(f"--out: {out!r} is empty; name a folder")
    if resume and not Path(out).exists():  # a mistyped folder would start the whole budget
        fail(f"--out: {out!r} does not exist; nothing to resume")
    if quick:  # before anything starts XLA, the memory check's shapes included
        fast_compile()
    if seeds is not None:
        _check_seeds_fit(seeds, quick)
    out = output_path(Path(out), "dir", "--out", force=True)  # a folder that is added to
    from uavmeta.reproduce import BUDGETS, PartError, reproduce
    from uavmeta.runner.jobs import NonFiniteError, RunError

    budget = BUDGETS["quick" if quick else "full"]
    names = list(FIGURE_LABELS) if figure == "all" else [figure]
    # paths made absolute, so that the hint works when pasted from another folder
    command = recorded_command(drop=("--resume",))
    from uavmeta._entry import stopped_with_hint

    try:
        with stopped_with_hint(command + " --resume"):
            doc = reproduce(
                names,
                out,
                budget=budget,
                seeds=range(seeds) if seeds is not None else None,
                resume=resume,
                progress=not quiet,
                report=figure == "all",
                command=command,
                jobs=jobs if jobs is not None else min(2, cpu_count()),
            )
    except (PartError, RunError) as err:
        fail(str(err))
    except NonFiniteError as err:
        print(f"error: {err}", file=sys.stderr)
        raise typer.Exit(code=1) from None
    what = "REPORT.md and " if figure == "all" else ""
    print(
        f"reproduce {figure}: wrote {what}{plural(len(names), 'figure')} to {out} "
        f"({plural(len(doc['ran']), 'part')} computed, {len(doc['loaded'])} loaded; "
        f"{doc['wall_s']:.0f} s)"
    )


def _check_seeds_fit(seeds: int, quick: bool) -> None:
    """`fail` when the budget's largest world trained on `seeds` seeds at once would not
    fit in memory (`uavmeta.runner.scale.check_memory`): every trained part trains its
    seeds as one vmapped batch."""
    from uavmeta.config import load_config
    from uavmeta.reproduce import BUDGETS

    budget = BUDGETS["quick" if quick else "full"]
    n = max(budget.main_drones, *budget.sweep_drones)
    longest = max(budget.iterations, budget.adapt_iterations)
    cfg = load_config(
        "paper", [*budget.world, f"world.n_drones={n}", f"train.iterations={longest}"]
    )
    check_fits(cfg, seeds, episodes_name=None, iterations_name=None)  # the budget sets them
