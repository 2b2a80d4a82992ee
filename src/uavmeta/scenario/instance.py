"""Instance files: the JSON interchange of docs/model.md section 7.

An `Instance` is one fully specified world (layout, realization, optional plans) in
float64 numpy arrays. `parse_instance` validates a decoded JSON document and raises
`InstanceError` naming the first offending key; nothing is returned half-checked.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from uavmeta._io import write_json_atomic
from uavmeta.config import MAX_CLUSTERS, MAX_DRONES, MAX_STEPS, check_seed_value

__all__ = [
    "Instance",
    "DOCUMENT_KEYS",
    "InstanceError",
    "USER_KEYS",
    "generate_instance",
    "instance_from_arrays",
    "instance_from_json",
    "instance_to_dict",
    "load_instance",
    "parse_instance",
    "save_instance",
]


class InstanceError(ValueError):
    """An instance document that breaks docs/model.md section 7.3; the message names the key."""


@dataclasses.dataclass(frozen=True)
class Instance:
    """One world, SI units, float64. Shapes: C clusters, N drones, U users."""

    mission_time: float  # T, s
    max_steps: int  # K
    speed: float  # V, m/s
    service_radius: float  # d_r, m
    origin: np.ndarray  # [2] m
    clusters: np.ndarray  # [C, 2] m
    altitudes: np.ndarray  # [N] m
    user_cluster: np.ndarray  # [U] int
    user_xy: np.ndarray  # [U, 2] m
    active: np.ndarray  # [U] bool
    request_time: np.ndarray  # [U] s
    bits: np.ndarray  # [U] bits
    rate: np.ndarray  # [U, N] bit/s
    plans: tuple[tuple[int, ...], ...] | None = None  # one cluster list per drone

    @property
    def n_drones(self) -> int:
        """N, the number of drones."""
        return int(self.altitudes.shape[0])

    @property
    def n_clusters(self) -> int:
        """C, the number of clusters."""
        return int(self.clusters.shape[0])

    @property
    def n_users(self) -> int:
        """U, the number of users over all clusters."""
        return int(self.user_cluster.shape[0])

    def with_plans(self, plans) -> Instance:
        """A copy with `plans` (one cluster list per drone) attached."""
        plans = tuple(tuple(int(c) for c in p) for p in plans)
        return dataclasses.replace(self, plans=plans)


DOCUMENT_KEYS = ("T", "K", "V", "d_r", "origin", "clusters", "altitudes", "users", "plans")
"""The keys of an instance document (docs/model.md section 7.1); only ``plans`` may be
left out."""

USER_KEYS = ("cluster", "xy", "active", "t", "b", "rate")
"""The keys of each entry of ``users``, all required."""

RADIUS_SLACK = 1e-3
"""How far past `d_r` (as a fraction of it) a user may lie from its cluster's centre,
beside the float32 rounding of generated positions (`COORDINATE_SLACK`): room for
rounding, not for another world."""

COORDINATE_SLACK = 1e-6
"""Rounding allowed in that check per metre of the coordinates' size: a generated
position is float32, whose rounding grows with the coordinate (about 6e-8 of it per
axis), not with `d_r`, so a file that `uavmeta instance` writes always reads back."""


def _no_unknown_keys(doc: dict, known: tuple[str, ...], where: str = "") -> None:
    """`InstanceError` naming the first key of `doc` that is not in `known` (a typo such
    as ``plan`` for ``plans`` would otherwise be read as "no plans")."""
    import difflib

    for key in doc:
        if key not in known:
            near = difflib.get_close_matches(str(key), known, n=1)
            hint = f"did you mean {near[0]!r}?" if near else f"the keys are {', '.join(known)}"
            shown = key if isinstance(key, str) and key.isidentifier() else repr(key)
            raise InstanceError(f"{where}{shown}: unknown key ({hint})")


def _integer(x: Any) -> int | None:
    """`x` as an int when it is an integral JSON number (JSON has one number type, so
    4.0 is 4, for `K` and every index alike), else None."""
    if isinstance(x, bool) or not isinstance(x, int | float):
        return None
    if isinstance(x, float) and not x.is_integer():  # also refuses inf and NaN
        return None
    return int(x)


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _as_float(x: int | float) -> float:
    """`x` as a float; an integer too large for one (JSON allows 1 followed by 400
    zeros) becomes inf, which the callers refuse as not finite."""
    try:
        return float(x)
    except OverflowError:
        return math.inf


def _number(
    doc: dict, key: str, where: str | None = None, *, positive: bool = False, nonneg: bool = False
) -> float:
    name = where or key
    if key not in doc:
        raise InstanceError(f"{name}: missing")
    x = doc[key]
    if not _is_number(x):
        raise InstanceError(f"{name}: expected a number, got {x!r}")
    x = _as_float(x)
    if not math.isfinite(x):
        raise InstanceError(f"{name}: must be finite, got {x!r}")
    if positive and x <= 0:
        raise InstanceError(f"{name}: must be positive, got {x!r}")
    if nonneg and x < 0:
        raise InstanceError(f"{name}: must be non-negative, got {x!r}")
    return x


def _point(x: Any, name: str) -> list[float]:
    if not isinstance(x, list) or len(x) != 2:
        raise InstanceError(f"{name}: expected a point [x, y], got {x!r}")
    for v in x:
        if not _is_number(v) or not math.isfinite(_as_float(v)):
            raise InstanceError(f"{name}: coordinates must be finite numbers, got {x!r}")
    return [float(x[0]), float(x[1])]


def _list(doc: dict, key: str, name: str | None = None) -> list:
    name = name or key
    if key not in doc:
        raise InstanceError(f"{name}: missing")
    if not isinstance(doc[key], list):
        raise InstanceError(f"{name}: expected a list, got {type(doc[key]).__name__}")
    return doc[key]


def parse_instance(doc: Any) -> Instance:
    """Validate a decoded JSON document (docs/model.md section 7) into an `Instance`."""
    if not isinstance(doc, dict):
        raise InstanceError(f"document: expected a JSON object, got {type(doc).__name__}")
    _no_unknown_keys(doc, DOCUMENT_KEYS)
    mission_time = _number(doc, "T", positive=True)
    if "K" not in doc:
        raise InstanceError("K: missing")
    k = _integer(doc["K"])
    if k is None:
        raise InstanceError(f"K: expected an integer, got {doc['K']!r}")
    if not 1 <= k <= MAX_STEPS:
        raise InstanceError(f"K: must be in 1..{MAX_STEPS}, got {doc['K']!r}")
    speed = _number(doc, "V", positive=True)
    service_radius = _number(doc, "d_r", positive=True)
    if "origin" not in doc:
        raise InstanceError("origin: missing")
    origin = _point(doc["origin"], "origin")
    clusters = [_point(p, f"clusters[{i}]") for i, p in enumerate(_list(doc, "clusters"))]
    if not 1 <= len(clusters) <= MAX_CLUSTERS:
        raise InstanceError(f"clusters: 1 to {MAX_CLUSTERS} are allowed, got {len(clusters)}")
    altitudes = []
    alt_list = _list(doc, "altitudes")
    for i in range(len(alt_list)):
        altitudes.append(_number({"h": alt_list[i]}, "h", f"altitudes[{i}]", positive=True))
    if not 1 <= len(altitudes) <= MAX_DRONES:
        raise InstanceError(
            f"altitudes: one per drone, 1 to {MAX_DRONES} drones, got {len(altitudes)}"
        )
    n_c, n_d = len(clusters), len(altitudes)

    users = _list(doc, "users")
    user_cluster, user_xy, active, req, bits, rate = [], [], [], [], [], []
    for i, u in enumerate(users):
        w = f"users[{i}]"
        if not isinstance(u, dict):
            raise InstanceError(f"{w}: expected an object, got {u!r}")
        _no_unknown_keys(u, USER_KEYS, f"{w}.")
        if "cluster" not in u:
            raise InstanceError(f"{w}.cluster: missing")
        c = _integer(u["cluster"])
        if c is None or not 0 <= c < n_c:
            raise InstanceError(
                f"{w}.cluster: expected an index in 0..{n_c - 1}, got {u['cluster']!r}"
            )
        if "xy" not in u:
            raise InstanceError(f"{w}.xy: missing")
        xy = _point(u["xy"], f"{w}.xy")
        away = math.dist(xy, clusters[c])
        size = max(abs(v) for v in (*xy, *clusters[c]))
        if away > service_radius * (1 + RADIUS_SLACK) + COORDINATE_SLACK * size:
            raise InstanceError(
                f"{w}.xy: {away:.6g} m from the centre of cluster {c}, beyond d_r = "
                f"{service_radius:g} m (every user lies within d_r of its cluster)"
            )
        if "active" not in u:
            raise InstanceError(f"{w}.active: missing")
        if not isinstance(u["active"], bool):
            raise InstanceError(f"{w}.active: expected true or false, got {u['active']!r}")
        t = _number(u, "t", f"{w}.t", nonneg=True)
        b = _number(u, "b", f"{w}.b", positive=True)
        r = _list(u, "rate", f"{w}.rate")
        if len(r) != n_d:
            raise InstanceError(f"{w}.rate: expected {n_d} rates (one per drone), got {len(r)}")
        rr = [_number({"r": x}, "r", f"{w}.rate[{j}]", positive=True) for j, x in enumerate(r)]
        user_cluster.append(c)
        user_xy.append(xy)
        active.append(u["active"])
        req.append(t)
        bits.append(b)
        rate.append(rr)

    plans = None
    if "plans" in doc and doc["plans"] is not None:
        raw = _list(doc, "plans")
        if len(raw) != n_d:
            raise InstanceError(f"plans: expected {n_d} lists (one per drone), got {len(raw)}")
        plans = []
        for n, p in enumerate(raw):
            if not isinstance(p, list):
                raise InstanceError(f"plans[{n}]: expected a list of cluster indices, got {p!r}")
            indices = [_integer(c) for c in p]
            for j, (c, index) in enumerate(zip(p, indices, strict=True)):
                if index is None or not 0 <= index < n_c:
                    raise InstanceError(
                        f"plans[{n}][{j}]: expected a cluster index in 0..{n_c - 1}, got {c!r}"
                    )
            plans.append(tuple(indices))
        plans = tuple(plans)

    f64 = np.float64
    return Instance(
        mission_time=mission_time,
        max_steps=int(k),
        speed=speed,
        service_radius=service_radius,
        origin=np.asarray(origin, f64),
        clusters=np.asarray(clusters, f64).reshape(n_c, 2),
        altitudes=np.asarray(altitudes, f64),
        user_cluster=np.asarray(user_cluster, np.int64),
        user_xy=np.asarray(user_xy, f64).reshape(-1, 2),
        active=np.asarray(active, bool),
        request_time=np.asarray(req, f64),
        bits=np.asarray(bits, f64),
        rate=np.asarray(rate, f64).reshape(-1, n_d),
        plans=plans,
    )


class _DuplicateKey(Exception):
    def __init__(self, key: str):
        super().__init__(key)
        self.key = key


def _unique_keys(pairs: list) -> dict:
    """A JSON object as a dict; `_DuplicateKey` for a key given twice (json keeps the
    last one, so a second ``"K"`` would silently win)."""
    out = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(key)
        out[key] = value
    return out


def load_instance(path: str | os.PathLike) -> Instance:
    """Read and validate an instance file; `InstanceError` names the offending key."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise InstanceError(f"file: cannot read {str(p)!r} ({err.strerror})") from None
    except UnicodeDecodeError as err:
        msg = f"file: {str(p)!r} is not JSON (not UTF-8 text: byte {err.start})"
        raise InstanceError(msg) from None
    return instance_from_json(text, repr(str(p)))


def instance_from_json(text: str, source: str = "the instance") -> Instance:
    """Parse and validate the JSON `text` of an instance (docs/model.md section 7), read
    from `source` (named in messages: a quoted path, ``stdin``); `InstanceError` names
    the offending key."""
    try:
        # NaN and Infinity literals decode to floats; parse_instance then refuses them
        # by key, like every other non-finite number.
        doc = json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as err:
        msg = f"file: {source} is not JSON ({err.msg}, line {err.lineno})"
        raise InstanceError(msg) from None
    except _DuplicateKey as err:
        raise InstanceError(
            f"file: {source}: key {err.key!r} given twice; give each key once"
        ) from None
    except ValueError as err:  # an integer of more than 4300 digits, say
        raise InstanceError(f"file: {source} is not an instance ({err})") from None
    except RecursionError:
        raise InstanceError(f"file: {source} is nested too deeply to be an instance") from None
    return parse_instance(doc)


def instance_to_dict(inst: Instance) -> dict:
    """The docs/model.md section 7 document of an instance (plain Python types)."""
    doc = {
        "T": float(inst.mission_time),
        "K": int(inst.max_steps),
        "V": float(inst.speed),
        "d_r": float(inst.service_radius),
        "origin": [float(v) for v in inst.origin],
        "clusters": inst.clusters.astype(float).tolist(),
        "altitudes": inst.altitudes.astype(float).tolist(),
        "users": [
            {
                "cluster": int(inst.user_cluster[u]),
                "xy": inst.user_xy[u].astype(float).tolist(),
                "active": bool(inst.active[u]),
                "t": float(inst.request_time[u]),
                "b": float(inst.bits[u]),
                "rate": inst.rate[u].astype(float).tolist(),
            }
            for u in range(inst.n_users)
        ],
    }
    if inst.plans is not None:
        doc["plans"] = [list(p) for p in inst.plans]
    return doc


def save_instance(inst: Instance, path: str | os.PathLike) -> None:
    """Write an instance atomically (a temporary file renamed into place)."""
    write_json_atomic(instance_to_dict(inst), path)


def instance_from_arrays(*, layout, realization, world, origin=(0.0, 0.0), plans=None) -> Instance:
    """An `Instance` from a sampled `Layout` and `Realization` (jax or numpy arrays)."""
    f64 = np.float64
    return Instance(
        mission_time=float(world.mission_time),
        max_steps=int(world.max_steps),
        speed=float(world.speed),
        service_radius=float(world.service_radius),
        origin=np.asarray(origin, f64),
        clusters=np.asarray(layout.clusters, f64),
        altitudes=np.asarray(layout.altitudes, f64),
        user_cluster=np.asarray(layout.user_cluster, np.int64),
        user_xy=np.asarray(layout.user_xy, f64),
        active=np.asarray(realization.active, bool),
        request_time=np.asarray(realization.request_time, f64),
        bits=np.asarray(realization.bits, f64),
        rate=np.asarray(realization.rate, f64),
        plans=None if plans is None else tuple(tuple(int(c) for c in p) for p in plans),
    )


def generate_instance(cfg, seed: int) -> Instance:
    """A random instance of config `cfg`: layout, task and realization from `seed`.

    The draws are `uavmeta.scenario.worlds.seed_world` of ``key(seed)``, so a seed names
    one world reproducibly across engines and commands. seed: an integer in
    0..2**32-1, else `ValueError`.
    """
    import jax

    from uavmeta.scenario.worlds import seed_world

    layout, _, realization = seed_world(jax.random.key(check_seed_value(seed)), cfg)
    return instance_from_arrays(layout=layout, realization=realization, world=cfg.world)
