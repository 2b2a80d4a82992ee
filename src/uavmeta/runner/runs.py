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
import json
import os
import platform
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

__all__ = [
    "NonFiniteError",
    "Run",
    "RunError",
    "environment_info",
    "evaluate_run",
    "load_run",
    "run_summary",
    "save_run",
    "train_run",
]

CHECKPOINT_FILE = "checkpoint.npz"


class RunError(ValueError):
    """A run directory that cannot be created, resumed or loaded (one-line message)."""


class NonFiniteError(RuntimeError):
    """Training produced a NaN or inf; the message names the iteration, seed and quantity."""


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
    from uavmeta.algos.train import configured_algorithm, seed_keys

    algorithm = configured_algorithm(cfg, algo)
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


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def environment_info() -> dict:
    """Package versions and the platform, recorded in every run.json."""
    from importlib import metadata

    versions = {}
    for dist in ("uavmeta", "jax", "jaxlib", "numpy", "optax", "pydantic", "scipy", "pandas"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    return {
        "versions": versions,
        "platform": {
            "python": platform.python_version(),
            "system": platform.platform(),
            "machine": platform.machine(),
            "cpus": os.cpu_count(),
            "jax_devices": [str(d) for d in jax.devices()],
        },
    }


def _new_run_dir(out: Path, files: dict[str, bytes], force: bool) -> None:
    """Create `out` holding `files` atomically: a temporary sibling renamed into place
    (an existing `out` is replaced only when `force`)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        for name, data in files.items():
            (tmp / name).write_bytes(data)
            (tmp / name).chmod(0o666 & ~_umask())
        tmp.chmod(0o777 & ~_umask())
        if out.exists():
            if not force:
                raise RunError(f"--out: {str(out)!r} exists; pass --force to replace it")
            if out.is_dir():
                shutil.rmtree(out)
            else:
                out.unlink()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _config_yaml(cfg) -> bytes:
    return yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False).encode()


def _final_files(out: Path, cfg, algo: str, seeds, params, table, doc: dict) -> dict:
    """Write metrics.parquet, params.npz and curve.png atomically, then run.json."""
    import io

    from uavmeta.runner.plots import plot_learning_curve

    buf = io.BytesIO()
    table.to_parquet(buf, index=False)
    write_bytes_atomic(buf.getvalue(), out / "metrics.parquet")
    buf = io.BytesIO()
    np.savez(buf, **_flat_params(params))
    write_bytes_atomic(buf.getvalue(), out / "params.npz")
    n = len(list(seeds))
    plot_learning_curve(table, out / "curve.png", title=f"{algo}, {n} seed{'s' if n != 1 else ''}")
    write_json_atomic(doc, out / "run.json")
    return doc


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
    _new_run_dir(out, {"config.yaml": _config_yaml(cfg)}, force)
    return _final_files(out, cfg, algo, seeds, params, table, doc)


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
):
    """Train `algo` on every seed in checkpointed chunks and write the run directory.

    New run: `out` must not exist (unless `force`). ``resume=True``: `out` must hold a
    run of the same algorithm, seeds and config (``run`` section aside); training goes on
    from its checkpoint and ends exactly as an uninterrupted run would. Every
    ``cfg.run.chunk_iterations`` iterations control returns here for the progress bar
    (tqdm on stderr when `progress`), the non-finite guard and, at most every
    ``cfg.run.checkpoint_seconds``, a checkpoint. SIGINT/SIGTERM save a checkpoint,
    print how to resume (`resume_command`) and exit 130/143. A NaN or inf raises
    `NonFiniteError` after saving the last good state. Returns the run.json document.
    """
    from uavmeta.algos.train import make_trainer, resolve_config, seed_keys
    from uavmeta.runner.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
    from uavmeta.runner.loop import ChunkRunner, chunk_bounds
    from uavmeta.runner.metrics import metrics_table

    cfg = resolve_config(cfg, algo)  # config.yaml records the options that ran
    out = Path(out)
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
    trainer = make_trainer(cfg, algo)
    keys = seed_keys(seeds)
    init = jax.jit(jax.vmap(trainer.init))
    ckpt_path = out / CHECKPOINT_FILE

    if resume:
        doc = _read_run_json(out)
        if doc.get("status") == "complete":
            raise RunError(f"--resume: {str(out)!r} is already complete")
        template = jax.eval_shape(init, keys)
        if ckpt_path.is_file():
            try:
                _, state, metrics_np = load_checkpoint(ckpt_path, identity, template)
            except CheckpointError as err:
                raise RunError(str(err)) from None
            start = int(np.asarray(state.iteration).min())
            chunks_done = [metrics_np] if start > 0 else []
        else:  # interrupted before its first checkpoint: start afresh in place
            state, start, chunks_done = None, 0, []
        stored_cfg = yaml.safe_load((out / "config.yaml").read_text())
        from uavmeta.runner.checkpoints import config_differences

        diff = config_differences(
            {k: v for k, v in stored_cfg.items() if k != "run"}, identity["config"]
        )
        if diff:
            raise RunError(
                f"--resume: {str(out)!r} was run with another config ({', '.join(diff[:3])} differ)"
            )
    else:
        doc = {
            "algo": algo,
            "seeds": seeds,
            "iterations": total,
            "episodes_per_iteration": cfg.train.episodes_per_iteration,
            "mode": cfg.tasks.mode,
            "metrics": "metrics.parquet",
            **environment_info(),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            **(info or {}),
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

    hint = resume_command or f"uavmeta train ... --out {out} --resume"
    saved = {"iteration": start if state is not None else -1}
    host = {"state": state}

    def checkpoint(iteration: int) -> None:
        if host["state"] is None or saved["iteration"] == iteration:
            return
        merged = _concat_metrics(chunks_done)
        header = {**identity, "iteration": iteration, "total": total, **environment_info()}
        save_checkpoint(ckpt_path, header, host["state"], merged)
        saved["iteration"] = iteration

    def on_stop(signum: int) -> None:
        it = int(np.asarray(host["state"].iteration).min()) if host["state"] is not None else 0
        checkpoint(it)
        write_json_atomic({**doc, "status": "interrupted", "iteration": it}, out / "run.json")
        if bar is not None:
            bar.close()
        name = signal_name(signum)
        where = f"checkpoint at iteration {it}/{total}" if it > 0 else "nothing to keep yet"
        print(f"{name}: stopped, {where} in {out}; resume with: {hint}", file=sys.stderr)

    bar = None
    t_start = time.perf_counter()
    with ChunkRunner(on_stop) as runner:
        status = _status_line(progress, f"train {algo}")
        if host["state"] is None:
            host["state"] = jax.tree.map(np.asarray, runner.call(lambda: init(keys), status=status))
            saved["iteration"] = -1
        bounds = chunk_bounds(start, total, chunk)
        if bounds:
            advance = jax.jit(jax.vmap(lambda st: trainer.run(st, chunk, limit=total)))
            compiled = runner.call(lambda: advance.lower(host["state"]).compile(), status=status)
        if status is not None:
            status(None)
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total, initial=start, desc=f"train {algo}", unit="it", file=sys.stderr)
        last_ckpt = time.monotonic()
        for i0, i1 in bounds:
            new_state, metrics = runner.call(
                lambda st=host["state"]: jax.tree.map(np.asarray, compiled(st))
            )
            n = i1 - i0
            metrics = {k: v[:, :n] for k, v in metrics.items()}
            problem = _first_nonfinite(metrics["nonfinite"], seeds, i0)
            if problem is not None:
                checkpoint(i0)
                if bar is not None:
                    bar.close()
                kept = (
                    f"last good checkpoint: {ckpt_path} (iteration {i0})"
                    if saved["iteration"] == i0 and i0 > 0
                    else "no iteration completed cleanly; nothing kept"
                )
                write_json_atomic({**doc, "status": "diverged", "iteration": i0}, out / "run.json")
                raise NonFiniteError(f"train: {problem}; {kept}")
            host["state"] = new_state
            chunks_done.append(metrics)
            if bar is not None:
                bar.update(n)
            if time.monotonic() - last_ckpt >= cfg.run.checkpoint_seconds or i1 == total:
                runner.call(checkpoint, i1)
                last_ckpt = time.monotonic()
        if bar is not None:
            bar.close()
            bar = None
        params = host["state"].params
        table = metrics_table(_concat_metrics(chunks_done), seeds)
        wall = time.perf_counter() - t_start
        final = {
            **doc,
            "status": "complete",
            "iterations": total,
            "wall_s": wall + float(doc.get("wall_s", 0.0)) if resume else wall,
            "summary": run_summary(table),
        }
        final.pop("iteration", None)
        runner.call(_final_files, out, cfg, algo, seeds, params, table, final)
    return final


def signal_name(signum: int) -> str:
    """``SIGINT`` for 2 and so on."""
    import signal

    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _concat_metrics(chunks: list[dict]) -> dict:
    if not chunks:
        return {}
    return {k: np.concatenate([c[k] for c in chunks], axis=1) for k in chunks[0]}


def _status_line(progress: bool, desc: str):
    """A callback showing ``desc: compiling N s`` on stderr while XLA compiles; called
    with None to finish the line."""
    if not progress:
        return None
    state = {"shown": False, "last": -1e9}
    tty = sys.stderr.isatty()

    def status(seconds):
        if seconds is None:
            if state["shown"]:
                print(file=sys.stderr, flush=True)
            return
        # On a terminal the line is redrawn; in a log, one line every 10 s.
        if not tty and seconds - state["last"] < 10.0:
            return
        state["shown"], state["last"] = True, seconds
        end = "\r" if tty else "\n"
        print(f"{desc}: compiling ... {seconds:.0f} s", end=end, file=sys.stderr, flush=True)

    return status


def _read_run_json(path: Path) -> dict:
    try:
        doc = json.loads((path / "run.json").read_text())
    except FileNotFoundError:
        raise RunError(f"{str(path)!r} is not a run directory (no run.json)") from None
    except (OSError, ValueError) as err:
        raise RunError(f"{str(path / 'run.json')!r}: unreadable ({err})") from None
    if not isinstance(doc, dict) or "algo" not in doc or "seeds" not in doc:
        raise RunError(f"{str(path / 'run.json')!r}: not a uavmeta run.json")
    return doc


def _version() -> str:
    from uavmeta import __version__

    return __version__


def load_run(path) -> Run:
    """Load a run directory written by `save_run` (config, metrics, parameters)."""
    from uavmeta.config import config_from_dict

    path = Path(path)
    info = _read_run_json(path)
    status = info.get("status", "complete")
    if status != "complete":
        cmd = info.get("command") or "uavmeta train ..."
        raise RunError(
            f"{str(path)!r} is not complete (status {status}); resume it with: {cmd} --resume"
        )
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
