"""Runs on disk: train every seed in checkpointed chunks, write a self-describing
directory, resume it, load it back.

A run directory holds:

- ``run.json``: what ran (algorithm, seeds, iterations, preset and overrides, the
  command, package versions, platform), its ``status`` (``running`` while training,
  ``interrupted`` after Ctrl-C/SIGTERM, ``complete`` at the end) and, when complete, a
  summary (final G, convergence per seed) and the wall time;
- ``config.yaml``: the resolved configuration (every field);
- ``checkpoint.npz``: the last checkpoint (`uavmeta.runner.checkpoints`): every seed's
  parameters, optimiser state, PRNG key and iteration, and the metrics so far;
- once complete: ``metrics.parquet`` (one row per seed and iteration), ``params.npz``
  (the final parameters, one array per leaf with a leading seed axis, named by their
  path in the parameter tree) and ``curve.png`` (mean and 95% band over seeds).

The directory appears under its name only once its first files are whole (written
under a temporary name and renamed); every later file is itself written to a temporary
file and renamed, ``run.json`` last. So SIGKILL at any moment leaves either no
directory or a consistent one, and ``uavmeta train ... --resume`` continues it from its
last checkpoint, bit for bit as if it had never stopped.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from uavmeta._io import (
    npz_bytes,
    parquet_bytes,
    read_npz,
    read_parquet,
    write_bytes_atomic,
    write_json_atomic,
)
from uavmeta.runner.jobs import (
    CONFIG_FILE,
    Job,
    NonFiniteError,
    RunError,
    create_run_dir,
    environment_info,
    flat_params,
    incomplete_refusal,
    new_run_doc,
    new_run_files,
    open_for_resume,
    read_run_json,
    release_run_dir,
    require_entries,
    run_config_tree,
    run_job,
    stored_resume_command,
    unflat_params,
    with_article,
)
from uavmeta.stats import G_BOUNDS

__all__ = [
    "MapNotWritten",
    "NonFiniteError",
    "Run",
    "RunError",
    "environment_info",
    "EVALUATE_MAY_SET",
    "dir_identity",
    "evaluate_run",
    "in_other_world",
    "load_run",
    "run_summary",
    "save_run",
    "train_run",
]


class MapNotWritten(OSError):
    """`evaluate_run` computed its result but could not write the map (a full disk, a
    folder it may not write): `result` holds the result; `errno`, `strerror` and
    `filename` the cause, as the `OSError` it was. Pickles (a pool's or Ray's worker)."""

    def __init__(self, *args, result: dict | None = None):
        super().__init__(*args)
        self.result = result

    @classmethod
    def of(cls, err: OSError, result: dict) -> MapNotWritten:
        """The error `err` (its errno, message and file names) with `result`."""
        if err.errno is None:
            return cls(*err.args, result=result)
        return cls(err.errno, err.strerror, err.filename, None, err.filename2, result=result)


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
    world_overrides: tuple[str, ...] = ()  # `in_other_world`: cfg is not the trained one
    dir_identity: tuple[int, int] | None = None  # `dir_identity` of `path` as loaded

    def __repr__(self) -> str:
        """One line, not every parameter array and metric (a notebook prints the repr of
        a cell's last value: 66,753 characters for a 2-seed run; trial 36)."""
        iterations = self.info.get("iterations", "?")
        other = f", in another world {list(self.world_overrides)}" if self.world_overrides else ""
        return (
            f"Run({str(self.path)!r}, algo={self.algo!r}, seeds={list(self.seeds)}, "
            f"{iterations} iterations, {self.info.get('status', '?')}{other})"
        )


def _param_template(cfg, algo: str, seeds):
    from uavmeta.algos.networks import net_spec
    from uavmeta.algos.train import configured_algorithm, seed_keys

    algorithm = configured_algorithm(cfg, algo)
    spec = net_spec(cfg)
    keys = seed_keys(seeds)
    return jax.eval_shape(jax.vmap(lambda k: algorithm.init(jax.random.fold_in(k, 3), spec)), keys)


def run_summary(table: pd.DataFrame) -> dict:
    """Final G (mean of the last 10% of iterations) and the convergence iteration of
    every seed (None: not converged), with their means and 95% intervals over seeds.

    As everywhere (docs/model.md section 5.12), a seed that does not converge counts as
    I in ``convergence_mean`` and its interval, which is clipped to 50..I like every
    interval of a bounded quantity (from the rule's window, 50, the earliest a run can
    converge); ``converged_seeds`` says how many did converge.
    """
    from uavmeta.runner.metrics import (
        convergence_bounds,
        convergence_counted,
        mean_ci95,
        tail_mean,
    )

    finals, curves = [], []
    for _, g in table.sort_values("iteration").groupby("seed"):
        curve = g["G"].to_numpy()
        finals.append(float(tail_mean(curve)))
        curves.append(curve)
    m, lo, hi = mean_ci95(finals, bounds=G_BOUNDS)
    counted, converged = convergence_counted(curves)
    cm, clo, chi = mean_ci95(counted, bounds=convergence_bounds(len(curves[0])))
    return {
        "final_G": finals,
        "final_G_mean": m,
        "final_G_ci95": [lo, hi],
        "convergence_iteration": [
            int(c) if ok else None for c, ok in zip(counted, converged, strict=True)
        ],
        "converged_seeds": int(converged.sum()),
        "convergence_mean": cm,
        "convergence_ci95": [clo, chi],
    }


def _final_files(out: Path, algo: str, seeds, params, table) -> None:
    """Write metrics.parquet, params.npz and curve.png atomically."""

    from uavmeta.runner.plots import algo_title, plot_learning_curve

    write_bytes_atomic(parquet_bytes(table), out / "metrics.parquet")
    write_bytes_atomic(npz_bytes(flat_params(params)), out / "params.npz")
    n = len(list(seeds))
    title = f"{algo_title(algo)}, {n} seed{'s' if n != 1 else ''}"
    plot_learning_curve(table, out / "curve.png", title=title)


def save_run(out, cfg, algo: str, seeds, params, metrics, info: dict, force: bool = False):
    """Write a complete run directory at `out` from finished training (no checkpoint).

    metrics: the metrics pytree of `uavmeta.algos.train.train_seeds` (leaves [S, I, ...]).
    Raises `RunError` when `out` exists and `force` is False. Returns the run.json doc.
    """
    from uavmeta.algos.train import resolve_config
    from uavmeta.runner.metrics import metrics_table

    cfg = resolve_config(cfg, algo)  # config.yaml records the options that ran
    out = Path(out)
    table = metrics_table(metrics, seeds)
    doc = {
        "kind": "train",
        "algo": algo,
        "seeds": [int(s) for s in seeds],
        "iterations": int(table["iteration"].max()),
        "episodes_per_iteration": cfg.train.episodes_per_iteration,
        "mode": cfg.tasks.mode,
        "metrics": "metrics.parquet",
        **environment_info(),
        **info,
        "status": "complete",
        "summary": run_summary(table),
    }
    # run.json from the start (not yet complete), so that the directory is a run's
    running, files = new_run_files(cfg, {**doc, "status": "running"})
    doc = {**running, "status": "complete"}
    create_run_dir(out, files, force)
    try:
        _final_files(out, algo, seeds, params, table)
        write_json_atomic(doc, out / "run.json")
    finally:
        release_run_dir(out)  # create_run_dir took its lock
    return doc


def _first_nonfinite(codes: np.ndarray, seeds, i0: int) -> str | None:
    """Describe the first (iteration, seed) whose nonfinite code is set, or None."""
    from uavmeta.algos.train import NONFINITE_QUANTITIES

    bad = np.argwhere(codes != 0)  # [k, 2] (seed index, chunk offset)
    if bad.size == 0:
        return None
    s_idx, off = min(bad.tolist(), key=lambda t: (t[1], t[0]))
    code = int(codes[s_idx, off])
    what = [q for b, q in enumerate(NONFINITE_QUANTITIES) if code & (1 << b)]
    return f"non-finite {' and '.join(what)} at iteration {i0 + off + 1} of seed {seeds[s_idx]}"


def train_run(
    cfg,
    algo: str,
    seeds,
    out,
    *,
    info: dict | None = None,
    force: bool = False,
    resume: bool = False,
    progress: bool = True,
    resume_command: str | None = None,
    on_chunk=None,
):
    """Train `algo` on every seed in checkpointed chunks and write the run directory.

    New run: `out` must not exist (unless `force`). ``resume=True``: `out` must hold an
    unfinished run of the same algorithm, seeds and config (``run`` section aside);
    training goes on from its checkpoint and ends exactly as an uninterrupted run would.
    Every ``cfg.run.chunk_iterations`` iterations control returns here for the progress
    bar (tqdm on stderr when `progress`), the non-finite guard, `on_chunk(metrics, i0)`
    and, at most every ``cfg.run.checkpoint_seconds``, a checkpoint
    (`uavmeta.runner.jobs.run_job`). SIGINT/SIGTERM/SIGHUP save a checkpoint and print
    how to resume (`resume_command`); then the ``uavmeta`` command exits 130/143/129,
    and any other caller gets `uavmeta.runner.loop.Stopped` (a KeyboardInterrupt; a
    Ctrl-C first lets the step in progress end), so a notebook's kernel survives
    (docs/runs.md). A NaN or inf raises `NonFiniteError`
    after saving the last good state. Returns the run.json document.
    """
    from uavmeta.algos.plugins import is_spec, source_digest
    from uavmeta.algos.train import make_trainer, resolve_config, seed_keys
    from uavmeta.runner.metrics import metrics_table

    if not isinstance(algo, str):  # run.json names the learner, so evaluate can load it
        raise TypeError(
            "algo: a run directory records its learner by name, so train_run takes a "
            f"name or 'FILE.py:NAME', got {type(algo).__name__} (train_seeds and "
            "make_train take an Algorithm)"
        )
    cfg = resolve_config(cfg, algo)  # config.yaml records the options that ran
    out = Path(out)
    if hasattr(seeds, "__iter__") and not isinstance(seeds, str):
        seeds = list(seeds)  # a generator is read once
    keys = seed_keys(seeds)  # first: `seeds=2` is refused in words, not a TypeError
    seeds = [int(s) for s in seeds]
    total = int(cfg.train.iterations)
    chunk = int(cfg.run.chunk_iterations)
    cfg_doc = cfg.model_dump(mode="json")
    identity = {
        "kind": "train",
        "algo": algo,
        "seeds": seeds,
        "config": {k: v for k, v in cfg_doc.items() if k != "run"},
    }
    if is_spec(algo):  # --resume must continue with the same code
        identity["algo_source_sha256"] = source_digest(algo)
    trainer = make_trainer(cfg, algo)

    if resume:
        doc = open_for_resume(out, identity)
    else:
        doc = new_run_doc(
            identity,
            info,
            iterations=total,
            episodes_per_iteration=cfg.train.episodes_per_iteration,
            mode=cfg.tasks.mode,
            metrics="metrics.parquet",
        )
        doc, files = new_run_files(cfg, doc)
        create_run_dir(out, files, force)

    def finish(state, metrics) -> dict:
        table = metrics_table(metrics, seeds)
        _final_files(out, algo, seeds, state.params, table)
        return {"iterations": total, "summary": run_summary(table)}

    job = Job(
        identity=identity,
        total=total,
        chunk=chunk,
        init=lambda: jax.vmap(trainer.init)(keys),
        advance=jax.vmap(lambda st, end: trainer.run(st, chunk, limit=end), in_axes=(0, None)),
        iteration=lambda st: int(np.asarray(st.iteration).min()),
        finish=finish,
        desc=f"train {algo}",
        checkpoint_seconds=cfg.run.checkpoint_seconds,
        check=lambda m, i0: _first_nonfinite(m["nonfinite"], seeds, i0),
        on_chunk=on_chunk,
    )
    return run_job(job, out, doc, resume=resume, progress=progress, resume_command=resume_command)


def load_run(path) -> Run:
    """Load a run directory written by `save_run` (config, metrics, parameters).

    `RunError` naming the file and entry for a run that is incomplete or damaged, and
    saying so for a directory another process replaced (``--force``) while it was read,
    whose files would otherwise look missing or mismatched."""
    path = Path(path)
    before = dir_identity(path)
    try:
        run = _load_run(path)
    except (RunError, OSError):
        if dir_identity(path) != before:
            raise RunError(_replaced_while(path, "read")) from None
        raise
    if dir_identity(path) != before:
        raise RunError(_replaced_while(path, "read"))
    return dataclasses.replace(run, dir_identity=before)


def dir_identity(path) -> tuple[int, int] | None:
    """(device, inode) of the directory `path`, None where it is missing: a run directory
    replaced by another process (``--force``) is a new directory with a new identity."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino


def _replaced_while(path: Path, doing: str) -> str:
    return (
        f"{str(path)!r} was replaced by another process (a --force) while it was {doing}; "
        "run the command again to use the new run"
    )


def _load_run(path: Path) -> Run:
    from uavmeta.algos.plugins import is_spec, load_algorithm, source_digest
    from uavmeta.config import ConfigError, config_from_dict

    info = read_run_json(path)
    if info.get("kind", "train") != "train":
        raise RunError(f"{str(path)!r} is {with_article(info['kind'])} run; expected a train run")
    status = info.get("status", "complete")
    if status != "complete" and info.get("decentralised"):
        # decentralised runs keep no checkpoint: --resume is refused, only a rerun helps
        raise RunError(
            f"{str(path)!r} is not complete (status {status}) and a decentralised run "
            "cannot be resumed; run it again with: " + stored_resume_command(info, path, "--force")
        )
    if status != "complete":
        raise RunError(incomplete_refusal(info, path))
    require_entries(info, path, ("algo", "seeds"))
    try:
        cfg = config_from_dict(run_config_tree(path, info))
    except ConfigError as err:
        raise RunError(f"{str(path / CONFIG_FILE)!r}: {err}") from None
    seeds = tuple(int(s) for s in info["seeds"])
    mfile = path / info.get("metrics", "metrics.parquet")
    if not mfile.is_file():  # pyarrow's error would say only the path
        raise RunError(f"{str(path)!r}: {str(mfile)!r} is missing")
    table = read_parquet(mfile)
    trained = sorted(int(s) for s in pd.unique(table["seed"])) if "seed" in table else None
    if trained is not None and trained != sorted(seeds):  # params.npz does not say
        raise RunError(
            f"{str(mfile)!r} holds the seeds {trained}, run.json lists {list(seeds)}: "
            "the run's files do not belong together"
        )
    if is_spec(info["algo"]):  # a learner of the user's own: its file must still load
        try:
            load_algorithm(info["algo"])
        except ValueError as err:
            raise RunError(f"{str(path)!r}: {err}") from None
        trained_with = info.get("algo_source_sha256")
        if trained_with is not None and source_digest(info["algo"]) != trained_with:
            file = info["algo"].rpartition(":")[0]
            print(
                f"note: the learner's file {file!r} has changed since {str(path)!r} was "
                "trained; its policy is read with the code as it is now",
                file=sys.stderr,
            )
    template = _param_template(cfg, info["algo"], seeds)
    try:
        stored = read_npz(path / "params.npz")
    except ValueError as err:
        raise RunError(str(err)) from None
    made = f"the run's config.yaml and run.json ({len(seeds)} seeds) call for"
    params = unflat_params(stored, template, repr(str(path / "params.npz")), made)
    return Run(path, cfg, info["algo"], seeds, params, table, info)


EVALUATE_MAY_SET = ("world", "channel", "tasks")
"""The config sections `in_other_world` may change (``uavmeta evaluate --set``): the
world a trained policy meets. The others fix the learner, its networks and its training."""


def in_other_world(run: Run, overrides) -> Run:
    """`run` with its config changed by `overrides` (``section.field=value`` strings, as
    ``--set`` takes them, of the `EVALUATE_MAY_SET` sections only), so that
    `evaluate_run` measures its trained policies in a world they were not trained in: a
    faster drone, more users, the other channel convention, another task mode. The
    parameters stay as trained. `ValueError` naming the override of another section;
    `uavmeta.config.ConfigError` naming a bad field or value; `RunError` when the world
    changed needs parameters of other shapes (another N or C: each drone has its network,
    the state and the actions count the clusters)."""
    from uavmeta.config import override_section

    overrides = tuple(str(item) for item in overrides)
    for item in overrides:
        if override_section(item) not in EVALUATE_MAY_SET:
            raise ValueError(
                f"{item}: an evaluation may change only the {', '.join(EVALUATE_MAY_SET)} "
                "sections (the others fix the learner, its networks and its training)"
            )
    cfg = run.cfg.with_overrides(overrides)
    template = _param_template(cfg, run.algo, run.seeds)
    changed = " ".join(overrides)
    try:
        params = unflat_params(
            flat_params(run.params),
            template,
            f"the run's parameters ({str(run.path / 'params.npz')!r})",
            f"the world with {changed} calls for",
        )
    except RunError as err:
        raise RunError(f"{changed}: the trained networks do not fit this world ({err})") from None
    return dataclasses.replace(run, cfg=cfg, params=params, world_overrides=overrides)


def evaluate_run(run: Run, episodes: int, eval_seed: int = 0, map_path=None) -> dict:
    """G of `episodes` fresh episodes per seed with the run's final parameters.

    Returns ``{"algo", "G_mean", "G_ci95": [lo, hi], "episodes", "seeds", "G_by_seed":
    {seed: G}, "world_overrides": [...]}`` where the mean and interval are over seeds of
    each seed's mean G (listed by seed, so that two runs evaluated on the same seeds
    compare paired) and ``world_overrides`` lists the changes of `in_other_world` (empty:
    the world the run was trained in). With `map_path`, draws the first episode of the
    first seed on its map (PNG); where that file cannot be written, raises
    `MapNotWritten`, which carries the result.
    """
    from uavmeta.algos.train import evaluate_worlds
    from uavmeta.runner.metrics import mean_ci95

    worlds, batch = evaluate_worlds(
        run.cfg, run.algo, run.params, run.seeds, episodes, eval_seed=eval_seed
    )
    per_seed = np.asarray(batch.experience.utility).mean(axis=1)
    m, lo, hi = mean_ci95(per_seed, bounds=G_BOUNDS)
    result = {
        "algo": run.algo,
        "G_mean": m,
        "G_ci95": [lo, hi],
        "episodes": int(episodes),
        "seeds": len(run.seeds),
        "G_by_seed": {str(seed): float(g) for seed, g in zip(run.seeds, per_seed, strict=True)},
        "world_overrides": list(run.world_overrides),
    }
    if map_path is not None:
        from uavmeta.runner.plots import algo_title, plot_trajectories

        inside = Path(map_path).resolve().is_relative_to(Path(run.path).resolve())
        if inside and run.dir_identity is not None and dir_identity(run.path) != run.dir_identity:
            # the map would go into another run, which never flew these routes
            raise RunError(_replaced_while(Path(run.path), "evaluated") + "; no map written")

        # The first episode of the first seed, drawn on the world it ran in.
        layout, _, env0 = jax.tree.map(lambda x: x[0], worlds)
        first = jax.tree.map(lambda x: x[0, 0], batch.episodes)
        other = f" in the world with {' '.join(run.world_overrides)}" if run.world_overrides else ""
        g = float(first.utility)
        try:  # a map that cannot be written must not lose the result: it comes with the error
            plot_trajectories(
                first,
                layout,
                map_path,
                user_index=env0.user_index,
                title=f"{algo_title(run.algo)}, seed {run.seeds[0]}{other}: G = {g:.3f}",
            )
        except OSError as err:
            raise MapNotWritten.of(err, result) from err
    return result
