"""Sweeps: a grid of training runs (algorithms x drone counts x presets x seeds x any
config fields) run as Ray tasks, merged into one tidy table and a summary figure.

A grid file (YAML, `load_grid`; docs/scale.md shows one)::

    algorithms: [vdrl, iac, greedy]   # required
    presets: [paper]                  # default [paper]; a YAML path is read from the grid's folder
    n_drones: [2, 5]                  # default: the preset's
    seeds: 4                          # a count (seeds 0..3) or a list of seeds
    iterations: 200                   # default: the preset's train.iterations
    set: [train.episodes_per_iteration=4]   # overrides applied to every cell
    grid:                             # more axes: config field -> values
      train.actor_lr: [0.001, 0.003]

A cell is one (preset, algorithm, drone count, value of every extra axis); its seeds
train together in one Ray task as a jitted, vmapped batch
(`uavmeta.algos.train.make_train`). The driver writes each finished cell atomically to
``OUT/cells/<cell id>/`` (cell.json, metrics.parquet), so a re-run skips every cell
already there with the same identity (config, algorithm, seeds) and runs only the rest;
an interrupted sweep loses only the cells in flight. Tasks return their metrics to the
driver, so workers need no shared disk. At the end ``OUT/results.parquet`` and
``results.csv`` hold one row per cell and seed (final G, convergence iteration, wall
time, ...) and ``OUT/summary.png`` shows final G against the drone count.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, field_validator

from uavmeta._io import (
    json_bytes,
    parquet_bytes,
    read_parquet,
    write_bytes_atomic,
    write_json_atomic,
)
from uavmeta.config import SEED_LIMIT

__all__ = [
    "Cell",
    "SweepError",
    "SweepGrid",
    "cell_rows",
    "diverged_phrase",
    "expand_cells",
    "grid_path",
    "in_process_executor",
    "load_grid",
    "pending_cells",
    "plot_sweep",
    "ray_executor",
    "run_cell",
    "run_sweep",
    "sweep_figure",
]

CELLS_DIR = "cells"
RESULTS = "results.parquet"


class SweepError(ValueError):
    """A grid file or grid cell that cannot be used (one-line message naming the key)."""


class SweepGrid(BaseModel):
    """A sweep's grid (module docstring), validated; never mutated."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=False)

    algorithms: list[str] = Field(min_length=1)
    """Algorithms to train (uavmeta train --algo names)."""
    presets: list[str] = Field(default=["paper"], min_length=1)
    """Presets (names or YAML files), each a base config."""
    n_drones: list[int] | None = Field(default=None, min_length=1)
    """Drone counts N (world.n_drones); None: the preset's."""
    seeds: int | list[int] = 4
    """A count S (seeds 0..S-1) or the list of seeds; every cell trains them all."""
    iterations: int | None = Field(default=None, ge=1)
    """train.iterations of every cell; None: the preset's."""
    set: list[str] = []
    """``section.field=value`` overrides applied to every cell (as --set)."""
    grid: dict[str, list[Any]] = {}
    """Further axes: dotted config field -> the values it takes."""

    @field_validator("n_drones", "seeds", "iterations", mode="before")
    @classmethod
    def _no_boolean_for_a_number(cls, value: Any) -> Any:
        # `iterations: yes` must be refused, as presets and --set refuse it
        from uavmeta.config import YAML_BOOLEANS, first_boolean

        if found := first_boolean(value):
            where, word = found
            raise ValueError(f"{where}={word}: expected a number, got a boolean ({YAML_BOOLEANS})")
        return value

    @field_validator("algorithms")
    @classmethod
    def _known(cls, names: list[str]) -> list[str]:
        from uavmeta.algos.train import ALGORITHMS

        for i, name in enumerate(names):
            if name not in ALGORITHMS:
                raise ValueError(
                    f"[{i}]={name!r}: unknown algorithm; allowed: {', '.join(ALGORITHMS)}"
                )
        if len(set(names)) != len(names):
            raise ValueError("lists an algorithm twice")
        return names

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, seeds):
        if isinstance(seeds, int):
            if seeds < 1:
                raise ValueError(f"={seeds}: a seed count must be at least 1")
            return seeds
        if not seeds:
            raise ValueError("=[]: give at least one seed")
        if any(not 0 <= s < SEED_LIMIT for s in seeds) or len(set(seeds)) != len(seeds):
            raise ValueError(f"={seeds}: seeds must be distinct integers in 0..2**32-1")
        return seeds

    @field_validator("presets")
    @classmethod
    def _distinct_presets(cls, presets: list[str]) -> list[str]:
        # a repeated cell would train twice and count its seeds twice in the table
        if len(set(presets)) != len(presets):
            raise ValueError(f"={presets}: lists a preset twice")
        return presets

    @field_validator("n_drones")
    @classmethod
    def _distinct_counts(cls, counts):
        if counts is not None and len(set(counts)) != len(counts):
            raise ValueError(f"={counts}: lists a drone count twice")
        return counts

    @field_validator("grid")
    @classmethod
    def _axes(cls, grid: dict[str, list[Any]]):
        reserved = {
            "world.n_drones": "n_drones",
            "train.iterations": "iterations",
            "algo.name": "algorithms",
        }
        for key, values in grid.items():
            if key in reserved:
                raise ValueError(f".{key}: use the top-level key {reserved[key]}: instead")
            if "." not in key:
                raise ValueError(f".{key}: expected a dotted config field (section.field)")
            if key.startswith("run."):  # the cell's identity leaves `run` out
                raise ValueError(
                    f".{key}: run.* fields do not change what a cell trains, so they make "
                    "no axis; give them under set:"
                )
            if not values:
                raise ValueError(f".{key}: give at least one value")
            spelled = [json.dumps(v, sort_keys=True, default=str) for v in values]
            if len(set(spelled)) != len(spelled):
                raise ValueError(f".{key}={values}: lists a value twice")
        return grid

    _folder: Path | None = PrivateAttr(default=None)
    """The grid file's folder (`load_grid`): relative preset paths are read from it."""

    def seed_list(self) -> list[int]:
        """The seeds every cell trains."""
        return list(range(self.seeds)) if isinstance(self.seeds, int) else list(self.seeds)


def _error_line(err: ValidationError, source: str) -> str:
    """One line naming each offending key of a grid file."""
    parts = []
    for e in err.errors():
        loc = ""
        for part in e["loc"]:
            loc += f"[{part}]" if isinstance(part, int) else (f".{part}" if loc else str(part))
        msg = " ".join(str(e["msg"]).split()).removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            fields = ", ".join(SweepGrid.model_fields)
            parts.append(f"{loc}: unknown key (allowed: {fields})")
        elif e["type"] == "missing":
            parts.append(f"{loc}: required key missing")
        elif msg.startswith(("[", "=", ".")):
            parts.append(f"{loc}{msg}")
        else:
            parts.append(f"{loc}={e.get('input')!r}: {msg}")
    return f"{source}: " + "; ".join(parts)


def grid_path(name) -> Path:
    """The grid file `name` names: a path to a file, or the name of a grid that ships
    with the package (``tiny``: ``configs/sweeps/tiny.yaml``), as a preset is named.
    `SweepError` for a name that is neither."""
    from uavmeta.config import bundled_folder

    path = Path(name)
    if path.suffix in (".yaml", ".yml") or path.exists() or len(path.parts) != 1:
        return path
    folder = bundled_folder("configs")
    bundled = sorted(p.stem for p in (folder / "sweeps").glob("*.yaml")) if folder else []
    if str(name) in bundled:
        return folder / "sweeps" / f"{name}.yaml"
    raise SweepError(
        f"GRID: {str(name)!r} is neither a file nor a bundled grid "
        f"(bundled: {', '.join(bundled) or 'none'})"
    )


def load_grid(path) -> SweepGrid:
    """Read and validate a grid file (a path, or a bundled grid's name: `grid_path`);
    `SweepError` with one line naming the key."""
    from uavmeta.config import DuplicateKeyError, load_yaml_unique

    path = grid_path(path)
    source = str(path)
    try:
        tree = load_yaml_unique(path.read_text(encoding="utf-8"))
    except DuplicateKeyError as err:
        raise SweepError(f"{source}: {err.describe()}") from None
    except FileNotFoundError:
        raise SweepError(f"GRID: file {source!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SweepError(f"GRID: cannot read {source!r} ({err})") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise SweepError(f"{source}: not valid YAML{where}") from None
    if not isinstance(tree, dict):
        raise SweepError(f"{source}: expected a mapping of keys (algorithms:, seeds:, ...)")
    try:
        grid = SweepGrid.model_validate(tree)
    except ValidationError as err:
        raise SweepError(_error_line(err, source)) from None
    # A preset file is read from the grid's folder, as an `extends:` is from its file's.
    grid._folder = path.parent
    return grid


def _from(folder: Path | None, preset: str) -> str:
    """`preset` as given, or, for a relative YAML path, that path under `folder`."""
    p = Path(preset)
    if folder is not None and p.suffix in (".yaml", ".yml") and not p.is_absolute():
        return str(folder / p)
    return preset


@dataclasses.dataclass(frozen=True)
class Cell:
    """One cell of a sweep: a config, an algorithm and the seeds trained together."""

    algo: str
    preset: str
    n_drones: int
    axes: tuple[tuple[str, Any], ...]  # (field, value) of every extra axis
    overrides: tuple[str, ...]  # every --set applied to the preset
    seeds: tuple[int, ...]
    config: dict  # the resolved config (plain JSON types)

    @property
    def id(self) -> str:
        """Folder name: algorithm, preset, N and a hash of everything that makes the cell."""
        identity = json.dumps(self.identity(), sort_keys=True, default=str)
        digest = hashlib.sha256(identity.encode()).hexdigest()[:12]
        return f"{self.algo}-{Path(self.preset).stem}-N{self.n_drones}-{digest}"

    def identity(self) -> dict:
        """What a stored cell must match to be skipped (its config without ``run``)."""
        return {
            "algo": self.algo,
            "seeds": list(self.seeds),
            "config": {k: v for k, v in self.config.items() if k != "run"},
        }

    def label(self) -> str:
        """``vdrl paper N=2 train.actor_lr=0.001``."""
        extra = " ".join(f"{k}={v}" for k, v in self.axes)
        return f"{self.algo} {Path(self.preset).stem} N={self.n_drones}" + (
            f" {extra}" if extra else ""
        )


def expand_cells(grid: SweepGrid) -> list[Cell]:
    """Every cell of `grid`, each config resolved and validated (`SweepError` naming the
    cell and the field). Order: presets, algorithms, drone counts, extra axes."""
    from uavmeta.config import ConfigError, load_config

    axes = list(grid.grid.items())
    cells: list[Cell] = []
    by_id: dict[str, Cell] = {}
    for preset, algo in itertools.product(grid.presets, grid.algorithms):
        source = _from(grid._folder, preset)  # `preset` as the grid gives it names the cell
        try:
            base = load_config(source, tuple(grid.set))
        except ConfigError as err:
            raise SweepError(f"presets[{grid.presets.index(preset)}] or set: {err}") from None
        counts = grid.n_drones or [base.world.n_drones]
        for n, combo in itertools.product(counts, itertools.product(*(v for _, v in axes))):
            pairs = tuple((k, v) for (k, _), v in zip(axes, combo, strict=True))
            ov = [f"algo.name={algo}", *grid.set, f"world.n_drones={n}"]
            ov += [f"{k}={json.dumps(v, default=str)}" for k, v in pairs]  # a YAML date too
            if grid.iterations is not None:
                ov.append(f"train.iterations={grid.iterations}")
            label = Cell(algo, preset, n, pairs, (), (), {}).label()
            try:
                cfg = load_config(source, tuple(ov))
            except ConfigError as err:
                raise SweepError(f"cell {label}: {err}") from None
            cells.append(
                Cell(
                    algo=algo,
                    preset=preset,
                    n_drones=n,
                    axes=pairs,
                    overrides=tuple(ov),
                    seeds=tuple(grid.seed_list()),
                    config=cfg.model_dump(mode="json"),
                )
            )
            # Two spellings of one value (3000.0 and 3e3, 1 and 1.0, a preset by name and
            # by file) make one cell twice: it would train twice and count double.
            if (twin := by_id.setdefault(cells[-1].id, cells[-1])) is not cells[-1]:
                raise SweepError(
                    f"cells {twin.label()!r} and {cells[-1].label()!r} resolve to the same "
                    "config: a sweep trains each config once; remove one of the values"
                )
    return cells


def run_cell(algo: str, config: dict, seeds: list[int]) -> dict:
    """Train one cell: every seed at once, ``jit(vmap(train))``, compiled then run.

    Returns plain data for the driver: ``metrics`` (name -> array [S, I, ...]),
    ``compile_s`` and ``run_s`` (seconds), ``host`` and ``pid`` of the worker and the
    ``uavmeta`` version it ran. Runs in a Ray worker or in-process.
    """
    import os
    import platform

    import jax

    import uavmeta
    from uavmeta.algos.train import make_train, seed_keys
    from uavmeta.config import config_from_dict

    cfg = config_from_dict(config)
    keys = seed_keys(seeds)
    t0 = time.perf_counter()
    compiled = jax.jit(jax.vmap(make_train(cfg, algo))).lower(keys).compile()
    t1 = time.perf_counter()
    _, metrics = jax.block_until_ready(compiled(keys))
    t2 = time.perf_counter()
    return {
        "metrics": {k: np.asarray(v) for k, v in metrics.items()},
        "compile_s": t1 - t0,
        "run_s": t2 - t1,
        "host": platform.node(),
        "pid": os.getpid(),
        "uavmeta": uavmeta.__version__,
    }


def cell_rows(cell: Cell, result: dict) -> list[dict]:
    """One row per seed of a finished cell: the cell's coordinates, the seed, final G
    (mean of the last 10% of iterations), first G (of the first 10%), convergence
    iteration (None: not converged), iterations and the cell's times. A seed whose
    update produced a NaN or inf (the ``nonfinite`` metric) has ``diverged_at``, the
    first such iteration, a final G of NaN and no convergence iteration, as `uavmeta
    train` would stop it there; the others have ``diverged_at`` None."""
    from uavmeta.runner.metrics import convergence_iteration, tail_length, tail_mean

    g = np.asarray(result["metrics"]["G"], dtype=float)  # [S, I]
    codes = np.asarray(result["metrics"].get("nonfinite", np.zeros(g.shape, np.int32)))
    tail = tail_length(g.shape[1])
    rows = []
    for s, seed in enumerate(cell.seeds):
        bad = np.flatnonzero(codes[s])
        diverged_at = int(bad[0]) + 1 if bad.size else None
        rows.append(
            {
                "cell": cell.id,
                "algo": cell.algo,
                "preset": cell.preset,
                "n_drones": cell.n_drones,
                **{k: v for k, v in cell.axes},
                "seed": int(seed),
                "iterations": int(g.shape[1]),
                "final_G": float(tail_mean(g[s])) if diverged_at is None else math.nan,
                "first_G": float(g[s, :tail].mean()),
                "convergence_iteration": (
                    convergence_iteration(g[s]) if diverged_at is None else None
                ),
                "diverged_at": diverged_at,
                "wall_s": float(result["compile_s"] + result["run_s"]),
                "compile_s": float(result["compile_s"]),
                "run_s": float(result["run_s"]),
                "seeds_in_task": len(cell.seeds),
            }
        )
    return rows


def _write_cell(out: Path, cell: Cell, result: dict) -> list[dict]:
    """Write ``out/cells/<id>/`` atomically (cell.json, metrics.parquet); return its rows."""
    from uavmeta.runner.jobs import create_run_dir, in_use, release_run_dir
    from uavmeta.runner.metrics import metrics_table

    rows = cell_rows(cell, result)
    doc = {
        "identity": cell.identity(),
        "label": cell.label(),
        "preset": cell.preset,
        "overrides": list(cell.overrides),
        "axes": [[k, v] for k, v in cell.axes],
        "host": result["host"],
        "pid": result["pid"],
        "uavmeta": result["uavmeta"],
        "rows": rows,
    }
    files = {
        "cell.json": json_bytes(doc, default=str),
        "metrics.parquet": parquet_bytes(metrics_table(result["metrics"], cell.seeds)),
    }
    target = out / CELLS_DIR / cell.id
    if target.is_dir() and not (target / "cell.json").exists() and not in_use(target):
        # The folder is this cell's (its id names it) but not finished: without its
        # cell.json, `create_run_dir` would not know it as ours and refuse it forever.
        shutil.rmtree(target)
    create_run_dir(target, files, force=True)
    release_run_dir(target)  # written whole: a grid's cells hold no fds
    return rows


def diverged_phrase(rows: list[dict]) -> str | None:
    """What diverged in a cell's `cell_rows` (its first seed to, and how many), or None."""
    hit = [r for r in rows if r.get("diverged_at") is not None]
    if not hit:
        return None
    first = min(hit, key=lambda r: (r["diverged_at"], r["seed"]))
    return (
        f"non-finite values at iteration {first['diverged_at']} of seed {first['seed']} "
        f"({len(hit)} of {len(rows)} seeds diverged; final G n/a for them)"
    )


def _stored_rows(out: Path, cell: Cell) -> list[dict] | None:
    """The rows of a finished cell with the same identity, or None."""
    path = out / CELLS_DIR / cell.id / "cell.json"
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if doc.get("identity") != json.loads(json.dumps(cell.identity(), default=str)):
        return None
    try:  # a cell is finished with both of its files: a lost table means running it again
        read_parquet(path.parent / "metrics.parquet", columns=[])
    except Exception:  # noqa: BLE001 - missing, truncated or not Parquet: pyarrow's many errors
        return None
    rows = doc.get("rows")
    if not isinstance(rows, list):
        return rows
    if any("diverged_at" not in row for row in rows):  # written before sweeps marked it
        rows = _marked_diverged(rows, path.parent / "metrics.parquet")
    # The axes as this grid spells them (the identity matched, so they are the same
    # values): a cell written when YAML read `1e-3` as text must not put a string into
    # a column of floats.
    axes = dict(cell.axes)
    return [{**row, **axes} for row in rows]


def _marked_diverged(rows: list[dict], metrics_file: Path) -> list[dict]:
    """`rows` of a cell written before `cell_rows` marked divergence, marked from the
    ``nonfinite`` column of its metrics table as `cell_rows` marks them now."""
    try:
        table = read_parquet(metrics_file, columns=["seed", "iteration", "nonfinite"])
    except Exception:  # noqa: BLE001 - a table without the column: nothing to mark by
        return [{**row, "diverged_at": None} for row in rows]
    bad = table[table["nonfinite"] != 0]
    first = bad.groupby("seed")["iteration"].min().to_dict()
    out = []
    for row in rows:
        at = first.get(row.get("seed"))
        if at is None:
            out.append({**row, "diverged_at": None})
        else:
            out.append(
                {**row, "diverged_at": int(at), "final_G": math.nan, "convergence_iteration": None}
            )
    return out


def pending_cells(cells: list[Cell], out) -> list[Cell]:
    """The cells of `cells` not yet finished in the sweep folder `out`."""
    return [c for c in cells if _stored_rows(Path(out), c) is None]


ROW_COLUMNS = frozenset(
    {
        "cell",
        "algo",
        "preset",
        "n_drones",
        "seed",
        "iterations",
        "final_G",
        "first_G",
        "convergence_iteration",
        "diverged_at",
        "wall_s",
        "compile_s",
        "run_s",
        "seeds_in_task",
    }
)
"""The columns of `cell_rows` that every sweep's table has; the others are its `grid:`
axes, one column per field."""


def row_label(row, columns) -> str:
    """`Cell.label` of a results-table row (``vdrl paper N=2 train.actor_lr=0.001``):
    the table's other `columns` beside `ROW_COLUMNS` are the cell's axis values."""
    axes = tuple((c, row[c]) for c in columns if c not in ROW_COLUMNS)
    return Cell(row["algo"], row["preset"], row["n_drones"], axes, (), (), {}).label()


def plot_sweep(table: pd.DataFrame, path) -> None:
    """PNG at `path` of `sweep_figure`."""
    from uavmeta._plot import png_bytes

    write_bytes_atomic(png_bytes(sweep_figure(table)), path)


def sweep_figure(table: pd.DataFrame):
    """Matplotlib figure of a sweep's results table: final G (mean and 95% interval over
    seeds, clipped to [0, 1]) against the drone count, one panel per preset, one line
    per algorithm and value of the extra axes. Seeds that diverged have no final G: a
    line's label says how many, and a point whose seeds all diverged is not drawn."""
    from matplotlib.ticker import MaxNLocator

    from uavmeta._plot import new_figure
    from uavmeta.stats import G_BOUNDS, mean_ci95

    extra = [c for c in table.columns if c not in ROW_COLUMNS]
    presets = list(dict.fromkeys(table["preset"]))
    fig, axes = new_figure(1, len(presets), figsize=(5.5 * len(presets), 3.8), squeeze=False)
    for ax, preset in zip(axes[0], presets, strict=True):
        part = table[table["preset"] == preset]
        lines = list(part.groupby(["algo", *extra], sort=False, dropna=False))
        for i, (key, grp) in enumerate(lines):
            key = key if isinstance(key, tuple) else (key,)
            label = " ".join(
                [str(key[0]), *(f"{c}={v}" for c, v in zip(extra, key[1:], strict=True))]
            )
            n_div = int(grp["diverged_at"].notna().sum()) if "diverged_at" in grp else 0
            if n_div:
                label += f" ({n_div} of {len(grp)} seeds diverged)"
            shift = 0.05 * (i - (len(lines) - 1) / 2)  # lines at one N side by side, not on top
            xs, ms, lo, hi = [], [], [], []
            for n, g in grp.groupby("n_drones"):
                finals = g["final_G"].dropna()  # diverged seeds have no final G
                if finals.empty:
                    continue
                m, a, b = mean_ci95(finals, bounds=G_BOUNDS)
                xs.append(n + shift)
                ms.append(m)
                lo.append(m - a)
                hi.append(b - m)
            ax.errorbar(xs, ms, yerr=[lo, hi], marker="o", capsize=3, label=label)
        counts = sorted(set(part["n_drones"]))
        if len(counts) == 1:  # one drone count: an axis of fractional ticks around it
            ax.set_xlim(counts[0] - 1, counts[0] + 1)
            ax.set_xticks(counts)
        else:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(f"preset {Path(preset).stem}")
        ax.set_xlabel("drones N")
        ax.set_ylabel("final G (mean, 95% CI over seeds)")
        # A margin beyond [0, 1]: an interval clipped at 0 or 1 keeps its cap visible.
        ax.set_ylim(G_BOUNDS[0] - 0.03, G_BOUNDS[1] + 0.03)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return fig


def run_sweep(
    grid: SweepGrid,
    out,
    *,
    address: str | None = None,
    log=print,
    executor=None,
    tensorboard=None,
    cells: list[Cell] | None = None,
) -> dict:
    """Run every cell of `grid` not already finished in `out`, then merge.

    cells: `expand_cells` of `grid`, when the caller has them (a grid of thousands of
    cells takes tens of seconds to validate); None: expanded here.

    `executor(cells)` yields ``(cell, result or exception)`` as cells finish; the
    default, `ray_executor` of `address` (a running cluster ``HOST:PORT``, or None for
    ``RAY_ADDRESS`` when set, else a local instance started and stopped for the sweep),
    runs them as Ray tasks; `in_process_executor` runs them here, one after the other.
    Ray is not contacted when every cell is already done. Each finished cell is written
    at once; a failed one is reported and left for the next run. With `tensorboard` (a
    folder), each cell that runs is also logged there as it finishes, in ``<cell id>/``
    (its metrics.parquet as TensorBoard scalars:
    `uavmeta.runner.tensorboard.TensorBoardLog.log`, the mean over seeds per iteration);
    skipped cells were logged when they ran and are not logged again. `log` receives one
    line per event. Returns the sweep document (also ``OUT/sweep.json``, without
    ``table``): counts of cells ran, skipped and failed, the paths written, the wall
    time and the merged ``table``.
    """
    from uavmeta.runner.jobs import run_dir_lock

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with run_dir_lock(out):  # a second sweep on `out` would train and write every cell again
        return _run_sweep(grid, out, address, executor, log, tensorboard, cells)


def _run_sweep(grid, out: Path, address, executor, log, tensorboard, cells) -> dict:
    from uavmeta.runner.jobs import RunError
    from uavmeta.runner.ray_session import resolve_address

    cells = expand_cells(grid) if cells is None else cells
    t0 = time.perf_counter()
    rows: dict[str, list[dict]] = {}
    pending = []
    for cell in cells:
        stored = _stored_rows(out, cell)
        if stored is not None:
            rows[cell.id] = stored
        else:
            pending.append(cell)
    log(
        f"sweep: {len(cells)} cell{'s' * (len(cells) != 1)} x {len(grid.seed_list())} "
        f"seed{'s' * (len(grid.seed_list()) != 1)}; "
        f"{len(rows)} already done, {len(pending)} to run"
    )
    failed: dict[str, str] = {}
    if pending:
        run = executor if executor is not None else ray_executor(address)
        for n_done, (cell, result) in enumerate(run(pending), start=1):
            if isinstance(result, BaseException):
                text = " ".join(str(result).split())[-300:]
                failed[cell.id] = text
                log(f"  [{n_done}/{len(pending)}] failed: {cell.label()}: {text}")
                continue
            try:
                rows[cell.id] = _write_cell(out, cell, result)
            except RunError as err:  # e.g. another process holds the folder: this cell only
                failed[cell.id] = str(err)
                log(f"  [{n_done}/{len(pending)}] failed: {cell.label()}: {err}")
                continue
            if tensorboard is not None:
                from uavmeta.runner.tensorboard import TensorBoardLog

                with TensorBoardLog(Path(tensorboard) / cell.id, resume=True) as tb:
                    tb.log(result["metrics"], 0)
            log(
                f"  [{n_done}/{len(pending)}] {cell.label()}: "
                f"compile {result['compile_s']:.1f} s, run {result['run_s']:.1f} s"
            )
            if (why := diverged_phrase(rows[cell.id])) is not None:
                log(f"  [{n_done}/{len(pending)}] diverged: {cell.label()}: {why}")
    done = [c for c in cells if c.id in rows]
    table = pd.DataFrame([r for c in done for r in rows[c.id]])
    diverged = {c.id: why for c in done if (why := diverged_phrase(rows[c.id])) is not None}
    doc = {
        "cells": len(cells),
        "ran": len(pending) - len(failed),
        "skipped": len(cells) - len(pending),
        "failed": failed,
        "diverged": diverged,
        "address": resolve_address(address)[0] or "local",
        "wall_s": time.perf_counter() - t0,
    }
    if not table.empty:  # every row has diverged_at: `cell_rows`, or `_marked_diverged`
        for col in ("convergence_iteration", "diverged_at"):
            table[col] = table[col].astype("Int64")
        write_bytes_atomic(parquet_bytes(table), out / RESULTS)
        write_bytes_atomic(table.to_csv(index=False).encode(), out / "results.csv")
        plot_sweep(table, out / "summary.png")
        doc.update(
            results=str(out / RESULTS),
            csv=str(out / "results.csv"),
            summary=str(out / "summary.png"),
        )
    write_json_atomic({**doc, "grid": grid.model_dump()}, out / "sweep.json")
    return {**doc, "table": table}


def in_process_executor(cells: list[Cell]):
    """Run `cells` one after the other in this process; yields (cell, result or error)."""
    for cell in cells:
        try:
            yield cell, run_cell(cell.algo, cell.config, list(cell.seeds))
        except Exception as err:  # reported like a failed Ray task
            yield cell, err


def ray_executor(address: str | None):
    """An executor (see `run_sweep`) that runs every cell as a Ray task of one CPU on
    the cluster at `address` (None: ``RAY_ADDRESS`` when set, else a local instance,
    started and stopped here) and
    yields cells as they finish. Ctrl-C cancels the tasks still running."""
    from uavmeta.runner.ray_session import ray_session

    def run(cells: list[Cell]):
        with ray_session(address) as ray:
            task = ray.remote(num_cpus=1, max_retries=0)(run_cell)
            refs = {task.remote(c.algo, c.config, list(c.seeds)): c for c in cells}
            remaining = list(refs)
            try:
                while remaining:
                    # a bounded wait returns to Python often, so a signal is answered
                    ready, remaining = ray.wait(remaining, num_returns=1, timeout=0.5)
                    if not ready:
                        continue
                    try:
                        result = ray.get(ready[0])
                    except Exception as err:  # a failed task: report it, keep the others
                        result = err
                    yield refs[ready[0]], result
            finally:
                for ref in remaining:
                    ray.cancel(ref, force=True)

    return run
