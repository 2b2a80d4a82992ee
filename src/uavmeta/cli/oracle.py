"""The `oracle` command: the team-optimal (or best-found) joint plan of one realization."""

from __future__ import annotations

import contextlib
import math
import signal
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated

import typer

from uavmeta._io import to_json
from uavmeta._terminal import STOP_SIGNALS
from uavmeta.cli._app import (
    PRESET_METAVAR,
    STDIO,
    SetOpt,
    app,
    check_seed,
    fail,
    load_cfg,
    load_instance_or_fail,
    output_path,
    plural,
    preset_help,
)

_STOPS = {
    "proof": "ran to its end",
    "nodes": "stopped by --node-limit (the same however loaded the machine)",
    "time": "stopped by --time-limit (depends on the machine's speed)",
    "interrupt": "stopped by Ctrl-C (or SIGTERM)",
}


@contextlib.contextmanager
def _stop_requests() -> Iterator[Callable[[], int | None]]:
    """While open, `STOP_SIGNALS` ask the search to stop with its best plan instead
    of ending the process; yields a function returning the signal received (or None). A
    second signal ends the process at once (the handler that was there before)."""
    got: list[int] = []
    before = {s: signal.getsignal(s) for s in STOP_SIGNALS}

    def handler(signum, frame):
        if got:  # asked twice: stop now
            previous = before[signal.Signals(signum)]
            if callable(previous):
                previous(signum, frame)
            raise KeyboardInterrupt
        got.append(signum)
        print(
            f"\n{signal.Signals(signum).name}: stopping the search (again to quit now)",
            file=sys.stderr,
            flush=True,
        )

    for s in before:
        signal.signal(s, handler)
    try:
        yield lambda: got[0] if got else None
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def _format_text(res, source: str) -> str:
    """Readable report of an `OracleResult`."""
    status = "proven optimal" if res.proven else "best found (not proven optimal)"
    lines = [
        f"oracle for {source}: {status}",
        f"  G           = {res.utility:.4f}  ({res.served} of {plural(res.n_countable, 'user')})",
        f"  upper bound = {res.upper_bound:.4f}",
        f"  gap         = {100.0 * res.gap:.2f}%",
        f"  search      = {res.method}, {plural(res.nodes, 'node')}, {res.seconds:.1f} s, "
        f"{_STOPS[res.stopped_by]}",
        "  plans (cluster sequence per drone, then home):",
    ]
    for n, plan in enumerate(res.plans):
        lines.append(f"    drone {n}: {' '.join(map(str, plan)) if plan else '(stays home)'}")
    return "\n".join(lines)


@app.command("oracle")
def oracle_cmd(
    file: Annotated[
        Path | None,
        typer.Argument(
            help="Instance file (format in docs/cli.md), - for stdin; or use --preset/--seed."
        ),
    ] = None,
    preset: Annotated[
        str | None,
        typer.Option("--preset", help=preset_help(" (with --seed)"), metavar=PRESET_METAVAR),
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="Seed of the world.")] = None,
    overrides: SetOpt = None,
    time_limit: Annotated[
        float, typer.Option("--time-limit", help="Search budget in seconds.")
    ] = 60.0,
    node_limit: Annotated[
        int | None,
        typer.Option(
            "--node-limit",
            help="Also stop each search after this many nodes (branch-and-bound nodes, "
            "plans scored by the anytime search): a search that this limit stops gives "
            "the same plan however fast or loaded the machine. Default: the time limit alone.",
        ),
    ] = None,
    exact: Annotated[
        bool | None,
        typer.Option(
            "--exact/--no-exact",
            help="Force branch and bound on or off (default: small worlds only).",
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    write_plan: Annotated[
        bool, typer.Option("--write-plan", help="Write the plan into FILE (atomically).")
    ] = False,
) -> None:
    """Best joint plan of a realization, its G, an upper bound, the gap, proven or not."""
    if file is not None and (preset is not None or seed is not None):
        fail("FILE: give either an instance FILE or --preset/--seed, not both")
    if file is None and preset is None and seed is None:
        fail("FILE: give an instance FILE, or --seed S for world S of --preset (default paper)")
    if file is not None and overrides:
        fail("--set: only with --preset (an instance file is fully specified)")
    if not (math.isfinite(time_limit) and time_limit > 0):
        fail(f"--time-limit: must be a positive number of seconds, got {time_limit!r}")
    if node_limit is not None and node_limit < 1:
        fail(f"--node-limit: must be a positive number of nodes, got {node_limit}")
    if write_plan and file is None:
        fail("--write-plan: needs an instance FILE to write the plan into")
    if write_plan and str(file) == STDIO:
        fail("--write-plan: not with FILE - (stdin): give the file to write the plan into")
    from uavmeta.scenario.instance import generate_instance

    if file is not None:
        inst = load_instance_or_fail(file)
        source = str(file)
        if write_plan:  # the plan replaces FILE atomically: check that it can, before the search
            output_path(file, "file", "FILE", force=True)
    else:
        if seed is None:
            fail("--seed: required with --preset")
        check_seed("--seed", seed)
        cfg = load_cfg(preset or "paper", overrides)
        inst = generate_instance(cfg, seed)
        source = f"preset {preset or 'paper'} seed {seed}"

    from uavmeta.oracle import oracle_utility

    with _stop_requests() as stopped:
        limits = f"{time_limit:g} s" + (f" or {node_limit} nodes" if node_limit else "")
        print(
            f"oracle: searching for up to {limits} (Ctrl-C stops it with the best plan so far)",
            file=sys.stderr,
            flush=True,
        )
        res = oracle_utility(
            inst,
            time_limit=time_limit,
            exact=exact,
            node_limit=node_limit,
            should_stop=lambda: stopped() is not None,
        )
    if write_plan:
        from uavmeta.scenario.instance import save_instance

        save_instance(inst.with_plans(res.plans), file)
    if as_json:
        typer.echo(to_json(res.to_dict()))
    else:
        typer.echo(_format_text(res, source))
        if write_plan:
            typer.echo(f"  plan written to {file}")
    if res.stopped_by == "interrupt":  # the best plan so far is printed: exit as stopped
        signum = stopped() or signal.SIGINT
        print(
            f"{signal.Signals(signum).name}: stopped after {res.seconds:.1f} s; the plan "
            "above is the best found so far",
            file=sys.stderr,
        )
        raise typer.Exit(128 + signum)
