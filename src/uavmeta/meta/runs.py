"""Meta-learning runs on disk: meta-training, pre-training and adaptation studies as
checkpointed, resumable loops of jitted chunks.

All three go through the one driver of long commands, `uavmeta.runner.jobs.run_job`
(run directory created atomically, chunks in a worker thread, SIGINT/SIGTERM answered at
with a checkpoint and one line naming the resume command, then exit 130/143 from the
command line or `uavmeta.runner.loop.Stopped` raised in any other caller (a Ctrl-C
there first lets the step in progress end), the
non-finite guard, a checkpoint at most every ``run.checkpoint_seconds``). Their tasks
come from the one compiled sampler of `uavmeta.meta.tasks` and enter each chunk as data
(``Job.inputs``); every key is a function of the absolute iteration, so a resumed run
ends bit for bit like an uninterrupted one.

Directories (besides ``run.json``, ``config.yaml`` and ``checkpoint.npz``):

- meta-train: ``init.npz`` (the meta-trained initialisation, leaves named by tree path),
  ``tasks.npz`` (key data [M, J, 2] and fingerprints [M, J] of every training task),
  ``metrics.parquet`` (one row per meta-iteration), ``curves.png`` (meta-loss, meta-G);
- pretrain: ``init.npz``, ``tasks.npz`` (as meta-train's: the same tasks),
  ``metrics.parquet`` (one row per VD-RL update), ``curves.png``;
- adapt: ``metrics.parquet`` (one row per task, seed and iteration), ``oracle.json``,
  ``curves.png`` (mean G and 95% band over the unseen tasks, with the mean oracle line),
  and the summary in ``run.json``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from uavmeta._io import json_bytes, npz_bytes, parquet_bytes, read_npz, write_bytes_atomic
from uavmeta._plot import legend_beside, new_figure, png_bytes
from uavmeta.runner.jobs import (
    CONFIG_FILE,
    RunError,
    flat_params,
    incomplete_refusal,
    require_entries,
    run_config_tree,
    unflat_params,
    with_article,
)
from uavmeta.runner.jobs import read_run_json as read_job_json
from uavmeta.stats import G_BOUNDS, curve_band95

__all__ = [
    "adapt_run",
    "adapt_table",
    "curve_band_png",
    "head_mean",
    "load_init",
    "meta_curves_png",
    "meta_train_run",
    "meta_train_table",
    "new_meta_run_refusal",
    "pretrain_run",
    "pretrain_table",
    "read_complete_run_json",
    "read_run_json",
]


def read_complete_run_json(path: Path, kinds) -> dict:
    """`read_run_json` of a run that must be complete: RunError otherwise, saying what to
    do (`uavmeta.runner.jobs.incomplete_refusal`)."""
    doc = read_run_json(path, kinds=kinds)
    if doc.get("status") != "complete":
        raise RunError(incomplete_refusal(doc, path))
    return doc


def read_run_json(path: Path, kinds=None) -> dict:
    """run.json of a meta-learning run directory (`uavmeta.runner.jobs.read_run_json`);
    RunError if absent, unreadable or of another kind."""
    doc = read_job_json(path)
    if "kind" not in doc:
        raise RunError(f"{str(path / 'run.json')!r}: not a meta-learning run")
    if kinds is not None and doc["kind"] not in kinds:
        raise RunError(
            f"{str(path)!r} is {with_article(doc['kind'])} run; expected {' or '.join(kinds)}"
        )
    if doc["kind"] in ("meta-train", "pretrain"):
        require_entries(doc, path, ("seed",))
    return doc


def load_init(path, kinds=("meta-train", "pretrain")) -> tuple[dict, Any, dict, dict]:
    """A complete meta-train or pretrain run (one of `kinds`): (run.json, config, init
    params, tasks).

    tasks: ``{"keys": [M, J, 2] uint32, "fingerprints": [M, J]}``. RunError (one line)
    for anything else: not a run, not complete, missing or damaged files.
    """
    from uavmeta.algos.networks import net_spec
    from uavmeta.algos.train import configured_algorithm
    from uavmeta.config import ConfigError, config_from_dict

    path = Path(path)
    doc = read_complete_run_json(path, kinds=kinds)
    try:
        cfg = config_from_dict(run_config_tree(path, doc))
    except ConfigError as err:
        raise RunError(f"{str(path / CONFIG_FILE)!r}: {err}") from None
    algorithm = configured_algorithm(cfg)
    spec = net_spec(cfg)
    template = jax.eval_shape(lambda: algorithm.init(jax.random.key(0), spec))
    try:
        stored = read_npz(path / "init.npz")
        arrays = read_npz(path / "tasks.npz")
    except ValueError as err:
        raise RunError(str(err)) from None
    missing = [name for name in ("keys", "fingerprints") if name not in arrays]
    if missing:
        raise RunError(f"{str(path / 'tasks.npz')!r}: no array {missing[0]!r}")
    tasks = {"keys": arrays["keys"], "fingerprints": arrays["fingerprints"]}
    _check_task_record(path, doc, cfg, tasks)
    params = unflat_params(
        stored, template, str(path / "init.npz"), "the run's config.yaml calls for"
    )
    return doc, cfg, params, tasks


def _check_task_record(path: Path, doc: dict, cfg, tasks: dict) -> None:
    """RunError unless run.json, config.yaml and tasks.npz of a meta-learning run agree
    on its J tasks per meta-iteration and M meta-iterations (an edited or mixed-up file
    would make its twin, pre-training, see other tasks than it did)."""
    m, j = cfg.meta.meta_iterations, cfg.meta.tasks
    keys, prints = np.shape(tasks["keys"]), np.shape(tasks["fingerprints"])
    disagree = None
    if (doc.get("meta_iterations", m), doc.get("tasks", j)) != (m, j):
        disagree = (
            f"run.json has {doc.get('meta_iterations', m)} meta-iterations of "
            f"{doc.get('tasks', j)} tasks"
        )
    elif (keys, prints) != ((m, j, 2), (m, j)):
        disagree = (
            f"tasks.npz has keys of shape {list(keys)} and fingerprints of shape {list(prints)}"
        )
    if disagree is not None:
        raise RunError(
            f"{str(path)!r}: config.yaml says meta.meta_iterations={m} and meta.tasks={j},"
            f" but {disagree}; the run's files do not belong together"
        )


# ----------------------------------------------------------------------------- plots


def meta_curves_png(table, title: str) -> bytes:
    """PNG bytes: meta-loss (left) and G before / after adaptation (right) against the
    meta-iteration, moving averages over `uavmeta.runner.plots.curve_window` of the run
    (50, fewer for runs under 250 meta-iterations)."""
    from uavmeta.runner.plots import smoothed_curves

    fig, (a1, a2) = new_figure(1, 2, figsize=(10, 3.6))
    x, (y,), w = smoothed_curves(table["meta_loss"].to_numpy()[None])
    a1.plot(x, y, lw=1.5)
    a1.set_xlabel("meta-iteration")
    a1.set_ylabel(f"meta-loss (sum over tasks, moving average {w})")
    for col, label in (("G_inner", "G with the initialisation"), ("G_outer", "G after adaptation")):
        x, (y,), _ = smoothed_curves(table[col].to_numpy()[None])
        a2.plot(x, y, lw=1.5, label=label)
    a2.set_xlabel("meta-iteration")
    a2.set_ylabel(f"G (moving average {w})")
    # Below the axes: inside, "lower right" covered the curves' dips.
    a2.legend(loc="upper center", bbox_to_anchor=(0.5, -0.18), ncol=2, fontsize=9)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.suptitle(title)
    return png_bytes(fig)


def curve_band_png(
    curves: np.ndarray,
    title: str,
    oracle: float | None = None,
    xlabel: str = "iteration",
    unit: str = "run",
) -> bytes:
    """PNG bytes: mean over curves [R, I] of the moving average of G
    (`uavmeta.runner.plots.curve_window`: 50, fewer under 250 iterations) with its 95%
    t-band clipped to [0, 1] (none for one curve), and a horizontal oracle line when
    given. `unit`: what a row of `curves` is, for the legend (``"mean of 20 tasks"``:
    an adaptation study passes each task's mean curve over its seeds, the task being
    the unit of its intervals)."""
    from uavmeta.runner.plots import smoothed_curves

    x, ma, w = smoothed_curves(curves)
    mean, lo, hi = curve_band95(ma, G_BOUNDS)
    fig, ax = new_figure(figsize=(6, 3.6))
    r = ma.shape[0]
    ax.plot(x, mean, lw=1.5, label="G" if r == 1 else f"mean of {r} {unit}s")
    if lo is not None:
        ax.fill_between(x, lo, hi, alpha=0.3, label="95% CI")
    if oracle is not None:
        ax.axhline(oracle, color="k", ls="--", lw=1, label=f"oracle (mean) {oracle:.3f}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(f"G (moving average, {w})")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    legend_beside(ax)
    return png_bytes(fig)


def _tail_mean(x) -> float:
    """`tail_mean` (the last 10%) of a metrics column, in float64."""
    from uavmeta.runner.metrics import tail_mean

    return float(tail_mean(np.asarray(x, dtype=float)))


def head_mean(x) -> float:
    """Mean of the first 10% of a metrics column [I] (``tail_length(I)`` values, as many
    as `tail_mean` averages at the end), in float64: the "first 10%" the summaries print
    beside the last."""
    from uavmeta.runner.metrics import tail_length

    x = np.asarray(x, dtype=float)
    return float(x[: tail_length(x.size)].mean())


def _identity_config(cfg) -> dict:
    return {k: v for k, v in cfg.model_dump(mode="json").items() if k != "run"}


def _training_task_record(cfg, seed: int, fingerprints: np.ndarray) -> bytes:
    """tasks.npz bytes: the key data [M, J, 2] of every training task and the
    fingerprints [M, J] the loop recorded."""
    from uavmeta.meta.tasks import run_key, training_task_keys

    key = run_key(seed)
    m, j = cfg.meta.meta_iterations, cfg.meta.tasks
    keys = jax.vmap(lambda i: jax.random.key_data(training_task_keys(key, i, j)))(
        jax.numpy.arange(m, dtype=jax.numpy.int32)
    )
    return npz_bytes(
        {
            "keys": np.asarray(keys, np.uint32),
            "fingerprints": np.asarray(fingerprints, np.uint32),
        }
    )


# ----------------------------------------------------------------------------- tables
# One function per metrics table, used both for the whole run (metrics.parquet) and for
# each chunk as it finishes (``on_rows``, e.g. TensorBoard), so the two never differ.


def meta_train_table(m: dict, i0: int = 0):
    """metrics.parquet rows of meta-iterations i0+1 .. i0+n (leaves [n] or [n, J]): one
    row per meta-iteration, columns iteration (1-based), meta_loss, G_inner, G_outer,
    critic_loss, actor_loss, entropy, v0, grad_norm (float64) and nonfinite (bits)."""
    import pandas as pd

    n = m["meta_loss"].shape[0]
    cols = {"iteration": np.arange(i0 + 1, i0 + n + 1)}
    for name in ("meta_loss", "G_inner", "G_outer", "critic_loss", "actor_loss"):
        cols[name] = np.asarray(m[name]).astype(np.float64)
    for name in ("entropy", "v0", "grad_norm"):
        cols[name] = np.asarray(m[name]).astype(np.float64)
    cols["nonfinite"] = np.asarray(m["nonfinite"]).astype(np.int64)
    return pd.DataFrame(cols)


def pretrain_table(m: dict, i0: int, per: int, steps: int, n_tasks: int):
    """metrics.parquet rows of meta-iterations i0+1 .. i0+n (leaves [n, per, ...]; `per`
    VD-RL updates per meta-iteration, `steps` per task, `n_tasks` tasks J): one row per
    update, columns iteration (the update, 1-based), meta_iteration, task, G,
    critic_loss, actor_loss, entropy, v0, grad_norm, nonfinite, task_fingerprint."""
    import pandas as pd

    m = {k: np.asarray(v).reshape(-1, *np.shape(v)[2:]) for k, v in m.items()}
    idx = i0 * per + np.arange(m["G"].shape[0])
    cols = {
        "iteration": idx + 1,
        "meta_iteration": idx // per + 1,
        "task": (idx // steps) % n_tasks,
    }
    for name in ("G", "critic_loss", "actor_loss", "entropy", "v0", "grad_norm"):
        cols[name] = m[name].astype(np.float64)
    cols["nonfinite"] = m["nonfinite"].astype(np.int64)
    cols["task_fingerprint"] = m["task_fingerprint"].astype(np.int64)
    return pd.DataFrame(cols)


def adapt_table(m: dict, n_seeds: int, i0: int = 0):
    """metrics.parquet rows of iterations i0+1 .. i0+n (leaves [P, n], P = tasks x
    `n_seeds` runs, task-major): one row per task, seed and iteration, columns task,
    seed, iteration (1-based), G, critic_loss, actor_loss, entropy, v0, grad_norm."""
    import pandas as pd

    p, n = np.shape(m["G"])
    cols = {
        "task": np.repeat(np.arange(p) // n_seeds, n),
        "seed": np.repeat(np.arange(p) % n_seeds, n),
        "iteration": np.tile(np.arange(i0 + 1, i0 + n + 1), p),
    }
    for name in ("G", "critic_loss", "actor_loss", "entropy", "v0", "grad_norm"):
        cols[name] = np.asarray(m[name], np.float64).reshape(-1)
    return pd.DataFrame(cols)


# ----------------------------------------------------------------------------- commands


def _first_nonfinite(codes, i0: int, unit: str, seeds_per_task: int | None = None) -> str | None:
    """Describe the first iteration whose nonfinite code is set, or None. codes: [n, ...]
    of one run, or with `seeds_per_task` S the [P, n] codes of an adaptation's P = T x S
    runs (task-major), the run named as its unseen task and seed."""
    from uavmeta.algos.train import NONFINITE_QUANTITIES

    c = np.asarray(codes)
    if seeds_per_task is not None:  # iterations first, as for one run
        c = np.moveaxis(c, 1, 0)
    c = c.reshape(c.shape[0], -1)
    rows = np.nonzero((c != 0).any(axis=1))[0]
    if rows.size == 0:
        return None
    row = int(rows[0])
    code = int(np.bitwise_or.reduce(c[row]))
    what = [q for b, q in enumerate(NONFINITE_QUANTITIES) if code & (1 << b)]
    where = ""
    if seeds_per_task is not None:  # run p is (task p // S, seed p % S), as `pair_keys` orders
        run = int(np.nonzero(c[row])[0][0])
        where = f" of unseen task {run // seeds_per_task}, seed {run % seeds_per_task}"
    return f"non-finite {' and '.join(what)} at {unit} {i0 + row + 1}{where}"


def _start(out, identity: dict, info, force: bool, resume: bool, cfg, **entries) -> dict:
    """run.json of a new run directory, created atomically (or checked, on resume)."""
    from uavmeta.runner.jobs import create_run_dir, new_run_doc, new_run_files, open_for_resume

    if resume:
        return open_for_resume(out, identity)
    doc, files = new_run_files(cfg, new_run_doc(identity, info, **entries))
    create_run_dir(out, files, force)
    return doc


def _write_initialisation(out: Path, cfg, seed: int, table, state, fingerprints) -> None:
    """The files every initialisation run leaves: metrics.parquet (`table`), init.npz
    (`state.params`) and tasks.npz (the training tasks, fingerprints [M, J])."""
    write_bytes_atomic(parquet_bytes(table), out / "metrics.parquet")
    write_bytes_atomic(npz_bytes(flat_params(state.params)), out / "init.npz")
    write_bytes_atomic(_training_task_record(cfg, seed, fingerprints), out / "tasks.npz")


def _task_training_run(
    cfg,
    seed: int,
    out: Path,
    trainer,
    *,
    kind: str,
    per: int,
    rows,
    finish,
    entries: dict,
    info,
    force: bool,
    resume: bool,
    progress: bool,
    resume_command: str | None,
    on_rows,
) -> dict:
    """The checkpointed loop shared by meta-training and pre-training: both advance
    `trainer` (``init(key)``, ``tasks(key, i0, n)``, ``run(state, layout, tasks, n,
    limit=)``) over the run's task stream, a meta-iteration of J tasks at a time.

    kind: run.json's ``kind``; per: trainer iterations per meta-iteration (1 for MAML,
    `updates_per_iteration` for pre-training); rows(m, i0): the metrics table of a
    chunk's metrics; finish(state, m): writes the run's files and returns run.json's
    additions; entries: run.json's fields after ``tasks`` and ``meta_iterations``."""
    from uavmeta.meta.tasks import run_key, sample_run_layout
    from uavmeta.runner.jobs import Job, run_job

    key = run_key(seed)
    total, chunk = trainer.iterations, int(cfg.run.chunk_iterations)
    identity = {
        "kind": kind,
        "algo": cfg.algo.name,
        "seed": int(seed),
        "config": _identity_config(cfg),
    }
    doc = _start(
        out,
        identity,
        info,
        force,
        resume,
        cfg,
        tasks=cfg.meta.tasks,
        meta_iterations=total,
        **entries,
        mode=cfg.tasks.mode,
        metrics="metrics.parquet",
    )
    layout = sample_run_layout(cfg, key)
    job = Job(
        identity=identity,
        total=total,
        chunk=chunk,
        init=lambda: trainer.init(key),
        # tasks and the chunk's end are data, not constants: one program for every M
        advance=lambda st, end, x: trainer.run(st, x[0], x[1], limit=end),
        inputs=lambda i0: (layout, trainer.tasks(key, i0, chunk)),
        iteration=lambda st: int(np.asarray(st.iteration)) // per,
        finish=finish,
        desc=kind,
        unit="meta-it",
        checkpoint_seconds=cfg.run.checkpoint_seconds,
        metrics_axis=0,
        check=lambda m, i0: _first_nonfinite(m["nonfinite"], i0, "meta-iteration"),
        on_chunk=None if on_rows is None else lambda m, i0: on_rows(rows(m, i0)),
    )
    return run_job(job, out, doc, resume=resume, progress=progress, resume_command=resume_command)


def new_meta_run_refusal(cfg) -> str | None:
    """Why `cfg` cannot start a new meta-training run, or None. A rule of new runs only,
    not of the config: a run made before it can still be read, resumed and adapted
    from (pre-training and adaptation do not use the correction)."""
    if cfg.meta.correction == "score" and cfg.meta.tasks < 2:
        return (
            "meta.correction: 'score' needs meta.tasks >= 2: a task's baseline is the mean G "
            f"of the other tasks (got meta.tasks={cfg.meta.tasks})"
        )
    return None


def meta_train_run(
    cfg,
    seed: int,
    out,
    *,
    info=None,
    force: bool = False,
    resume: bool = False,
    progress: bool = True,
    resume_command: str | None = None,
    on_rows=None,
) -> dict:
    """Meta-train one run (`uavmeta.meta.maml.make_meta_trainer`) into `out` (module
    docstring). New run: `out` must not exist (unless `force`); ``resume``: continue the
    unfinished run in `out`. ``on_rows(table)`` is called as each chunk finishes with
    its rows of the metrics table (`meta_train_table`), e.g.
    `uavmeta.runner.tensorboard.TensorBoardLog.log_table`. Raises RunError or
    NonFiniteError (and RunError, before anything is written, for a new run that
    `new_meta_run_refusal` refuses). Returns run.json."""
    from uavmeta.meta.maml import make_meta_trainer

    refusal = None if resume else new_meta_run_refusal(cfg)
    if refusal is not None:
        raise RunError(refusal)
    out = Path(out)
    trainer = make_meta_trainer(cfg)
    mc = cfg.meta

    def finish(state, m):
        table = meta_train_table(m)
        cols = {name: table[name].to_numpy() for name in ("meta_loss", "G_inner", "G_outer")}
        n = len(table)
        title = f"meta-training, seed {seed}, J = {mc.tasks}, {cfg.tasks.mode} mode"
        _write_initialisation(out, cfg, seed, table, state, m["task_fingerprint"])
        write_bytes_atomic(meta_curves_png(table, title), out / "curves.png")
        return {
            "summary": {
                "meta_loss_final": _tail_mean(cols["meta_loss"]),
                "G_inner_first": head_mean(cols["G_inner"]),
                "G_inner_final": _tail_mean(cols["G_inner"]),
                "G_outer_first": head_mean(cols["G_outer"]),
                "G_outer_final": _tail_mean(cols["G_outer"]),
                "experiences": int(n * mc.tasks * (mc.inner_steps + 1)),
            }
        }

    return _task_training_run(
        cfg,
        seed,
        out,
        trainer,
        kind="meta-train",
        per=1,
        rows=meta_train_table,
        finish=finish,
        entries={},
        info=info,
        force=force,
        resume=resume,
        progress=progress,
        resume_command=resume_command,
        on_rows=on_rows,
    )


def pretrain_run(
    cfg,
    seed: int,
    out,
    *,
    info=None,
    force: bool = False,
    resume: bool = False,
    progress: bool = True,
    resume_command: str | None = None,
    on_rows=None,
) -> dict:
    """Pre-train (`uavmeta.meta.pretrain.make_pretrainer`) on the tasks meta-training run
    `seed` of `cfg` samples, into `out`. Arguments as `meta_train_run`'s (the rows are
    `pretrain_table`'s: one per VD-RL update)."""
    from uavmeta.meta.pretrain import make_pretrainer

    out = Path(out)
    pt = make_pretrainer(cfg)
    total, per = pt.iterations, pt.updates_per_iteration
    mc = cfg.meta
    steps = mc.inner_steps + 1

    def rows(m, i0: int = 0):
        return pretrain_table(m, i0, per, steps, mc.tasks)

    def finish(state, m):
        table = rows(m)
        n = len(table)
        cols = {"G": table["G"].to_numpy()}
        prints = m["task_fingerprint"].reshape(total, mc.tasks, steps)[:, :, 0]
        title = f"pre-training on the meta-training tasks, seed {seed}"
        _write_initialisation(out, cfg, seed, table, state, prints)
        write_bytes_atomic(
            curve_band_png(
                cols["G"][None, :], title, xlabel="VD-RL update (one meta-training task each)"
            ),
            out / "curves.png",
        )
        return {
            "summary": {
                "updates": int(n),
                "experiences": int(n),
                "G_first": head_mean(cols["G"]),
                "G_final": _tail_mean(cols["G"]),
            }
        }

    return _task_training_run(
        cfg,
        seed,
        out,
        pt,
        kind="pretrain",
        per=per,
        rows=rows,
        finish=finish,
        entries={"updates": total * per},
        info=info,
        force=force,
        resume=resume,
        progress=progress,
        resume_command=resume_command,
        on_rows=on_rows,
    )


def _params_digest(params) -> str:
    import hashlib

    h = hashlib.sha256()
    for name, arr in sorted(flat_params(params).items()):
        h.update(name.encode())
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()[:16]


ORACLE_LIMITS = ("oracle_seconds", "oracle_nodes")
"""The entries of an adapt run's identity that run.json holds and its checkpoints do not."""


def adapt_run(
    cfg,
    seed: int,
    out,
    *,
    init: str,
    init_params=None,
    trained_tasks: dict | None = None,
    n_tasks: int = 20,
    n_seeds: int = 10,
    oracle_seconds: float = 30.0,
    oracle_nodes: int | None = None,
    oracle_cache=None,
    info=None,
    force: bool = False,
    resume: bool = False,
    progress: bool = True,
    resume_command: str | None = None,
    on_rows=None,
) -> dict:
    """The adaptation study (`uavmeta.meta.adapt`) from one initialisation into `out`.

    init: its name (``meta``, ``pre``, ``random``); init_params: its parameters (None:
    random); trained_tasks: the ``tasks.npz`` record of the run that produced them (the
    unseen tasks are checked against it: RunError if one was used in training);
    oracle_seconds, oracle_nodes: the oracle's time and node limits per unseen task
    (`uavmeta.oracle.oracle_utility`); oracle_cache: folder of cached oracle results.
    Other arguments as `meta_train_run`'s (the rows are `adapt_table`'s: one per task,
    seed and iteration). Returns run.json, whose ``summary`` is `adaptation_summary`'s.
    """

    from uavmeta.meta.adapt import (
        adaptation_config,
        adaptation_summary,
        make_adapter,
        oracle_lines,
        pair_keys,
    )
    from uavmeta.meta.tasks import (
        check_unseen,
        run_key,
        sample_run_layout,
        sample_unseen_tasks,
        task_fingerprint,
        task_instance,
        unseen_task_keys,
    )
    from uavmeta.runner.jobs import Job, run_job

    out = Path(out)
    cfg_a = adaptation_config(cfg)
    key = run_key(seed)
    layout = sample_run_layout(cfg_a, key)
    tasks = sample_unseen_tasks(cfg_a, key, n_tasks)
    ukeys = unseen_task_keys(key, n_tasks)
    if trained_tasks is not None:
        prints = jax.vmap(task_fingerprint)(tasks)
        try:
            check_unseen(
                jax.random.key_data(ukeys),
                prints,
                trained_tasks["keys"],
                trained_tasks["fingerprints"],
            )
        except ValueError as err:
            raise RunError(f"--unseen-tasks: {err}") from None
    total, chunk = int(cfg_a.train.iterations), int(cfg.run.chunk_iterations)
    init_id = "random" if init_params is None else _params_digest(init_params)
    identity = {
        "kind": "adapt",
        "algo": cfg_a.algo.name,
        "seed": int(seed),
        "init": init,
        "init_params": init_id,
        "unseen_tasks": int(n_tasks),
        "seeds_per_task": int(n_seeds),
        # the oracle's limits make G/oracle and the iterations to 95% of it: a resume
        # with others would end unlike the uninterrupted run
        "oracle_seconds": float(oracle_seconds),
        "oracle_nodes": None if oracle_nodes is None else int(oracle_nodes),
        "config": _identity_config(cfg_a),
    }
    doc = _start(
        out, identity, info, force, resume, cfg_a, iterations=total, metrics="metrics.parquet"
    )
    adapter = make_adapter(cfg_a, init_params)
    keys = pair_keys(key, n_tasks, n_seeds)
    tasks_p = jax.tree.map(lambda x: np.repeat(np.asarray(x), n_seeds, axis=0), tasks)

    def finish(state, m):
        del state
        t0 = time.perf_counter()
        insts = [task_instance(k, layout, cfg_a) for k in ukeys]
        bar = None
        if progress:  # the searches can take longer than the training: show them
            from uavmeta._terminal import progress_bar

            bar = progress_bar(total=n_tasks, desc="oracle", unit="task")
        try:
            oracle = oracle_lines(
                insts,
                oracle_seconds,
                cache_dir=oracle_cache,
                node_limit=oracle_nodes,
                progress=None if bar is None else lambda i, n: bar.update(1),
            )
        finally:
            if bar is not None:
                bar.close()
        g_oracle = np.asarray([o["utility"] for o in oracle])
        g = np.asarray(m["G"], dtype=np.float64)  # [P, I]
        summary = adaptation_summary(g.reshape(n_tasks, n_seeds, -1), g_oracle, init)
        table = adapt_table(m, n_seeds)
        oracle_doc = [{"task": t, **o} for t, o in enumerate(oracle)]
        start = {"meta": "the meta-trained", "pre": "the pre-trained", "random": "a random"}
        title = (
            f"VD-RL from {start.get(init, init)} initialisation: "
            f"{n_tasks} unseen tasks x {n_seeds} seeds"
        )
        files = {
            "metrics.parquet": parquet_bytes(table),
            "oracle.json": json_bytes(oracle_doc),
            # the band over the tasks (each task's mean over its seeds), as the summary's
            # intervals; over the seeds when there is one task
            "curves.png": curve_band_png(
                g.reshape(n_tasks, n_seeds, -1).mean(axis=1) if n_tasks > 1 else g,
                title,
                oracle=float(g_oracle.mean()),
                unit="task" if n_tasks > 1 else "seed",
            ),
        }
        for name, data in files.items():
            write_bytes_atomic(data, out / name)
        # wall_s is the training's; the oracle searches (or cache reads) come after it
        return {"summary": summary, "oracle_wall_s": time.perf_counter() - t0}

    job = Job(
        # the oracle limits are checked in run.json (`_start`); the training state does
        # not depend on them, and checkpoints of 161682d and before do not hold them
        identity={k: v for k, v in identity.items() if k not in ORACLE_LIMITS},
        total=total,
        chunk=chunk,
        init=lambda: adapter.init(keys),
        advance=lambda st, end, x: adapter.run(st, x[0], x[1], chunk, limit=end),
        inputs=lambda i0: (layout, tasks_p),
        iteration=lambda st: int(np.asarray(st.iteration).min()),
        finish=finish,
        desc=f"adapt {init}",
        checkpoint_seconds=cfg.run.checkpoint_seconds,
        metrics_axis=1,
        check=lambda m, i0: _first_nonfinite(
            m["nonfinite"], i0, "iteration", seeds_per_task=n_seeds
        ),
        on_chunk=None if on_rows is None else lambda m, i0: on_rows(adapt_table(m, n_seeds, i0)),
    )
    return run_job(job, out, doc, resume=resume, progress=progress, resume_command=resume_command)
