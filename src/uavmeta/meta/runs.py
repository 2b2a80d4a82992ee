"""Meta-learning runs on disk: meta-training, pre-training and adaptation studies as
checkpointed, resumable loops of jitted chunks.

The three share one loop (`run_job`), the same as ``uavmeta train``'s
(`uavmeta.runner.runs.train_run`): a run directory created atomically with
``config.yaml`` and ``run.json`` (status ``running``), chunks of ``run.chunk_iterations``
units run by `uavmeta.runner.loop.ChunkRunner` (progress bar, SIGINT/SIGTERM answered at
once: checkpoint, one line with the resume command, exit 130/143), a checkpoint
(`uavmeta.runner.checkpoints`) at most every ``run.checkpoint_seconds``, a non-finite
guard, and at the end the final files, each written atomically, ``run.json`` last.
Chunk boundaries are absolute and every key is a function of the absolute iteration, so
a resumed run ends bit for bit like an uninterrupted one.

Directories:

- meta-train: ``init.npz`` (the meta-trained initialisation, leaves named by tree path),
  ``tasks.npz`` (key data [M, J, 2] and fingerprints [M, J] of every training task),
  ``metrics.parquet`` (one row per meta-iteration), ``curves.png`` (meta-loss and
  meta-G);
- pretrain: ``init.npz``, ``tasks.npz`` (as meta-train's: the same tasks),
  ``metrics.parquet`` (one row per VD-RL update), ``curves.png``;
- adapt: ``metrics.parquet`` (one row per task, seed and iteration), ``oracle.json``,
  ``curves.png`` (mean G and 95% band over tasks x seeds, with the mean oracle line),
  and the summary in ``run.json``.
"""

from __future__ import annotations

import dataclasses
import io
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np
import yaml

from uavmeta._io import write_bytes_atomic, write_json_atomic
from uavmeta.runner.runs import NonFiniteError, RunError

__all__ = [
    "Job",
    "flat_params",
    "load_init",
    "read_run_json",
    "run_job",
    "unflat_params",
]

CHECKPOINT_FILE = "checkpoint.npz"


@dataclasses.dataclass(frozen=True)
class Job:
    """One long command as data for `run_job`.

    - kind: ``meta-train``, ``pretrain`` or ``adapt`` (checked on --resume);
    - identity: header entries a checkpoint must match (the config without ``run``, the
      seed, the initialisation ...);
    - doc: run.json entries of a new run; total: progress units (meta-iterations or
      iterations); chunk: units per jitted chunk; unit: their name;
    - init(): the initial state (a pytree of arrays);
    - compile_advance(state) -> f: f(state, i0) -> (state, metrics) advances the chunk
      that starts at unit i0 (units past `total` leave the state unchanged); compiled
      once;
    - rows_per_unit: metric rows per unit along `axis` (metrics leaves are [rows, ...]
      with axis 0, or [P, rows, ...] with axis 1);
    - finish(state, metrics) -> (summary dict, files {name: bytes}).
    """

    kind: str
    identity: dict
    doc: dict
    total: int
    chunk: int
    unit: str
    init: Callable[[], Any]
    compile_advance: Callable[[Any], Callable]
    finish: Callable[[Any, dict], tuple[dict, dict]]
    rows_per_unit: int = 1
    axis: int = 0


def flat_params(params) -> dict[str, np.ndarray]:
    """Parameter leaves named by their tree path (the ``params.npz`` convention)."""
    leaves = jax.tree_util.tree_flatten_with_path(params)[0]
    return {jax.tree_util.keystr(path): np.asarray(x) for path, x in leaves}


def unflat_params(stored: dict, template, where: str):
    """The tree of `template` (e.g. ``jax.eval_shape`` output) filled from `stored`
    (`flat_params` names); RunError naming the first missing or misshapen leaf."""
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    values = []
    for p, leaf in leaves:
        name = jax.tree_util.keystr(p)
        if name not in stored:
            raise RunError(f"{where}: leaf {name} missing")
        if tuple(stored[name].shape) != tuple(leaf.shape):
            raise RunError(
                f"{where}: leaf {name} has shape {list(stored[name].shape)}, "
                f"this config needs {list(leaf.shape)}"
            )
        values.append(np.asarray(stored[name], dtype=leaf.dtype))
    return jax.tree_util.tree_unflatten(treedef, values)


def npz_bytes(arrays: dict) -> bytes:
    """An ``.npz`` file of `arrays` as bytes."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def read_run_json(path: Path, kinds=None) -> dict:
    """run.json of a meta-learning run directory; RunError if absent or of another kind."""
    try:
        doc = json.loads((path / "run.json").read_text())
    except FileNotFoundError:
        raise RunError(f"{str(path)!r} is not a run directory (no run.json)") from None
    except (OSError, ValueError) as err:
        raise RunError(f"{str(path / 'run.json')!r}: unreadable ({err})") from None
    if not isinstance(doc, dict) or "kind" not in doc:
        raise RunError(f"{str(path / 'run.json')!r}: not a meta-learning run")
    if kinds is not None and doc["kind"] not in kinds:
        raise RunError(f"{str(path)!r} is a {doc['kind']} run; expected {' or '.join(kinds)}")
    return doc


def load_init(path) -> tuple[dict, Any, dict, dict]:
    """A complete meta-train or pretrain run: (run.json, config, init params, tasks).

    tasks: ``{"keys": [M, J, 2] uint32, "fingerprints": [M, J]}``. RunError (one line)
    for anything else: not a run, not complete, missing or damaged files.
    """
    from uavmeta.algos.networks import net_spec
    from uavmeta.algos.train import configured_algorithm
    from uavmeta.config import ConfigError, config_from_dict

    path = Path(path)
    doc = read_run_json(path, kinds=("meta-train", "pretrain"))
    if doc.get("status") != "complete":
        cmd = doc.get("command") or f"uavmeta {doc['kind']} ..."
        raise RunError(
            f"{str(path)!r} is not complete (status {doc.get('status')}); "
            f"resume it with: {cmd} --resume"
        )
    try:
        cfg = config_from_dict(yaml.safe_load((path / "config.yaml").read_text()))
    except (OSError, yaml.YAMLError, ConfigError) as err:
        raise RunError(f"{str(path / 'config.yaml')!r}: unusable ({err})") from None
    algorithm = configured_algorithm(cfg)
    spec = net_spec(cfg)
    template = jax.eval_shape(lambda: algorithm.init(jax.random.key(0), spec))
    try:
        with np.load(path / "init.npz") as z:
            stored = {k: z[k] for k in z.files}
        with np.load(path / "tasks.npz") as z:
            tasks = {"keys": z["keys"], "fingerprints": z["fingerprints"]}
    except (OSError, ValueError, KeyError) as err:
        raise RunError(f"{str(path)!r}: init.npz or tasks.npz unreadable ({err})") from None
    params = unflat_params(stored, template, str(path / "init.npz"))
    return doc, cfg, params, tasks


def _config_yaml(cfg) -> bytes:
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False).encode()


def _concat(chunks: list[dict], axis: int) -> dict:
    if not chunks:
        return {}
    return {k: np.concatenate([c[k] for c in chunks], axis=axis) for k in chunks[0]}


def _first_nonfinite(codes: np.ndarray, job: Job, i0: int) -> str | None:
    from uavmeta.algos.train import NONFINITE_QUANTITIES

    codes = np.asarray(codes)
    if job.axis == 1:
        rows = np.nonzero((codes != 0).any(axis=0))[0]
        pairs = np.nonzero(codes[:, rows[0]] != 0)[0] if rows.size else None
    else:
        rows = np.nonzero(codes != 0)[0]
        pairs = None
    if rows.size == 0:
        return None
    row = int(rows[0])
    code = int(np.bitwise_or.reduce(codes[:, row] if job.axis == 1 else codes[row : row + 1]))
    what = [q for b, q in enumerate(NONFINITE_QUANTITIES) if code & (1 << b)]
    unit = i0 + row // job.rows_per_unit + 1
    where = f" of run {int(pairs[0])}" if pairs is not None else ""
    return f"non-finite {' and '.join(what)} at {job.unit} {unit}{where}"


def run_job(
    job: Job,
    out,
    cfg,
    *,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    resume_command: str | None = None,
) -> dict:
    """Run `job` in checkpointed chunks into the run directory `out` (module docstring).

    New run: `out` must not exist (unless `force`). ``resume=True``: `out` must hold an
    incomplete run of the same kind, identity and config (the ``run`` section aside).
    Raises RunError (bad directory or checkpoint) or NonFiniteError (after saving the
    last good state). Returns the final run.json document.
    """
    from uavmeta.runner.checkpoints import (
        CheckpointError,
        config_differences,
        load_checkpoint,
        save_checkpoint,
    )
    from uavmeta.runner.loop import ChunkRunner, chunk_bounds
    from uavmeta.runner.runs import _new_run_dir, _status_line, environment_info, signal_name

    out = Path(out)
    total, chunk = int(job.total), int(job.chunk)
    identity = {"kind": job.kind, **job.identity}
    ckpt_path = out / CHECKPOINT_FILE

    if resume:
        doc = read_run_json(out, kinds=(job.kind,))
        if doc.get("status") == "complete":
            raise RunError(f"--resume: {str(out)!r} is already complete")
        stored_cfg = yaml.safe_load((out / "config.yaml").read_text())
        current = {k: v for k, v in cfg.model_dump(mode="json").items() if k != "run"}
        diff = config_differences({k: v for k, v in stored_cfg.items() if k != "run"}, current)
        if diff:
            raise RunError(
                f"--resume: {str(out)!r} was run with another config ({', '.join(diff[:3])} differ)"
            )
        if ckpt_path.is_file():
            template = jax.eval_shape(job.init)
            try:
                _, state, metrics_np = load_checkpoint(ckpt_path, identity, template)
            except CheckpointError as err:
                raise RunError(str(err)) from None
            start = int(np.asarray(metrics_np["nonfinite"]).shape[job.axis]) // job.rows_per_unit
            chunks_done = [metrics_np] if start > 0 else []
        else:  # interrupted before its first checkpoint: start afresh in place
            state, start, chunks_done = None, 0, []
    else:
        doc = {
            **job.doc,
            "kind": job.kind,
            **environment_info(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "status": "running",
        }
        _new_run_dir(
            out,
            {
                "config.yaml": _config_yaml(cfg),
                "run.json": (json.dumps(doc, indent=1) + "\n").encode(),
            },
            force,
        )
        state, start, chunks_done = None, 0, []

    hint = resume_command or f"uavmeta {job.kind} ... --out {out} --resume"
    host = {"state": state, "done": start, "saved": start if state is not None else -1}

    def checkpoint() -> None:
        done = host["done"]
        if host["state"] is None or host["saved"] == done:
            return
        header = {**identity, "iteration": done, "total": total, **environment_info()}
        save_checkpoint(ckpt_path, header, host["state"], _concat(chunks_done, job.axis))
        host["saved"] = done

    bar = None

    def on_stop(signum: int) -> None:
        checkpoint()
        done = host["done"] if host["saved"] == host["done"] else 0
        write_json_atomic({**doc, "status": "interrupted", "iteration": done}, out / "run.json")
        if bar is not None:
            bar.close()
        where = f"checkpoint at {job.unit} {done}/{total}" if done > 0 else "nothing to keep yet"
        print(
            f"{signal_name(signum)}: stopped, {where} in {out}; resume with: {hint}",
            file=sys.stderr,
        )

    t_start = time.perf_counter()
    with ChunkRunner(on_stop) as runner:
        status = _status_line(progress, job.kind)
        if host["state"] is None:
            host["state"] = jax.tree.map(np.asarray, runner.call(job.init, status=status))
        bounds = chunk_bounds(start, total, chunk)
        if bounds:
            advance = runner.call(job.compile_advance, host["state"], status=status)
        if status is not None:
            status(None)
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total, initial=start, desc=job.kind, unit=job.unit, file=sys.stderr)
        last_ckpt = time.monotonic()
        for i0, i1 in bounds:
            new_state, metrics = runner.call(
                lambda st=host["state"], i=i0: jax.tree.map(np.asarray, advance(st, i))
            )
            rows = (i1 - i0) * job.rows_per_unit
            metrics = {k: (v[:rows] if job.axis == 0 else v[:, :rows]) for k, v in metrics.items()}
            problem = _first_nonfinite(metrics["nonfinite"], job, i0)
            if problem is not None:
                checkpoint()
                if bar is not None:
                    bar.close()
                kept = (
                    f"last good checkpoint: {ckpt_path} ({job.unit} {i0})"
                    if host["saved"] == i0 and i0 > 0
                    else "no chunk completed cleanly; nothing kept"
                )
                write_json_atomic({**doc, "status": "diverged", "iteration": i0}, out / "run.json")
                raise NonFiniteError(f"{job.kind}: {problem}; {kept}")
            host["state"] = new_state
            chunks_done.append(metrics)
            host["done"] = i1
            if bar is not None:
                bar.update(i1 - i0)
            if time.monotonic() - last_ckpt >= cfg.run.checkpoint_seconds or i1 == total:
                runner.call(checkpoint)
                last_ckpt = time.monotonic()
        if bar is not None:
            bar.close()
            bar = None
        metrics_all = _concat(chunks_done, job.axis)
        wall = time.perf_counter() - t_start
        final = {
            **doc,
            "status": "complete",
            "wall_s": wall + float(doc.get("wall_s", 0.0)) if resume else wall,
        }
        final.pop("iteration", None)

        def write_final():
            summary, files = job.finish(host["state"], metrics_all)
            for name, data in files.items():
                write_bytes_atomic(data, out / name)
            final["summary"] = summary
            write_json_atomic(final, out / "run.json")

        runner.call(write_final)
    return final


# ----------------------------------------------------------------------------- plots


def _moving(x: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    from uavmeta.runner.metrics import moving_average

    w = max(1, min(window, x.size))
    return np.arange(w, x.size + 1), moving_average(x, w)


def meta_curves_png(table, title: str) -> bytes:
    """PNG bytes: meta-loss (left) and G before / after adaptation (right) against the
    meta-iteration, moving averages over a tenth of the run (at least 1, at most 50)."""
    from uavmeta.runner.plots import _figure

    plt = _figure()
    n = len(table)
    w = max(1, min(50, n // 10))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    x, y = _moving(table["meta_loss"].to_numpy(), w)
    a1.plot(x, y, lw=1.5)
    a1.set_xlabel("meta-iteration")
    a1.set_ylabel(f"meta-loss (sum over tasks, moving average {w})")
    for col, label in (("G_inner", "G with the initialisation"), ("G_outer", "G after adaptation")):
        x, y = _moving(table[col].to_numpy(), w)
        a2.plot(x, y, lw=1.5, label=label)
    a2.set_xlabel("meta-iteration")
    a2.set_ylabel(f"G (moving average {w})")
    a2.legend(loc="lower right")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.suptitle(title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def curve_band_png(curves: np.ndarray, title: str, oracle: float | None = None) -> bytes:
    """PNG bytes: mean over curves [R, I] of the moving average (window 50) of G with
    its 95% t-band, and a horizontal oracle line when given."""
    from uavmeta.runner.metrics import moving_average, t_quantile_975
    from uavmeta.runner.plots import _figure

    plt = _figure()
    c = np.asarray(curves, dtype=float)
    w = max(1, min(50, c.shape[1]))
    ma = np.stack([moving_average(row, w) for row in c])
    r = ma.shape[0]
    mean = ma.mean(0)
    half = t_quantile_975(r - 1) * ma.std(0, ddof=1) / np.sqrt(r) if r > 1 else 0 * mean
    x = np.arange(ma.shape[1]) + w
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(x, mean, lw=1.5, label=f"mean of {r} runs")
    ax.fill_between(x, mean - half, mean + half, alpha=0.3, label="95% CI")
    if oracle is not None:
        ax.axhline(oracle, color="k", ls="--", lw=1, label=f"oracle (mean) {oracle:.3f}")
    ax.set_xlabel("iteration")
    ax.set_ylabel(f"G (moving average, {w})")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _parquet(table) -> bytes:
    buf = io.BytesIO()
    table.to_parquet(buf, index=False)
    return buf.getvalue()


def _tail_mean(x, frac: float = 0.1) -> float:
    x = np.asarray(x, dtype=float)
    return float(x[-max(1, int(round(frac * x.size))) :].mean())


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


# ----------------------------------------------------------------------------- commands


def meta_train_run(cfg, seed: int, out, *, info=None, **kwargs) -> dict:
    """Meta-train one run (`uavmeta.meta.maml.make_meta_trainer`) into `out`.

    `kwargs`: resume, force, progress, resume_command of `run_job`. Returns run.json.
    """
    import pandas as pd

    from uavmeta.meta.maml import make_meta_trainer
    from uavmeta.meta.tasks import run_key, sample_run_layout

    trainer = make_meta_trainer(cfg)
    key = run_key(seed)
    total, chunk = trainer.iterations, cfg.run.chunk_iterations
    mc = cfg.meta

    layout = sample_run_layout(cfg, key)

    def compile_advance(state):
        # Tasks and the limit are arguments, not constants: one compiled program for
        # every M, fed the tasks of the one compiled sampler.
        f = jax.jit(lambda s, lay, tk, lim: trainer.run(s, lay, tk, limit=lim))
        example = trainer.tasks(key, 0, chunk)
        compiled = f.lower(state, layout, example, np.int32(total)).compile()
        return lambda s, i0: compiled(s, layout, trainer.tasks(key, i0, chunk), np.int32(total))

    def finish(state, m):
        n = m["meta_loss"].shape[0]
        cols = {"iteration": np.arange(1, n + 1)}
        for name in ("meta_loss", "G_inner", "G_outer", "critic_loss", "actor_loss"):
            cols[name] = m[name].astype(np.float64)
        for name in ("entropy", "v0", "grad_norm"):
            cols[name] = m[name].astype(np.float64)
        cols["nonfinite"] = m["nonfinite"].astype(np.int64)
        table = pd.DataFrame(cols)
        summary = {
            "meta_loss_final": _tail_mean(cols["meta_loss"]),
            "G_inner_first": float(cols["G_inner"][: max(1, n // 10)].mean()),
            "G_inner_final": _tail_mean(cols["G_inner"]),
            "G_outer_first": float(cols["G_outer"][: max(1, n // 10)].mean()),
            "G_outer_final": _tail_mean(cols["G_outer"]),
            "experiences": int(n * mc.tasks * (mc.inner_steps + 1)),
        }
        title = f"meta-training, seed {seed}, J = {mc.tasks}, {cfg.tasks.mode} mode"
        files = {
            "metrics.parquet": _parquet(table),
            "init.npz": npz_bytes(flat_params(state.params)),
            "tasks.npz": _training_task_record(cfg, seed, m["task_fingerprint"]),
            "curves.png": meta_curves_png(table, title),
        }
        return summary, files

    job = Job(
        kind="meta-train",
        identity={"seed": int(seed), "config": _identity_config(cfg)},
        doc={
            "algo": "vdrl",
            "seed": int(seed),
            "tasks": mc.tasks,
            "meta_iterations": total,
            "mode": cfg.tasks.mode,
            **(info or {}),
        },
        total=total,
        chunk=chunk,
        unit="meta-it",
        init=lambda: trainer.init(key),
        compile_advance=compile_advance,
        finish=finish,
    )
    return run_job(job, out, cfg, **kwargs)


def pretrain_run(cfg, seed: int, out, *, info=None, **kwargs) -> dict:
    """Pre-train (`uavmeta.meta.pretrain.make_pretrainer`) on the tasks meta-training run
    `seed` of `cfg` samples, into `out`. `kwargs` as `meta_train_run`'s."""
    import pandas as pd

    from uavmeta.meta.pretrain import make_pretrainer
    from uavmeta.meta.tasks import run_key, sample_run_layout

    pt = make_pretrainer(cfg)
    key = run_key(seed)
    total, chunk, per = pt.iterations, cfg.run.chunk_iterations, pt.updates_per_iteration
    mc = cfg.meta
    steps = mc.inner_steps + 1

    layout = sample_run_layout(cfg, key)

    def compile_advance(state):
        f = jax.jit(lambda s, lay, tk, lim: pt.run(s, lay, tk, limit=lim))
        example = pt.tasks(key, 0, chunk)
        compiled = f.lower(state, layout, example, np.int32(total)).compile()
        return lambda s, i0: compiled(s, layout, pt.tasks(key, i0, chunk), np.int32(total))

    def finish(state, m):
        n = m["G"].shape[0]
        idx = np.arange(n)
        cols = {
            "iteration": idx + 1,
            "meta_iteration": idx // per + 1,
            "task": (idx // steps) % mc.tasks,
        }
        for name in ("G", "critic_loss", "actor_loss", "entropy", "v0", "grad_norm"):
            cols[name] = m[name].astype(np.float64)
        cols["nonfinite"] = m["nonfinite"].astype(np.int64)
        cols["task_fingerprint"] = m["task_fingerprint"].astype(np.int64)
        table = pd.DataFrame(cols)
        prints = m["task_fingerprint"].reshape(total, mc.tasks, steps)[:, :, 0]
        summary = {
            "updates": int(n),
            "experiences": int(n),
            "G_first": float(cols["G"][: max(1, n // 10)].mean()),
            "G_final": _tail_mean(cols["G"]),
        }
        title = f"pre-training on the meta-training tasks, seed {seed}"
        files = {
            "metrics.parquet": _parquet(table),
            "init.npz": npz_bytes(flat_params(state.params)),
            "tasks.npz": _training_task_record(cfg, seed, prints),
            "curves.png": curve_band_png(cols["G"][None, :], title),
        }
        return summary, files

    job = Job(
        kind="pretrain",
        identity={"seed": int(seed), "config": _identity_config(cfg)},
        doc={
            "algo": "vdrl",
            "seed": int(seed),
            "tasks": mc.tasks,
            "meta_iterations": total,
            "updates": total * per,
            "mode": cfg.tasks.mode,
            **(info or {}),
        },
        total=total,
        chunk=chunk,
        unit="meta-it",
        init=lambda: pt.init(key),
        compile_advance=compile_advance,
        finish=finish,
        rows_per_unit=per,
    )
    return run_job(job, out, cfg, **kwargs)


def _params_digest(params) -> str:
    import hashlib

    h = hashlib.sha256()
    for name, arr in sorted(flat_params(params).items()):
        h.update(name.encode())
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()[:16]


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
    oracle_cache=None,
    info=None,
    **kwargs,
) -> dict:
    """The adaptation study (`uavmeta.meta.adapt`) from one initialisation into `out`.

    init: its name (``meta``, ``pre``, ``random``); init_params: its parameters (None:
    random); trained_tasks: the ``tasks.npz`` record of the run that produced them (the
    unseen tasks are checked against it: RunError if one was used in training);
    oracle_cache: folder of cached oracle results. `kwargs` as `meta_train_run`'s.
    Returns run.json, whose ``summary`` is `adaptation_summary`'s.
    """
    import pandas as pd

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
    total, chunk = int(cfg_a.train.iterations), cfg.run.chunk_iterations
    adapter = make_adapter(cfg_a, init_params)
    keys = pair_keys(key, n_tasks, n_seeds)
    tasks_p = jax.tree.map(lambda x: np.repeat(np.asarray(x), n_seeds, axis=0), tasks)

    def compile_advance(state):
        f = jax.jit(lambda s, lay, tk, lim: adapter.run(s, lay, tk, chunk, limit=lim))
        compiled = f.lower(state, layout, tasks_p, np.int32(total)).compile()
        return lambda s, i0: compiled(s, layout, tasks_p, np.int32(total))

    def finish(state, m):
        del state
        insts = [task_instance(k, layout, cfg_a) for k in ukeys]
        oracle = oracle_lines(insts, oracle_seconds, cache_dir=oracle_cache)
        g_oracle = np.asarray([o["utility"] for o in oracle])
        g = np.asarray(m["G"], dtype=np.float64)  # [P, I]
        curves = g.reshape(n_tasks, n_seeds, -1)
        summary = adaptation_summary(curves, g_oracle, init)
        p, n = g.shape
        cols = {
            "task": np.repeat(np.arange(p) // n_seeds, n),
            "seed": np.repeat(np.arange(p) % n_seeds, n),
            "iteration": np.tile(np.arange(1, n + 1), p),
        }
        for name in ("G", "critic_loss", "actor_loss", "entropy", "v0", "grad_norm"):
            cols[name] = np.asarray(m[name], np.float64).reshape(-1)
        table = pd.DataFrame(cols)
        oracle_doc = [{"task": t, **o} for t, o in enumerate(oracle)]
        title = f"adaptation from {init}: {n_tasks} unseen tasks x {n_seeds} seeds"
        files = {
            "metrics.parquet": _parquet(table),
            "oracle.json": (json.dumps(oracle_doc, indent=1) + "\n").encode(),
            "curves.png": curve_band_png(g, title, oracle=float(g_oracle.mean())),
        }
        return summary, files

    init_id = "random" if init_params is None else _params_digest(init_params)
    job = Job(
        kind="adapt",
        identity={
            "seed": int(seed),
            "init": init,
            "init_params": init_id,
            "unseen_tasks": int(n_tasks),
            "seeds": int(n_seeds),
            "config": _identity_config(cfg_a),
        },
        doc={
            "algo": "vdrl",
            "init": init,
            "init_params": init_id,
            "seed": int(seed),
            "unseen_tasks": int(n_tasks),
            "seeds": int(n_seeds),
            "iterations": total,
            "oracle_seconds": float(oracle_seconds),
            **(info or {}),
        },
        total=total,
        chunk=chunk,
        unit="it",
        init=lambda: adapter.init(keys),
        compile_advance=compile_advance,
        finish=finish,
        axis=1,
    )
    return run_job(job, out, cfg_a, **kwargs)
