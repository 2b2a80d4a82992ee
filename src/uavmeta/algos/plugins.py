"""Learners of the user's own, named where a learner's name goes as ``FILE.py:NAME`` or
``package.module:NAME`` (docs/extending.md): ``uavmeta train --algo examples/rloo.py:ALGO``.

`load_algorithm` imports the module once per process and returns its `Algorithm`;
`canonical_spec` makes a file's path absolute, so that a run directory names the same
file from any working directory; `source_digest` is the sha256 of the module's source,
which a run records so that ``--resume`` refuses to continue with other code.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

__all__ = ["canonical_spec", "is_spec", "load_algorithm", "source_digest"]


def is_spec(name) -> bool:
    """True for ``WHERE:NAME`` (a learner of the user's own), False for a library name."""
    return isinstance(name, str) and ":" in name


def _split(spec: str) -> tuple[str, str]:
    where, _, attr = spec.rpartition(":")
    if not where or not attr.isidentifier():
        raise ValueError(f"algo: {spec!r}: expected FILE.py:NAME or package.module:NAME")
    return where, attr


def canonical_spec(spec: str) -> str:
    """`spec` with a ``.py`` file's path made absolute (a module name stays as it is)."""
    where, attr = _split(spec)
    if where.endswith(".py"):
        where = str(Path(where).expanduser().resolve())
    return f"{where}:{attr}"


@functools.cache
def _module(where: str):
    """The module of a spec's left side: a ``.py`` file (imported under a name derived
    from its absolute path, with its folder first on ``sys.path`` while it runs, as
    ``python FILE.py`` has it, so that it can import modules beside it, and last on it
    afterwards) or an importable module name.
    ValueError when it cannot be, also when importing it raises SystemExit;
    KeyboardInterrupt propagates."""
    if not where.endswith(".py"):
        try:
            return importlib.import_module(where)
        except (Exception, SystemExit) as err:  # any error, or an exit, while importing
            raise ValueError(
                f"algo: cannot import {where!r} ({type(err).__name__}: {err})"
            ) from err
    path = Path(where)  # absolute: `_resolve` passes the canonical spec's file
    if not path.is_file():
        raise ValueError(f"algo: {where!r}: no such file")
    name = "uavmeta_user_" + hashlib.sha256(str(path).encode()).hexdigest()[:16]
    module_spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[name] = module  # dataclasses and pickling look modules up by name
    # While the file runs its folder comes first on sys.path, as with `python FILE.py`,
    # so its imports of the modules beside it work; afterwards it moves to the end, so
    # that its functions' own later imports of those modules still work, but a file
    # there named like a package the library imports later (pandas.py) shadows nothing.
    folder = str(path.parent)
    added = folder not in sys.path
    if added:
        sys.path.insert(0, folder)
    try:
        module_spec.loader.exec_module(module)
    except (Exception, SystemExit) as err:  # sys.exit() in a learner file ends no command
        del sys.modules[name]
        raise ValueError(f"algo: importing {where!r} failed ({type(err).__name__}: {err})") from err
    finally:
        if added and folder in sys.path:
            sys.path.remove(folder)
            sys.path.append(folder)
    return module


def _resolve(spec: str):
    """(module, where, NAME) of a spec, its file's path made absolute."""
    where, attr = _split(canonical_spec(spec))
    return _module(where), where, attr


def load_algorithm(spec: str):
    """The `uavmeta.algos.base.Algorithm` that ``WHERE:NAME`` names. ValueError naming
    ``WHERE:NAME`` when the file or module is missing or fails to import, has no NAME, or
    NAME is not an Algorithm."""
    from uavmeta.algos.base import Algorithm  # here: `is_spec` stays free of JAX

    module, where, attr = _resolve(spec)
    if not hasattr(module, attr):
        raise ValueError(f"algo: {spec!r}: {where!r} has no {attr!r}")
    algorithm = getattr(module, attr)
    if not isinstance(algorithm, Algorithm):
        raise ValueError(
            f"algo: {spec!r}: {attr!r} is a {type(algorithm).__name__}, not a "
            "uavmeta.algos.base.Algorithm"
        )
    return algorithm


def source_digest(spec: str) -> str | None:
    """sha256 (hex) of the source file of the module `spec` names (None if it has none)."""
    file = getattr(_resolve(spec)[0], "__file__", None)
    return hashlib.sha256(Path(file).read_bytes()).hexdigest() if file else None
