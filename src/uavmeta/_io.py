"""Atomic file writes: a crash or a bad value never leaves a half-written file."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any


def write_bytes_atomic(data: bytes, path: str | os.PathLike) -> None:
    """Write `data` to `path` via a temporary file in the same folder, renamed into place."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(doc: Any, path: str | os.PathLike) -> None:
    """Write `doc` as indented JSON (with a trailing newline) atomically."""
    write_bytes_atomic((json.dumps(doc, indent=1) + "\n").encode(), path)
