"""Shared pieces of the learning benchmarks (quality.py, ablation.py, lr_sweep.py).

`train_variant` trains one configuration on a list of seeds (all seeds vmapped in one
jit) and summarises every seed's curve the way run directories do: final G = mean G of
the last 10% of the iterations, convergence iteration by the rule of docs/learning.md.
`oracle_table` returns the oracle's G of each seed's world, cached in a JSON file keyed
by the world's config, the time limit and a digest of the oracle's source, so a rerun
costs nothing unless one of them changes.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from datetime import UTC, datetime
from pathlib import Path

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", "/tmp/jaxcache")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from uavmeta.config import load_config  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def train_variant(
    preset: str, overrides: list[str], seeds, iterations: int | None = None, extra=()
):
    """Train ``load_config(preset, overrides)`` on `seeds` (its own ``algo`` section).

    Returns ``{"final_G": [S], "converged": [S] (iteration or None), "wall_s": float,
    "trained_utc": str, "cpu": dict}``: the wall time including compilation, when the
    run ended, and the CPU it ran on (`uavmeta._host.cpu_info`: the same code gives
    other numbers on another kind of CPU); and for each metric name in `extra` (e.g.
    ``"entropy"``) its mean over seeds and the last 10% of the iterations (a float).
    """
    from uavmeta._host import cpu_info
    from uavmeta.algos.train import train_seeds
    from uavmeta.runner.metrics import convergence_iteration, tail_length, tail_mean

    cfg = load_config(preset, overrides)
    t0 = time.perf_counter()
    _, metrics = train_seeds(cfg, None, list(seeds), iterations=iterations)
    g = np.asarray(jax.block_until_ready(metrics["G"]))  # [S, I]
    wall = time.perf_counter() - t0
    out = {
        "final_G": [float(x) for x in tail_mean(g)],
        "converged": [convergence_iteration(c) for c in g],
        "wall_s": wall,
        "trained_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "cpu": dict(cpu_info()),
    }
    tail = tail_length(g.shape[1])
    for name in extra:  # one mean over every seed's last 10%, as before
        out[name] = float(np.asarray(metrics[name])[:, -tail:].mean())
    return out


def _oracle_digest() -> str:
    """sha256 of the sources the oracle's answer depends on (worlds, simulator, search)."""
    import uavmeta

    root = Path(uavmeta.__file__).resolve().parent
    files = sorted(
        [*root.glob("oracle/*.py"), *root.glob("scenario/*.py"), root / "env/reference.py"]
    )
    h = hashlib.sha256()
    for f in files:
        h.update(f.relative_to(root).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def oracle_table(
    preset: str,
    seeds,
    time_limit: float,
    cache: Path,
    any_version: bool = False,
    node_limit: int | None = None,
) -> dict[int, dict]:
    """The oracle's result for each seed's world: ``{seed: {"G", "upper_bound", "proven",
    "seconds"[, "nodes", "stopped_by"]}}``, from `cache` where present, else computed
    (`uavmeta oracle --preset PRESET --seed S --time-limit T [--node-limit N]` in-process)
    and added to it.

    Entries are keyed by the world's config, the oracle's source digest and the limits;
    with `any_version`, an entry computed by other oracle sources (same world and limits)
    is used too, and the digest it came from is printed. With a node limit that binds
    before the time limit, an entry does not depend on the machine's load."""
    from uavmeta.oracle import oracle_utility
    from uavmeta.scenario.instance import generate_instance

    cfg = load_config(preset)
    world = {k: cfg.model_dump(mode="json")[k] for k in ("world", "channel", "tasks")}
    key = hashlib.sha256(json.dumps(world, sort_keys=True).encode()).hexdigest()[:16]
    limits = f"{time_limit:g}s" + ("" if node_limit is None else f",{node_limit}n")
    tag = f"{key}/{_oracle_digest()}/{limits}"
    doc = json.loads(cache.read_text()) if cache.is_file() else {}
    entries = doc.setdefault(tag, {})
    out = {}
    for s in seeds:
        if str(s) not in entries and any_version:
            for other, found in doc.items():
                same = other.startswith(f"{key}/") and other.endswith(f"/{limits}")
                if same and str(s) in found:
                    print(f"oracle seed {s}: cached by oracle sources {other.split('/')[1]}")
                    out[int(s)] = found[str(s)]
                    break
            if int(s) in out:
                continue
        if str(s) not in entries:
            inst = generate_instance(cfg, int(s))
            res = oracle_utility(inst, time_limit=time_limit, node_limit=node_limit)
            entries[str(s)] = {
                "G": res.utility,
                "upper_bound": res.upper_bound,
                "proven": res.proven,
                "seconds": res.seconds,
                "nodes": res.nodes,
                "stopped_by": res.stopped_by,
            }
            save_results(cache, doc, sort_keys=True)
            print(
                f"oracle seed {s}: G {res.utility:.4f} ({res.seconds:.0f} s, "
                f"stopped by {res.stopped_by})",
                flush=True,
            )
        out[int(s)] = entries[str(s)]
    return out


def load_results(path: Path, keep: bool, **identity) -> dict:
    """The results document of a benchmark that trains rows: the one in `path` when `keep`
    is true and it was made with the same `identity` (e.g. ``iterations=2000,
    seeds=[0, ..., 9]``), else a fresh one; `identity` and ``preset: paper`` are set in
    it. Its rows (``doc["rows"]``) are then the ones a rerun may skip."""
    doc = json.loads(path.read_text()) if keep and path.is_file() else {}
    if any(doc.get(k) != v for k, v in identity.items()):
        doc = {}
    doc.update({**identity, "preset": "paper"})
    doc.setdefault("rows", {})
    return doc


def save_results(path: Path, doc: dict, sort_keys: bool = False) -> None:
    """Write `doc` as strict JSON to `path` atomically (`uavmeta._io.write_bytes_atomic`),
    so an interrupted benchmark leaves the previous file or the new one, never half of
    one; a NaN (an interval there is not) is null, as in every file the package writes."""
    from uavmeta._io import json_safe, write_bytes_atomic

    text = json.dumps(json_safe(doc), indent=1, sort_keys=sort_keys, allow_nan=False)
    write_bytes_atomic((text + "\n").encode(), path)


def mean_ci(values, bounds=None) -> str:
    """``0.812 [0.790, 0.834]``: mean and 95% t-interval over seeds (clipped to `bounds`
    when given: `g_ci` for G)."""
    from uavmeta.stats import mean_ci95

    m, lo, hi = mean_ci95([float(v) for v in values], bounds)
    return f"{m:.3f} [{lo:.3f}, {hi:.3f}]"


def g_ci(values) -> str:
    """`mean_ci` of values of G, the interval clipped to [0, 1] as the package's are."""
    from uavmeta.stats import G_BOUNDS

    return mean_ci(values, G_BOUNDS)
