"""``uavmeta config show`` and ``uavmeta config fields``: what a preset resolves to, and
every field with its type, allowed values, default and meaning."""

from __future__ import annotations

import json
import textwrap
from dataclasses import asdict
from typing import Annotated

import typer

from uavmeta.cli._app import PresetOpt, SetOpt, config_app, fail, load_cfg


@config_app.command("show")
def config_show_cmd(preset: PresetOpt = "paper", overrides: SetOpt = None) -> None:
    """Print the resolved config of a preset and overrides as YAML (itself a preset file)."""
    from uavmeta.config import config_to_yaml

    cfg = load_cfg(preset, overrides)
    typer.echo(config_to_yaml(cfg), nl=False)


@config_app.command("fields")
def config_fields_cmd(
    section: Annotated[
        str | None, typer.Argument(help="Only this section (world, channel, ...).")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON list.")] = False,
) -> None:
    """List every config field: dotted name, type, allowed values, default and meaning."""
    from uavmeta.config import config_fields

    rows = config_fields()
    sections = list(dict.fromkeys(r.name.split(".", 1)[0] for r in rows))
    if section is not None:
        if section not in sections:
            import difflib

            near = difflib.get_close_matches(section, sections, n=1, cutoff=0.6)
            hint = f"did you mean {near[0]!r}? " if near else ""
            fail(f"SECTION: unknown section {section!r}; {hint}allowed: {', '.join(sections)}")
        rows = [r for r in rows if r.name.startswith(f"{section}.")]
    if as_json:
        typer.echo(json.dumps([asdict(r) for r in rows]))
        return
    for r in rows:
        allowed = f", {r.allowed}" if r.allowed else ""
        typer.echo(f"{r.name}  ({r.type}{allowed}; default {json.dumps(r.default)})")
        typer.echo(textwrap.fill(r.doc, width=88, initial_indent="    ", subsequent_indent="    "))
