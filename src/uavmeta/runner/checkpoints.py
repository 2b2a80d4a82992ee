"""Checkpoints: one ``.npz`` file holding a state pytree, the metrics so far and a JSON header.

Why ``.npz`` plus JSON rather than Orbax: a checkpoint here is a few flat arrays per
seed (parameters, optimiser moments, key data, the iteration) and the metrics table so
far; NumPy reads and writes that in milliseconds with no extra dependency, the format is
documented by NumPy, and the header (what ran, with which config) is human-readable JSON.

A file holds:

- ``__header__``: a UTF-8 JSON document (`CHECKPOINT_FORMAT`, the kind of run, the
  algorithm, seeds, iteration, the resolved config and package versions);
- ``state/<path>``: every leaf of the state pytree, named by its tree path;
- ``metrics/<name>``: every metric so far, leaves [S, i, ...].

It is written to a temporary file in the same folder, fsynced, and renamed over the
previous checkpoint, so a crash at any moment leaves either the old or the new one.
Loading checks everything against what the caller expects and raises `CheckpointError`
with one line naming the first difference.
"""

from __future__ import annotations

import io
import json
import re
from pathlib import Path
from typing import Any

import jax
import numpy as np

from uavmeta._io import NPZ_UNREADABLE, write_atomic

__all__ = [
    "CHECKPOINT_FORMAT",
    "CheckpointError",
    "config_differences",
    "differ_phrase",
    "load_checkpoint",
    "read_header",
    "save_checkpoint",
    "spelled_value",
]

CHECKPOINT_FORMAT = "uavmeta-checkpoint/1"
"""The ``format`` entry of every checkpoint header this version writes and reads."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be resumed: unreadable, foreign, or for another run."""


def _flatten(tree) -> dict[str, np.ndarray]:
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {jax.tree_util.keystr(path): np.asarray(x) for path, x in leaves}


def save_checkpoint(path, header: dict, state, metrics: dict[str, np.ndarray]) -> None:
    """Write a checkpoint atomically (temporary file, fsync, rename; module docstring).

    header: JSON-serialisable dict (``format`` is added); state: pytree of arrays;
    metrics: name -> array.
    """
    path = Path(path)
    doc = {"format": CHECKPOINT_FORMAT, **header}
    arrays = {"__header__": np.frombuffer(json.dumps(doc).encode(), dtype=np.uint8)}
    arrays.update({f"state/{k}": v for k, v in _flatten(state).items()})
    arrays.update({f"metrics/{k}": np.asarray(v) for k, v in metrics.items()})
    write_atomic(path, lambda fh: np.savez(fh, **arrays), durable=True)


def _open(path: Path):
    try:
        data = path.read_bytes()
        z = np.load(io.BytesIO(data), allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise CheckpointError(f"checkpoint {str(path)!r}: not a uavmeta checkpoint")
        files = set(z.files)
        if "__header__" not in files:
            raise CheckpointError(f"checkpoint {str(path)!r}: not a uavmeta checkpoint")
        header = json.loads(bytes(z["__header__"]).decode())
    except CheckpointError:
        raise
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint {str(path)!r}: no such file") from None
    except (*NPZ_UNREADABLE, UnicodeDecodeError) as err:
        raise CheckpointError(
            f"checkpoint {str(path)!r}: unreadable (truncated or not a uavmeta checkpoint: "
            f"{type(err).__name__})"
        ) from None
    if not isinstance(header, dict) or header.get("format") != CHECKPOINT_FORMAT:
        got = header.get("format") if isinstance(header, dict) else None
        raise CheckpointError(
            f"checkpoint {str(path)!r}: format {got!r}, expected {CHECKPOINT_FORMAT!r}"
        )
    return z, header


def read_header(path) -> dict:
    """The JSON header of a checkpoint; `CheckpointError` if it is not one."""
    z, header = _open(Path(path))
    z.close()
    return header


def differ_phrase(names: list[str], most: int = 3, trees: tuple | None = None) -> str:
    """``train.actor_lr differs`` or ``a, b, c ... differ``: the first `most` of the
    dotted `names` (non-empty) as a message says them. With `trees`, the (stored,
    current) config trees they come from, one name is given with both its values:
    ``train.actor_lr differs: 0.01 then, 0.5 now``."""
    shown = ", ".join(names[:most]) + (" ..." if len(names) > most else "")
    if len(names) == 1 and trees is not None:
        then, now = (spelled_value(_value_at(tree, names[0])) for tree in trees)
        return f"{shown} differs: {then} then, {now} now"
    return f"{shown} {'differs' if len(names) == 1 else 'differ'}"


def spelled_value(value: Any) -> str:
    """A config value as ``--set`` and YAML write it: ``true``, ``null``, ``[8, 8]``,
    ``'step'`` (strings quoted, so that an empty one shows)."""
    if isinstance(value, str):
        return repr(value)
    return json.dumps(value) if isinstance(value, bool | None | list | dict) else repr(value)


def _value_at(tree: Any, dotted: str) -> Any:
    """The value at a dotted name of a plain config tree (None where there is none)."""
    for part in dotted.split("."):
        if not isinstance(tree, dict) or part not in tree:
            return None
        tree = tree[part]
    return tree


def config_differences(stored: Any, current: Any, prefix: str = "") -> list[str]:
    """Dotted names whose values differ between two plain config trees (dicts)."""
    if isinstance(stored, dict) and isinstance(current, dict):
        out = []
        for k in sorted(set(stored) | set(current), key=str):
            name = f"{prefix}.{k}" if prefix else str(k)
            if k not in stored or k not in current:
                out.append(name)
            else:
                out.extend(config_differences(stored[k], current[k], name))
        return out
    if isinstance(stored, list | tuple) and isinstance(current, list | tuple):
        stored, current = list(stored), list(current)
    return [] if stored == current else [prefix or "config"]


_PARAMS_LEAF = re.compile(r"(\.params|\['params'\])(\[|\.|$)")


def _finite_as_saved(name: str, arr: np.ndarray) -> bool:
    """Whether a saved float leaf could be as a run saved it: no NaN anywhere, and no
    inf in the parameters (the non-finite guard stops a run first). Other state may be
    infinite: an optimiser's "best so far" starts at inf."""
    if np.isnan(arr).any():
        return False
    return not (_PARAMS_LEAF.search(name) and np.isinf(arr).any())


def load_checkpoint(path, expect: dict, template) -> tuple[dict, Any, dict[str, np.ndarray]]:
    """Load a checkpoint and check it belongs to the run described by `expect`.

    expect: header entries that must match (e.g. ``kind``, ``algo``, ``seeds``,
    ``config``: the resolved config as a plain dict); template: a pytree with the
    expected structure, shapes and dtypes (``jax.eval_shape`` output will do).
    Returns (header, state pytree of numpy arrays, metrics). Raises `CheckpointError`.
    """
    path = Path(path)
    z, header = _open(path)
    with z:
        where = f"checkpoint {str(path)!r}"
        for key, want in expect.items():
            got = header.get(key)
            if key == "config":
                diff = config_differences(got if isinstance(got, dict) else {}, want)
                if diff:
                    raise CheckpointError(
                        f"{where}: written with another config "
                        f"({differ_phrase(diff, trees=(got, want))})"
                    )
            elif key not in header:
                raise CheckpointError(
                    f"{where}: written without {key!r} (by another version of uavmeta?), "
                    f"which this run has as {spelled_value(want)}; start the run again with "
                    "--force"
                )
            elif got != want:
                raise CheckpointError(
                    f"{where}: {key} is {spelled_value(got)}, this run has {spelled_value(want)}"
                )
        leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
        values = []
        try:
            for p, leaf in leaves:
                name = f"state/{jax.tree_util.keystr(p)}"
                if name not in z.files:
                    raise CheckpointError(f"{where}: missing {name}")
                arr = z[name]
                if arr.shape != tuple(leaf.shape) or arr.dtype != np.dtype(leaf.dtype):
                    raise CheckpointError(
                        f"{where}: {name} is {arr.dtype}{list(arr.shape)}, "
                        f"expected {np.dtype(leaf.dtype)}{list(leaf.shape)}"
                    )
                if arr.dtype.kind == "f" and not _finite_as_saved(name, arr):
                    # saved state is as the non-finite guard left it, so this is damage:
                    # resumed, it would read as a divergence of the run
                    raise CheckpointError(f"{where}: {name} holds NaN or inf (a damaged file)")
                values.append(arr)
            metrics = {
                k.removeprefix("metrics/"): z[k] for k in z.files if k.startswith("metrics/")
            }
        except CheckpointError:
            raise
        except NPZ_UNREADABLE as err:
            raise CheckpointError(
                f"{where}: unreadable (truncated: {type(err).__name__})"
            ) from None
    return header, jax.tree_util.tree_unflatten(treedef, values), metrics
