"""Learners of the user's own, named where a learner's name goes as ``FILE.py:NAME`` or
``package.module:NAME`` (docs/extending.md): ``uavmeta train --algo examples/rloo.py:ALGO``.

`load_algorithm` imports the module and returns its `Algorithm`: a module name once per
process, a ``.py`` file again whenever its content has changed (a notebook that edits
the file gets the new code); `canonical_spec` makes a file's path absolute, so that a
run directory names the same file from any working directory; `source_digest` is the
sha256 of the source that was imported, which a run records so that ``--resume``
refuses to continue with other code.
"""

from __future__ import annotations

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


_SOURCE_DIGEST = "__uavmeta_source_sha256__"
"""The attribute of an imported learner file that holds the sha256 of the source run."""


def _module(where: str):
    """The module of a spec's left side: a ``.py`` file (`_file_module`) or an
    importable module name (imported once per process, as Python does). ValueError when
    it cannot be, also when importing it raises SystemExit; KeyboardInterrupt
    propagates."""
    if where.endswith(".py"):
        return _file_module(where)
    try:
        return importlib.import_module(where)
    except (Exception, SystemExit) as err:  # any error, or an exit, while importing
        raise ValueError(f"algo: cannot import {where!r} ({type(err).__name__}: {err})") from err


def _file_module(where: str):
    """The module of the ``.py`` file `where` (an absolute path), imported under a name
    derived from that path, with its folder first on ``sys.path`` while it runs, as
    ``python FILE.py`` has it, so that it can import modules beside it, and last on it
    afterwards. Imported again when the file's content differs from what was imported
    last, from the bytes whose sha256 the module then records (`source_digest`): the
    run's record names the code that ran, even if the file changes meanwhile."""
    path = Path(where)  # absolute: `_resolve` passes the canonical spec's file
    if not path.is_file():
        raise ValueError(f"algo: {where!r}: no such file")
    source = path.read_bytes()
    digest = hashlib.sha256(source).hexdigest()
    name = "uavmeta_user_" + hashlib.sha256(str(path).encode()).hexdigest()[:16]
    known = sys.modules.get(name)
    if known is not None and getattr(known, _SOURCE_DIGEST, None) == digest:
        return known
    module_spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(module_spec)
    setattr(module, _SOURCE_DIGEST, digest)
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
        # the bytes digested, compiled as Python would (not with this module's
        # `from __future__ import annotations`: trial 37)
        exec(compile(source, str(path), "exec", dont_inherit=True), module.__dict__)
    except BaseException as err:
        # a half-run module is never the one in use: the one imported before stays
        if known is not None:
            sys.modules[name] = known
        else:
            sys.modules.pop(name, None)
        if isinstance(err, Exception | SystemExit):  # sys.exit() in a file ends no command
            raise ValueError(
                f"algo: importing {where!r} failed ({type(err).__name__}: {err})"
            ) from err
        raise  # KeyboardInterrupt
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
    """sha256 (hex) of the source of the module `spec` names: for a ``.py`` file, of the
    bytes imported (the file is imported again first if it has changed); for a module
    name, of its file as it is now (None if it has none)."""
    module = _resolve(spec)[0]
    if hasattr(module, _SOURCE_DIGEST):
        return getattr(module, _SOURCE_DIGEST)
    file = getattr(module, "__file__", None)
    return hashlib.sha256(Path(file).read_bytes()).hexdigest() if file else None
