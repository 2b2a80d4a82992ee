"""The package's layers: every import of a uavmeta module, at module level or inside a
function, goes down the order of docs/architecture.md, never up or sideways."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "uavmeta"

LAYERS = {
    # utilities: no uavmeta imports beyond their own layer
    "_io": 0, "_pytree": 0, "_random": 0, "_host": 0, "_plot": 0, "_terminal": 0, "stats": 0,
    "config": 1,
    "scenario": 2,
    "env": 3,
    "algos": 4, "oracle": 4,
    "runner": 5,
    "meta": 6,
    "reproduce": 7,
    "cli": 8, "_entry": 8, "__main__": 8,
}  # fmt: skip
"""Top-level module or package of uavmeta -> its layer (docs/architecture.md)."""

SIDEWAYS = {("cli", "_entry"), ("_entry", "cli"), ("__main__", "_entry")}
"""Imports between two parts of one layer that are allowed: the command line and its
entry point (signal handling, the Ctrl-C hint) belong together."""


def _part(module: str) -> str:
    """uavmeta.a.b -> a (the top-level part that has a layer)."""
    return module.split(".")[1] if module.count(".") else module


def _imports(path: Path) -> list[tuple[str, int]]:
    """(imported uavmeta module, line) of every import in the file."""
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    package = parts[:-1]  # the package a relative import starts from
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            if module == "uavmeta":  # from uavmeta import _random: the module itself
                found += [
                    (f"uavmeta.{a.name}", node.lineno)
                    for a in node.names
                    if (SRC / a.name).is_dir() or (SRC / f"{a.name}.py").is_file()
                ]  # (a name of the package itself, such as __version__, has no layer)
            else:
                found.append((module, node.lineno))
    return [(m, line) for m, line in found if m.startswith("uavmeta.")]


def test_every_part_of_the_package_has_a_layer():
    parts = {p.stem if p.is_file() else p.name for p in SRC.iterdir()}
    parts = {p for p in parts if p not in ("__init__", "__pycache__", "py")}
    assert parts - {"py.typed"} <= set(LAYERS), sorted(parts - set(LAYERS))


def test_imports_go_down_the_layers():
    wrong = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC)
        if rel.parts == ("__init__.py",):
            continue  # the package's lazy re-exports of public names
        here = rel.parts[0].removesuffix(".py")
        for module, line in _imports(path):
            there = _part(module)
            if there == here or (here, there) in SIDEWAYS:
                continue
            if there not in LAYERS or LAYERS[there] >= LAYERS[here]:
                wrong.append(f"{rel}:{line} ({here}, layer {LAYERS[here]}) imports {module}")
    assert not wrong, "\n".join(wrong)
