"""``uavmeta docs``: the documentation pages that ship with the package.

Help texts and messages name pages as ``docs/NAME.md``; an installed package (a wheel)
carries them as ``uavmeta/docs`` and the worked example of docs/extending.md as
``uavmeta/examples``, so they can be read where no checkout is at hand.
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Annotated

import typer

from uavmeta.cli._app import app, fail


def _page_name(page: str) -> str:
    """``docs/cli.md#section-2`` -> ``cli``: a page as help texts name it, or its stem."""
    name = page.split("#", 1)[0].strip()
    name = name.removeprefix("docs/").removesuffix(".md")
    return name


def _title(path: Path) -> str:
    """The first Markdown heading of a page, without its ``#``."""
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("#"):
            return line.lstrip("#").strip()
    return ""


@app.command("docs")
def docs_cmd(
    page: Annotated[
        str | None,
        typer.Argument(
            metavar="[PAGE]",
            help="A page: model, cli, runs ... (or docs/cli.md as help texts name it). "
            "None: list the pages.",
        ),
    ] = None,
    path: Annotated[
        bool, typer.Option("--path", help="Print the page's file path, not its text.")
    ] = False,
) -> None:
    """The documentation that ships with the package: list its pages, print one
    (Markdown), or its path. docs/model.md states the whole model."""
    from uavmeta.config import bundled_folder

    folder = bundled_folder("docs")
    if folder is None:
        fail("docs: this installation carries no docs/ folder (reinstall the package)")
    pages = {p.stem: p for p in sorted(folder.glob("*.md"))}
    if page is None:
        width = max(map(len, pages))
        for name, p in pages.items():
            typer.echo(f"{name:<{width}}  {_title(p)}")
        examples = bundled_folder("examples")
        typer.echo(f"\npages: {folder}")
        if examples is not None:
            typer.echo(f"examples: {examples} (rloo.py: the learner of docs/extending.md)")
        return
    name = _page_name(page)
    if name not in pages:
        near = difflib.get_close_matches(name, list(pages), n=1, cutoff=0.6)
        hint = f"did you mean {near[0]!r}? " if near else ""
        fail(f"PAGE: no page {page!r}; {hint}pages: {', '.join(pages)}")
    typer.echo(str(pages[name]) if path else pages[name].read_text(encoding="utf-8"), nl=path)
