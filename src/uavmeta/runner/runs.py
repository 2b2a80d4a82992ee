"""Runs on disk: train every seed, write a self-describing directory, load it back.

A run directory holds:

- ``run.json``: what ran (algorithm, seeds, iterations, preset and overrides, versions,
  wall time, the command) and a summary (final G, convergence per seed);
- ``config.yaml``: the resolved configuration (every field);
- ``metrics.parquet``: one row per seed and iteration;
- ``params.npz``: the final parameters, one array per leaf (leading seed axis), named by
  their path in the parameter tree;
- ``curve.png``: the learning curve, mean and 95% band over seeds.

The directory is written under a temporary name beside the target and renamed into
place, so an interrupted run leaves nothing half-written under the target name.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np
import pandas as pd
import yaml

from uavmeta._io import write_bytes_atomic, write_json_atomic

__all__ = ["Run", "evaluate_run", "load_run", "run_summary", "save_run", "train_run"]


@dataclasses.dataclass(frozen=True)
class Run:
    """A run loaded from disk."""

    path: Path
    cfg: object  # uavmeta.config.Config
    algo: str
    seeds: tuple[int, ...]
    params: object  # parameter tree, leaves [S, ...] ({} for heuristics)
    metrics: pd.DataFrame  # one row per (seed, iteration)
    info: dict  # run.json


def _param_template(cfg, algo: str, seeds):
    from uavmeta.algos.networks import net_spec
    from uavmeta.algos.train import get_algorithm, seed_keys

    algorithm = get_algorithm(algo)
    spec = net_spec(cfg)
    keys = seed_keys(seeds)
    return jax.eval_shape(jax.vmap(lambda k: algorithm.init(jax.random.fold_in(k, 3), spec)), keys)


def _flat_params(params) -> dict[str, np.ndarray]:
    leaves = jax.tree_util.tree_flatten_with_path(params)[0]
    return {jax.tree_util.keystr(path): np.asarray(x) for path, x in leaves}


def run_summary(table: pd.DataFrame) -> dict:
    """Final G (mean of the last 10% of iterations) and the convergence iteration of
    every seed, with their means and 95% intervals over seeds."""
    from uavmeta.runner.metrics import convergence_iteration, mean_ci95

    finals, convs = [], []
    for _, g in table.sort_values("iteration").groupby("seed"):
        curve = g["G"].to_numpy()
        tail = max(1, int(round(0.1 * curve.size)))
        finals.append(float(curve[-tail:].mean()))
        convs.append(convergence_iteration(curve))
    m, lo, hi = mean_ci95(finals)
    conv = [c for c in convs if c is not None]
    cm, clo, chi = mean_ci95(conv) if conv else (float("nan"),) * 3
    return {
        "final_G": finals,
        "final_G_mean": m,
        "final_G_ci95": [lo, hi],
        "convergence_iteration": convs,
        "converged_seeds": len(conv),
        "convergence_mean": cm,
        "convergence_ci95": [clo, chi],
    }


def save_run(out, cfg, algo: str, seeds, params, metrics, info: dict, force: bool = False):
    """Write a run directory at `out` atomically (see the module docstring).

    metrics: the metrics pytree of `uavmeta.algos.train.train_seeds` (leaves [S, I, ...]).
    Raises FileExistsError when `out` exists and `force` is False.
    """
    from uavmeta.runner.metrics import metrics_table
    from uavmeta.runner.plots import plot_learning_curve

    out = Path(out)
    if out.exists() and not force:
        raise FileExistsError(f"{out} exists")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        table = metrics_table(metrics, seeds)
        summary = run_summary(table)
        write_bytes_atomic(
            yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False).encode(),
            tmp / "config.yaml",
        )
        metrics_file = "metrics.parquet"
        table.to_parquet(tmp / metrics_file, index=False)
        np.savez(tmp / "params.npz", **_flat_params(params))
        plot_learning_curve(table, tmp / "curve.png", title=f"{algo}, {len(list(seeds))} seeds")
        doc = {
            "algo": algo,
            "seeds": [int(s) for s in seeds],
            "iterations": int(table["iteration"].max()),
            "episodes_per_iteration": cfg.train.episodes_per_iteration,
            "mode": cfg.tasks.mode,
            "metrics": metrics_file,
            **info,
            "summary": summary,
        }
        write_json_atomic(doc, tmp / "run.json")
        for f in tmp.iterdir():
            f.chmod(0o644)
        tmp.chmod(0o755)
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return doc


def train_run(
    cfg,
    algo: str,
    seeds,
    out,
    *,
    info: dict | None = None,
    force: bool = False,
    progress: bool = True,
):
    """Train `algo` on every seed (``jit(vmap(train))``) and `save_run` the result.

    Shows a tqdm bar on stderr when `progress`. Returns the run.json document.
    """
    from uavmeta.algos.train import train_seeds

    seeds = [int(s) for s in seeds]
    n_iter = cfg.train.iterations
    bar = None
    callback = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_iter, desc=f"train {algo}", unit="it", file=sys.stderr)

        def callback(i):
            i = int(np.max(i)) + 1
            if i > bar.n:
                bar.update(i - bar.n)

    t0 = time.perf_counter()
    try:
        params, metrics = train_seeds(cfg, algo, seeds, progress=callback)
        metrics = jax.tree.map(np.asarray, metrics)
        params = jax.tree.map(np.asarray, params)
    finally:
        if bar is not None:
            bar.update(n_iter - bar.n)
            bar.close()
    wall = time.perf_counter() - t0
    meta = {
        "wall_s": wall,
        "versions": {"uavmeta": _version(), "jax": jax.__version__},
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        **(info or {}),
    }
    return save_run(out, cfg, algo, seeds, params, metrics, meta, force=force)


def _version() -> str:
    from uavmeta import __version__

    return __version__


def load_run(path) -> Run:
    """Load a run directory written by `save_run` (config, metrics, parameters)."""
    from uavmeta.config import config_from_dict

    path = Path(path)
    info = json.loads((path / "run.json").read_text())
    cfg = config_from_dict(yaml.safe_load((path / "config.yaml").read_text()))
    seeds = tuple(int(s) for s in info["seeds"])
    mfile = path / info.get("metrics", "metrics.parquet")
    table = pd.read_parquet(mfile)
    template = _param_template(cfg, info["algo"], seeds)
    with np.load(path / "params.npz") as z:
        stored = {k: z[k] for k in z.files}
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    values = []
    for p, leaf in leaves:
        name = jax.tree_util.keystr(p)
        if name not in stored or stored[name].shape != leaf.shape:
            raise ValueError(f"params.npz: leaf {name} missing or of the wrong shape")
        values.append(stored[name])
    params = jax.tree_util.tree_unflatten(treedef, values)
    return Run(path, cfg, info["algo"], seeds, params, table, info)


def evaluate_run(run: Run, episodes: int, eval_seed: int = 0, map_path=None) -> dict:
    """G of `episodes` fresh episodes per seed with the run's final parameters.

    Returns ``{"algo", "G_mean", "G_ci95": [lo, hi], "episodes", "seeds"}`` where the
    mean and interval are over seeds of each seed's mean G. With `map_path`, draws the
    first episode of the first seed on its map (PNG).
    """
    from uavmeta.algos.train import evaluate_params, seed_env, seed_keys
    from uavmeta.runner.metrics import mean_ci95

    g, eps = evaluate_params(
        run.cfg, run.algo, run.params, run.seeds, episodes, eval_seed=eval_seed
    )
    per_seed = np.asarray(g).mean(axis=1)
    m, lo, hi = mean_ci95(per_seed)
    if map_path is not None:
        from uavmeta.runner.plots import plot_trajectories

        layout, _, env = seed_env(seed_keys(run.seeds[:1])[0], run.cfg)
        first = jax.tree.map(lambda x: x[0], eps)
        plot_trajectories(
            first,
            layout,
            map_path,
            user_index=env.user_index,
            title=f"{run.algo}, seed {run.seeds[0]}: G = {float(first.utility):.3f}",
        )
    return {
        "algo": run.algo,
        "G_mean": m,
        "G_ci95": [lo, hi],
        "episodes": int(episodes),
        "seeds": len(run.seeds),
    }
