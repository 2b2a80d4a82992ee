"""The Typer application, shared options and the error convention of the CLI."""

from __future__ import annotations

import sys
from typing import Annotated, NoReturn

import typer

app = typer.Typer(
    name="uavmeta",
    help="Drone base-station trajectories by multi-agent RL and meta-learning (Hu et al. 2021).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
bench_app = typer.Typer(
    help="Throughput benchmarks (a table, then one JSON line).", no_args_is_help=True
)
app.add_typer(bench_app, name="bench")

PresetOpt = Annotated[
    str, typer.Option("--preset", help="Preset name (paper, physical) or a YAML file.")
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a config field: section.field=value (repeatable)."),
]


def fail(message: str) -> NoReturn:
    """Print a one-line error to stderr and exit with code 2 (bad input)."""
    print(f"error: {message}", file=sys.stderr)
    raise typer.Exit(code=2)


def load_cfg(preset: str, overrides: list[str] | None):
    """Load a validated config or `fail` with the field named."""
    from uavmeta.config import ConfigError, load_config

    try:
        return load_config(preset, tuple(overrides or ()))
    except ConfigError as err:
        fail(str(err))
