"""Meta-training throughput (``uavmeta bench meta``): meta-iterations/s of one run,
against VD-RL iterations/s of one seed measured in the same process."""

from __future__ import annotations

import time

import jax

from uavmeta._io import to_json

__all__ = ["bench_meta", "time_meta"]


def _timed(fn, state, repeats: int) -> tuple[float, float]:
    """(first call s (compile + run), best of `repeats` later calls s)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(state))
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(state))
        best = min(best, time.perf_counter() - t0)
    return first, best


def time_meta(cfg, n_meta: int, repeats: int = 2) -> dict:
    """Seconds of `n_meta` meta-iterations (J = ``cfg.meta.tasks``) and of the same number
    of experiences spent by plain VD-RL (``J (inner_steps + 1)`` iterations per
    meta-iteration), both one jitted scan on one run."""
    from uavmeta.algos.train import make_trainer
    from uavmeta.meta.maml import make_meta_trainer
    from uavmeta.meta.tasks import run_key, sample_run_layout

    key = run_key(0)
    mt = make_meta_trainer(cfg)
    layout, tasks = sample_run_layout(cfg, key), mt.tasks(key, 0, n_meta)
    meta = jax.jit(lambda s: mt.run(s, layout, tasks))
    m_first, m_run = _timed(meta, mt.init(key), repeats)
    per = cfg.meta.tasks * (cfg.meta.inner_steps + 1)
    tr = make_trainer(cfg)
    vd = jax.jit(lambda s: tr.run(s, n_meta * per))
    v_first, v_run = _timed(vd, tr.init(key), repeats)
    return {
        "tasks": cfg.meta.tasks,
        "inner_steps": cfg.meta.inner_steps,
        "meta_iterations": n_meta,
        "meta_compile_s": m_first - m_run,
        "meta_run_s": m_run,
        "meta_it_per_s": n_meta / m_run,
        "vdrl_iterations": n_meta * per,
        "vdrl_run_s": v_run,
        "vdrl_it_per_s": n_meta * per / v_run,
        "meta_vs_same_experiences_vdrl": m_run / v_run,
    }


def bench_meta(cfg, quick: bool = False) -> dict:
    """Print a table, then one JSON line: meta-iterations/s (second order, and first
    order) and the cost of a meta-iteration relative to VD-RL spending the same
    experiences."""
    from rich.table import Table

    from uavmeta._terminal import table_console

    n = 5 if quick else 40
    rows = {"second order": time_meta(cfg, n)}
    fo = cfg.model_copy(update={"meta": cfg.meta.model_copy(update={"first_order": True})})
    rows["first order"] = time_meta(fo, n)
    table = Table(title=f"meta-training throughput, J = {cfg.meta.tasks} ({jax.devices()[0]})")
    for col in ("meta-gradient", "meta-it", "compile s", "meta-it/s", "VD-RL it/s", "ratio"):
        table.add_column(col, justify="right")
    for name, r in rows.items():
        table.add_row(
            name,
            str(r["meta_iterations"]),
            f"{r['meta_compile_s']:.1f}",
            f"{r['meta_it_per_s']:.2f}",
            f"{r['vdrl_it_per_s']:.1f}",
            f"{r['meta_vs_same_experiences_vdrl']:.2f}x",
        )
    table_console().print(table)  # a piped log keeps its numbers whole
    so, fo_r = rows["second order"], rows["first order"]
    doc = {
        "bench": "meta",
        "quick": quick,
        "device": str(jax.devices()[0]),
        "tasks": so["tasks"],
        "meta_it_per_s": so["meta_it_per_s"],
        "meta_compile_s": so["meta_compile_s"],
        "first_order_meta_it_per_s": fo_r["meta_it_per_s"],
        "vdrl_it_per_s": so["vdrl_it_per_s"],
        "meta_vs_same_experiences_vdrl": so["meta_vs_same_experiences_vdrl"],
    }
    print(to_json(doc))
    return doc
