"""Big worlds: how much memory training needs (before it starts), and how throughput
and memory grow with N, C, U and K (``uavmeta bench scale``).

`estimate_memory` adds up the arrays one training iteration of every seed holds at once,
from their shapes (`jax.eval_shape`, nothing is computed): the world (`EnvParams`, one
per episode in ``resample`` mode), the episodes (`Episode`) and their `Experience`, the
networks with their optimiser state and gradient, the networks' activations over the
experience, and the learner's largest intermediate (the wall-time credit compares every
decision with every flight: ``E (N K)^2`` entries). `check_memory` refuses, with that
estimate in one line, a run that would not fit in the memory available now
(`available_memory`: /proc/meminfo, the cgroup's limit where one is set, and
``ulimit -v``).

`bench_scale` varies one size at a time from the given preset up to the big world
(N = 50 drones, C = 100 clusters, U = 10,000 users, K = 20 steps), then all at once, and
reports training episodes/s (rollout and update), the estimate and the memory XLA plans
for the compiled training program (arguments + outputs + temporaries).
"""

from __future__ import annotations

import json
import math
import time

import jax
import numpy as np

from uavmeta._host import gib_text, memory_left

__all__ = [
    "BIG_WORLD",
    "MEMORY_HEADROOM",
    "RUN_ALLOWANCE",
    "TABLE_COPIES",
    "MemoryRefusal",
    "available_memory",
    "bench_scale",
    "check_memory",
    "estimate_memory",
    "memory_parts",
    "metrics_row_bytes",
    "plot_scale",
    "scale_points",
]

BIG_WORLD = {"n_drones": 50, "n_clusters": 100, "users": 10_000, "max_steps": 20}
"""The big world of `bench_scale`: N, C, U (users in all) and K."""


class MemoryRefusal(RuntimeError):
    """A run whose estimated memory exceeds what is available (one-line message)."""


def _nbytes(tree) -> int:
    return int(sum(math.prod(x.shape) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree)))


def memory_parts(
    cfg,
    n_seeds: int,
    episodes: int | None = None,
    algo: str | None = None,
    evaluation: bool = False,
) -> dict:
    """The terms of `estimate_memory` in bytes, by name (all for `n_seeds` seeds):
    ``env`` (EnvParams: one world, or one per episode in resample mode), ``episodes``
    (Episode [E, ...]), ``experience`` (Experience [E, ...]), ``networks`` (parameters x 8:
    the training state, parameters and two Adam moments, twice, since the run keeps the
    last chunk's state for a checkpoint or a stop while the next chunk computes its own,
    and the gradient and the update), ``activations`` (each hidden layer's
    output over the experience, kept for the backward pass, and its gradient: 2 x 4 E N K
    sum(hidden) per network, plus the actor's logits 3 x 4 E N K L), ``credit`` (the
    wall-time credit's comparison of every decision with every flight, 9 E (N K)^2 bytes:
    a bool and two float32) and ``metrics`` (the run's metrics, held until it ends:
    ``train.iterations`` x `metrics_row_bytes`). Heuristics have no learner terms.
    `algo` defaults to the config's ``algo.name``. With `evaluation` (`uavmeta
    evaluate`: `episodes` episodes per seed rolled out once, no update) the networks
    count once and the update's activations, credit and metrics not at all."""
    from uavmeta.algos.networks import net_spec
    from uavmeta.algos.train import configured_algorithm, episode_batch, resolve_config, seed_env

    algorithm = configured_algorithm(cfg, algo)
    cfg = resolve_config(cfg, algo)
    n_ep = int(episodes if episodes is not None else cfg.train.episodes_per_iteration)
    spec = net_spec(cfg)
    policy = algorithm.policy(spec)

    def shapes(key):
        world = seed_env(key, cfg)
        params = algorithm.init(key, spec)
        pparams = algorithm.policy_params(params, world[2])
        batch = episode_batch(cfg, world, policy, pparams, key, key, n_ep, spec)
        return batch.envs, batch.episodes, batch.experience, params

    env, ep, exp, params = jax.eval_shape(shapes, jax.random.key(0))
    n, k, loc = spec.n_drones, cfg.world.max_steps, spec.n_locations
    ek = n_ep * n * k
    learns = algorithm.learns and not evaluation
    hidden = sum(spec.actor_hidden) + sum(spec.critic_hidden)
    parts = {
        "env": _nbytes(env),
        "episodes": _nbytes(ep),
        "experience": _nbytes(exp),
        "networks": 8 * _nbytes(params) if learns else (_nbytes(params) if evaluation else 0),
        "activations": (2 * 4 * ek * hidden + 3 * 4 * ek * loc) if learns else 0,
        "credit": 9 * n_ep * (n * k) ** 2 if learns else 0,
        "metrics": 0 if evaluation else int(cfg.train.iterations) * metrics_row_bytes(n),
    }
    return {name: int(v) * int(n_seeds) for name, v in parts.items()}


TABLE_COPIES = 4.5
"""Peak memory of a run's last step (the metrics table, its parquet bytes, the summary
and the learning curve) in sizes of the float64 table: measured 3.8-4.2 over 10^6 rows
with N = 5 and N = 20 (2026-12-21)."""


def metrics_row_bytes(n_drones: int) -> int:
    """Bytes a run holds for the metrics of one seed and iteration by its end: the m = 7
    + 2 N values (G, v0, the two losses, entropy, gradient norm, the non-finite bits,
    each drone's service and value) as float32 twice (the chunks so far and their
    concatenation for a checkpoint), then the table of m + 2 float64 columns
    `TABLE_COPIES` times. About 820 B for N = 5 and 2,140 for N = 20, against 701 and
    1,685 measured over 10^6 rows (the last step's peak plus the float32 metrics)."""
    m = 7 + 2 * int(n_drones)
    return int(2 * 4 * m + TABLE_COPIES * 8 * (m + 2))


def estimate_memory(
    cfg,
    n_seeds: int,
    episodes: int | None = None,
    algo: str | None = None,
    evaluation: bool = False,
) -> int:
    """Bytes that training `n_seeds` seeds with `episodes` episodes per iteration (default
    ``train.episodes_per_iteration``), or evaluating them on `episodes` episodes each
    (`evaluation`), holds at once: the sum of `memory_parts`. An
    estimate from array shapes: XLA's own plan for the compiled program (reported beside
    it by ``uavmeta bench scale``) differs by its fusions and buffer reuse."""
    return int(sum(memory_parts(cfg, n_seeds, episodes, algo, evaluation).values()))


def available_memory() -> int:
    """Bytes of memory this process may still allocate now: `uavmeta._host.memory_left`,
    the tightest of MemAvailable (/proc/meminfo), the cgroup's remaining allowance
    (v2 and v1, along the process's cgroup path) and ``ulimit -v`` less the address
    space taken. An int that also names which bound it is (``.limit``); 0 where none is
    readable (macOS), and then no run is refused."""
    return memory_left()


def world_label(cfg) -> str:
    """``N=5, C=10, U=300, K=8``."""
    w = cfg.world
    return (
        f"N={w.n_drones}, C={w.n_clusters}, U={w.n_clusters * w.users_per_cluster}, K={w.max_steps}"
    )


MEMORY_HEADROOM = 0.9
"""`check_memory` refuses a run whose estimate exceeds this share of the memory
available: whole runs of many seeds have measured up to 10% above the estimate
(docs/scale.md), and the rest of the machine needs some too."""


RUN_ALLOWANCE = 512 * 2**20
"""Bytes `check_memory` adds to the estimate: what a run's process gains beyond its
arrays once the check has passed (compiling the program, XLA's buffers and runtime):
measured 0.47 GiB on a tiny world of 2,300 seeds (peak 2.19 GiB, estimate 1.34 GiB, the
process at 0.38 GiB when it checked). Without it a run accepted just under the limit of
a small machine or container did not fit."""


def check_memory(
    cfg,
    n_seeds: int,
    episodes: int | None = None,
    algo: str | None = None,
    seeds_name: str | None = "--seeds",
    episodes_name: str | None = "train.episodes_per_iteration",
    evaluation: bool = False,
    iterations_name: str | None = "--iterations",
) -> int:
    """The estimate of `estimate_memory` (of training, or with `evaluation` of
    evaluating), or `MemoryRefusal` with a one-line message (estimate, available, what
    to lower: `seeds_name`, `episodes_name` and, where the metrics are most of it,
    `iterations_name`, each None where the command cannot lower it) when it, plus
    `RUN_ALLOWANCE`, exceeds `MEMORY_HEADROOM` of `available_memory` (the message then
    names the bound, e.g. the cgroup or ``ulimit -v``). Where ``ulimit -v`` leaves too
    little address space for any run, it refuses before building anything (so before
    XLA starts), naming the limit and the least that would do."""
    have = available_memory()
    space = getattr(have, "address_space", None)
    if space and RUN_ALLOWANCE > MEMORY_HEADROOM * have:
        # no run fits: say so before `memory_parts` starts XLA, which under a small
        # ulimit -v aborts in C++ (std::bad_alloc, or no memory for thread-local data)
        limit, taken, xla = space
        least = taken + xla + RUN_ALLOWANCE / MEMORY_HEADROOM
        to_start = f", about {gib_text(xla)} more for XLA to start" if xla else ""
        raise MemoryRefusal(
            f"memory: ulimit -v limits this process to {gib_text(limit)} of address space "
            f"(RLIMIT_AS), less than any run needs: {gib_text(taken)} taken{to_start} and "
            f"{gib_text(RUN_ALLOWANCE)} to compile and run, within {MEMORY_HEADROOM:.0%} of "
            f"what is left; raise it to at least {gib_text(least)} "
            f"(ulimit -v {math.ceil(least / 1024)})"
        )
    parts = memory_parts(cfg, n_seeds, episodes, algo, evaluation)
    need = int(sum(parts.values()))
    known = bool(have) or getattr(have, "limit", None) is not None  # a plain 0: unknown
    if known and need + RUN_ALLOWANCE > MEMORY_HEADROOM * have:
        n_ep = episodes if episodes is not None else cfg.train.episodes_per_iteration
        name = algo or cfg.algo.name
        what = f"{name} on {n_seeds} seed(s) x {n_ep} episode(s) per iteration"
        if evaluation:
            what = f"evaluating {name} on {n_seeds} seed(s) x {n_ep} episode(s) each"
        names = (seeds_name, episodes_name)
        metrics = ""
        if parts["metrics"] > need / 2:
            names = (seeds_name, iterations_name)
            metrics = (
                f", of which {gib_text(parts['metrics'])} for the metrics of its "
                f"{cfg.train.iterations} iterations, held until it ends"
            )
        lower = " or ".join(name for name in names if name)
        bound = f" ({have.limit})" if getattr(have, "limit", None) else ""
        raise MemoryRefusal(
            f"memory: {what} of a world with {world_label(cfg)} needs about {gib_text(need)} "
            f"(estimate{metrics}) and {gib_text(RUN_ALLOWANCE)} more to compile and run, more "
            f"than {MEMORY_HEADROOM:.0%} of the {gib_text(have)} available{bound}; "
            f"use fewer {lower}"
        )
    return need


def _with_world(cfg, **world):
    """`cfg` with world fields replaced (``users`` sets users_per_cluster = U / C)."""
    w = dict(world)
    users = w.pop("users", None)
    n_c = w.get("n_clusters", cfg.world.n_clusters)
    if users is not None:
        w["users_per_cluster"] = max(1, int(round(users / n_c)))
    elif "n_clusters" in w:  # hold U fixed while C varies
        u = cfg.world.n_clusters * cfg.world.users_per_cluster
        w["users_per_cluster"] = max(1, int(round(u / n_c)))
    new = cfg.world.model_copy(update=w)
    type(new).model_validate(new.model_dump())  # bounds of config.py
    return cfg.model_copy(update={"world": new})


def scale_points(cfg, quick: bool = False) -> list[tuple[str, object, dict]]:
    """(axis, value, world update) of every point of `bench_scale`: the base world, then
    N, C, U, K varied one at a time up to `BIG_WORLD` (U held while C varies), then the
    big world itself."""
    w = cfg.world
    base = {
        "n_drones": w.n_drones,
        "n_clusters": w.n_clusters,
        "users": w.n_clusters * w.users_per_cluster,
        "max_steps": w.max_steps,
    }
    ladders = {
        "n_drones": [10, 20, 50] if not quick else [50],
        "n_clusters": [25, 50, 100] if not quick else [100],
        "users": [1000, 3000, 10_000] if not quick else [10_000],
        "max_steps": [12, 16, 20] if not quick else [20],
    }
    points = [("base", "-", {})]
    for axis, values in ladders.items():
        for v in values:
            if v != base[axis]:
                points.append((axis, v, {axis: v}))
    points.append(("big world", "-", dict(BIG_WORLD)))
    return points


def _measure(cfg, episodes: int, iterations: int, min_seconds: float = 1.0) -> dict:
    """Training episodes/s of the config's algorithm (VD-RL by default) on one seed
    (`episodes` per iteration, a chunk of `iterations` iterations compiled once, run once
    to warm up, then again and again for at least `min_seconds` and 3 runs, the fastest
    run counted) and XLA's memory plan of that compiled chunk."""
    from uavmeta.algos.train import make_trainer, seed_keys

    cfg = cfg.model_copy(
        update={"train": cfg.train.model_copy(update={"episodes_per_iteration": episodes})}
    )
    keys = seed_keys([0])
    trainer = make_trainer(cfg)
    state = jax.jit(jax.vmap(trainer.init))(keys)
    chunk = jax.jit(jax.vmap(lambda st: trainer.run(st, iterations)))
    t0 = time.perf_counter()
    compiled = chunk.lower(state).compile()
    compile_s = time.perf_counter() - t0
    mem = compiled.memory_analysis()
    xla = None
    if mem is not None:
        xla = int(
            mem.argument_size_in_bytes
            + mem.output_size_in_bytes
            - mem.alias_size_in_bytes
            + mem.temp_size_in_bytes
        )
    state, _ = jax.block_until_ready(compiled(state))  # first run (warm caches)
    times, t_end = [], time.perf_counter() + min_seconds
    while len(times) < 3 or time.perf_counter() < t_end:
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(state))  # the same chunk again: same work
        times.append(time.perf_counter() - t0)
    run_s = min(times)  # on a shared machine the fastest run is the least disturbed
    return {
        "episodes_per_s": episodes * iterations / run_s,
        "iteration_s": run_s / iterations,
        "compile_s": compile_s,
        "xla_bytes": xla,
    }


def bench_scale(
    cfg, quick: bool = False, episodes: int = 8, iterations: int = 3, log=print
) -> list[dict]:
    """Measure every point of `scale_points` (one seed, VD-RL): one dict per point with
    axis, value, world (label), training episodes/s and seconds per iteration, compile
    seconds,
    estimate_bytes (`estimate_memory`) and xla_bytes (XLA's plan of the compiled
    training chunk: arguments + outputs + temporaries). A point whose estimate exceeds
    `available_memory` is not run; its row says so (``skipped``)."""
    rows = []
    have = available_memory()
    for axis, value, update in scale_points(cfg, quick):
        cfg_p = _with_world(cfg, **update)
        est = estimate_memory(cfg_p, 1, episodes)
        row = {"axis": axis, "value": value, "world": world_label(cfg_p), "estimate_bytes": est}
        if have and est > have:
            row["skipped"] = f"needs about {gib_text(est)} (estimate), {gib_text(have)} available"
            log(f"  {row['world']}: skipped, {row['skipped']}")
        else:
            row.update(_measure(cfg_p, episodes, iterations))
            log(
                f"  {row['world']}: {row['episodes_per_s']:.1f} training episodes/s, "
                f"estimate {est / 2**20:.1f} MiB, XLA {(row['xla_bytes'] or 0) / 2**20:.1f} MiB"
            )
        rows.append(row)
    return rows


def plot_scale(rows: list[dict], path) -> None:
    """PNG at `path`: one panel per axis (N, C, U, K), training episodes/s (log scale,
    left) and memory (estimate and XLA's plan, MiB, right) against the size, starting
    from the base world."""
    from uavmeta._io import write_bytes_atomic
    from uavmeta._plot import new_figure, png_bytes

    base = next(r for r in rows if r["axis"] == "base")
    names = {
        "n_drones": "drones N",
        "n_clusters": "clusters C (U held)",
        "users": "users U",
        "max_steps": "steps K",
    }
    keys = {"n_drones": "N", "n_clusters": "C", "users": "U", "max_steps": "K"}
    fig, axes = new_figure(1, 4, figsize=(20, 4.2))
    fig.subplots_adjust(wspace=0.6)
    for ax, (axis, label) in zip(axes, names.items(), strict=True):
        pts = [base] + [r for r in rows if r["axis"] == axis and "skipped" not in r]
        xs = [_world_value(r["world"], keys[axis]) for r in pts]
        ax.plot(xs, [r["episodes_per_s"] for r in pts], "o-", label="training episodes/s")
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("episodes/s (1 seed)")
        ax.grid(alpha=0.3)
        twin = ax.twinx()
        twin.plot(
            xs, [r["estimate_bytes"] / 2**20 for r in pts], "^:", color="C3", label="estimate MiB"
        )
        twin.plot(
            xs, [(r["xla_bytes"] or 0) / 2**20 for r in pts], "v:", color="C4", label="XLA plan MiB"
        )
        twin.set_ylabel("memory (MiB)")
        twin.set_ylim(bottom=0)  # from 0: a change of 1.4 -> 2.0 MiB is not a tenfold one
        if axis == "n_drones":
            lines = ax.get_legend_handles_labels()
            more = twin.get_legend_handles_labels()
            # A figure legend below the panels: one on `ax` was drawn under the twin
            # axes' markers (twinx axes are drawn after `ax`), which covered its text.
            fig.legend(
                lines[0] + more[0],
                lines[1] + more[1],
                fontsize=9,
                loc="upper center",
                bbox_to_anchor=(0.5, 0.0),
                ncol=3,
            )
    big = [r for r in rows if r["axis"] == "big world" and "skipped" not in r]
    if big:
        b = big[0]
        fig.suptitle(
            f"big world {b['world']}: {b['episodes_per_s']:.1f} training episodes/s, "
            f"memory {b['estimate_bytes'] / 2**20:.0f} MiB estimated, "
            f"{(b['xla_bytes'] or 0) / 2**20:.0f} MiB planned by XLA",
            y=1.02,
        )
    write_bytes_atomic(png_bytes(fig), path)


def _world_value(label: str, key: str) -> int:
    """The value of `key` (N, C, U or K) in a `world_label`."""
    parts = dict(p.split("=") for p in label.split(", "))
    return int(parts[key])


def rows_json(rows: list[dict]) -> str:
    """The rows of `bench_scale` as one JSON line."""
    return json.dumps({"bench": "scale", "points": rows}, default=str)
