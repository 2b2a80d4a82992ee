"""Training throughput benchmark (``uavmeta bench train``)."""

from __future__ import annotations

import json
import time

import jax

__all__ = ["bench_train", "time_train"]


def time_train(cfg, algo: str, n_seeds: int, iterations: int, episodes: int) -> dict:
    """Wall time of ``jit(vmap(train))`` over `n_seeds` seeds: first call (compile + run)
    and a second call (run only). Returns seconds and iterations/s of the second call
    (one iteration = one update of every seed)."""
    from uavmeta.algos.train import make_train, seed_keys

    cfg = cfg.model_copy(
        update={"train": cfg.train.model_copy(update={"episodes_per_iteration": episodes})}
    )
    train = jax.jit(jax.vmap(make_train(cfg, algo, iterations=iterations)))
    keys = seed_keys(range(n_seeds))
    t0 = time.perf_counter()
    jax.block_until_ready(train(keys))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(train(keys))
    second = time.perf_counter() - t0
    return {
        "algo": algo,
        "seeds": n_seeds,
        "episodes": episodes,
        "iterations": iterations,
        "first_call_s": first,
        "run_s": second,
        "it_per_s": iterations / second,
    }


def bench_train(cfg, quick: bool = False) -> dict:
    """Print a table, then one JSON line: VD-RL iterations/s for 32 seeds with 1 and 64
    episodes per iteration, and 10 seeds x 2000 iterations wall time incl. compile."""
    from rich.console import Console
    from rich.table import Table

    iters = 100 if quick else 500
    rows = [time_train(cfg, "vdrl", 32, iters, 1), time_train(cfg, "vdrl", 32, iters // 5, 64)]
    full_iters = 200 if quick else 2000
    t0 = time.perf_counter()
    from uavmeta.algos.train import train_seeds

    jax.block_until_ready(train_seeds(cfg, "vdrl", range(10), iterations=full_iters))
    ten = time.perf_counter() - t0
    table = Table(title=f"VD-RL training throughput ({jax.devices()[0].platform})")
    for col in ("seeds", "episodes/it", "iterations", "compile+run s", "run s", "it/s"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(
            str(r["seeds"]),
            str(r["episodes"]),
            str(r["iterations"]),
            f"{r['first_call_s']:.2f}",
            f"{r['run_s']:.2f}",
            f"{r['it_per_s']:.1f}",
        )
    table.add_row("10", "1", str(full_iters), f"{ten:.2f}", "-", "-")
    Console().print(table)
    doc = {
        "bench": "train",
        "quick": quick,
        "device": str(jax.devices()[0]),
        "vdrl_32seeds_1ep_it_per_s": rows[0]["it_per_s"],
        "vdrl_32seeds_64ep_it_per_s": rows[1]["it_per_s"],
        "vdrl_32seeds_1ep_compile_s": rows[0]["first_call_s"] - rows[0]["run_s"],
        "vdrl_10seeds_iterations": full_iters,
        "vdrl_10seeds_wall_s": ten,
    }
    print(json.dumps(doc))
    return doc
