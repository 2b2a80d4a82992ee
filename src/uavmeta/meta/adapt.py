"""Fast adaptation to unseen tasks: VD-RL from a given initialisation, and its summary.

The study runs VD-RL for I iterations (``train.iterations``) on each of T unseen tasks
(`uavmeta.meta.tasks.unseen_tasks`) with S seeds each, from one initialisation:

- ``meta``: the meta-trained parameters (`uavmeta.meta.maml`);
- ``pre``: the pre-trained parameters (`uavmeta.meta.pretrain`);
- ``random``: a fresh random initialisation per (task, seed) (the "original VD-RL").

The T x S runs are one vmapped batch ("pairs", task-major: pair p is task p // S, seed
p % S). Pair (t, s) draws its episodes from ``fold_in(fold_in(unseen_key(t), 2), s)``
(and, for ``random``, its parameters from ``fold_in(that, 3)``), so the three
initialisations see the same episodes' randomness: a paired comparison. The unseen
tasks are always used in ``fixed`` mode, one realization each (the paper's "unseen
environment"; the oracle is defined for one realization), whatever mode the
initialisation was meta-trained in.

Each (task, seed) curve gives a convergence iteration (`uavmeta.runner.metrics.
convergence_iteration`; a curve that does not converge counts as I), the iterations to
reach 95% of the oracle's G on the task (the first iteration at which the moving
average, window 50, of G reaches it; never: I), the final G (mean of the last 10% of
iterations) and final G / oracle G. `adaptation_summary` averages over the T x S curves,
with 95% t-intervals over the T tasks (each task's mean over its seeds).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from uavmeta._io import exclusive_lock, write_json_atomic

__all__ = [
    "Adapter",
    "adaptation_config",
    "adaptation_summary",
    "compare_adaptation_groups",
    "compare_adaptations",
    "iterations_to_target",
    "make_adapter",
    "oracle_lines",
    "pair_keys",
]


def adaptation_config(cfg):
    """`cfg` with ``tasks.mode = fixed``: the unseen tasks are single realizations."""
    if cfg.tasks.mode == "fixed":
        return cfg
    return cfg.model_copy(update={"tasks": cfg.tasks.model_copy(update={"mode": "fixed"})})


def pair_keys(key: jax.Array, n_tasks: int, n_seeds: int) -> jax.Array:
    """Keys [T * S] of the adaptation runs, task-major (module docstring)."""
    from uavmeta.meta.tasks import ADAPT_STREAM, unseen_task_keys

    tk = unseen_task_keys(key, n_tasks)
    seeds = jnp.arange(n_seeds, dtype=jnp.uint32)

    def per_task(k):
        base = jax.random.fold_in(k, ADAPT_STREAM)
        return jax.vmap(lambda s: jax.random.fold_in(base, s))(seeds)

    return jax.vmap(per_task)(tk).reshape(n_tasks * n_seeds)


@dataclasses.dataclass(frozen=True)
class Adapter:
    """The adaptation runs of one study as pure, jittable functions.

    - ``init(keys [P]) -> TrainState [P]`` (the initialisation given to `make_adapter`,
      or a random one per pair when it is None);
    - ``run(states [P], layout, tasks [P], n, limit=None) -> (states, metrics)``: `n`
      more VD-RL iterations of every pair on its own task (a `MetaTask` batch [P]) of the
      run's `layout`; metrics as `uavmeta.algos.train.make_trainer`'s, leaves [P, n, ...].
    """

    init: Callable
    run: Callable


def make_adapter(cfg, init_params=None, algo=None) -> Adapter:
    """Build the `Adapter` of config `cfg` (forced to ``fixed`` mode) starting every pair
    from `init_params` (a parameter tree without a pair axis), or at random (None)."""
    from uavmeta.algos.train import make_trainer

    cfg = adaptation_config(cfg)
    base = make_trainer(cfg, algo, init_params=init_params)

    def init(keys):
        return jax.vmap(base.init)(keys)

    def run(states, layout, tasks, n: int, limit: int | None = None):
        def one(st, task):
            world = (layout, task.pattern, task.env)
            return make_trainer(cfg, algo, world=world).run(st, n, limit)

        return jax.vmap(one)(states, tasks)

    return Adapter(init=init, run=run)


def iterations_to_target(curve, target: float, window: int = 50) -> int | None:
    """First iteration (1-based) at which the trailing moving average (window `window`)
    of `curve` [I] reaches `target`, or None if it never does."""
    from uavmeta.runner.metrics import moving_average

    ma = moving_average(curve, window)
    hit = np.nonzero(ma >= target)[0]
    if hit.size == 0:
        return None
    return int(hit[0]) + min(window, np.asarray(curve).size)


def task_means(values, tasks: int) -> np.ndarray:
    """Per-task means of per-curve values [T * S] (task-major, as `adaptation_summary`
    lists them) -> [T], each over the task's finite values (NaN where it has none;
    `uavmeta.stats.group_means` with the task as the group)."""
    from uavmeta.stats import group_means

    v = np.asarray(values, dtype=float).ravel()
    return group_means(v, np.repeat(np.arange(tasks), v.size // tasks))


def task_interval(values, tasks: int, bounds=None) -> tuple[float, float, float]:
    """``(mean, lo, hi)`` of per-curve values [T * S] (task-major; non-finite ones left
    out): the mean of the T per-task means and its 95% t-interval over them
    (`uavmeta.stats.mean_ci95`, clipped to `bounds`), the unseen task being the unit:
    the seeds of one task share its layout, requests and oracle. Pooling the T x S
    curves as independent made the interval too narrow: it held the true mean in 58% of
    the draws of `benchmarks/interval_coverage.py` (T = 20, S = 10, as much spread
    between tasks as between seeds), the interval over the tasks in 95%. With one task (T = 1) the
    interval is over its seeds: it then speaks of that task only (``interval_unit``).
    The mean is that of the task means, the interval's centre: the mean over the curves
    when every task has as many finite values (a task lacks G / oracle for all its seeds
    or for none)."""
    from uavmeta.stats import mean_ci95

    v = np.asarray(values, dtype=float)
    units = task_means(v, tasks) if tasks > 1 else v
    return mean_ci95(units[np.isfinite(units)], bounds)


def adaptation_summary(curves, oracle_g, init: str, fraction: float = 0.95) -> dict:
    """Summary of the study's learning curves.

    curves [T, S, I] G per task, seed and iteration; oracle_g [T] the oracle's G of each
    task. Returns a dict with, for each quantity, the mean over the T x S curves and its
    95% t-interval with the task as the unit (`task_interval`: the S seeds of a task
    share its layout, requests and oracle, so the curves are not independent; n is the
    number of tasks): convergence_iteration (non-converged count as I; ``converged`` is
    how many curves converged), iterations_to_95pct_oracle (never: I;
    ``reached_95pct_oracle``), final_G (mean of the last 10% of iterations),
    G_over_oracle, plus ``interval_unit``, tasks, seeds, iterations and the per-curve
    values (task-major).

    A task whose oracle G is 0 (no plan serves a request) has no G / oracle and no 95%
    of it to reach: its curves are NaN there, and both quantities are over the other
    curves (``oracle_curves`` of them; ``oracle_zero_tasks`` lists the tasks), as
    `compare_adaptations` leaves out non-finite values.
    """
    from uavmeta.runner.metrics import convergence_bounds, convergence_counted, tail_mean
    from uavmeta.stats import G_BOUNDS, RATIO_BOUNDS

    c = np.asarray(curves, dtype=float)
    n_t, n_s, n_i = c.shape
    served = np.asarray(oracle_g, dtype=float) > 0  # [T]: tasks the oracle can serve
    counted, converged = convergence_counted(c.reshape(n_t * n_s, n_i))
    conv = [int(x) for x in counted]
    n_conv = int(converged.sum())
    reach, final, ratio = [], [], []
    n_reach = 0
    for t in range(n_t):
        for s in range(n_s):
            f = float(tail_mean(c[t, s]))
            final.append(f)
            if not served[t]:  # nothing to reach: 95% of 0 would be "reached" at once
                reach.append(float("nan"))
                ratio.append(float("nan"))
                continue
            r = iterations_to_target(c[t, s], fraction * float(oracle_g[t]))
            n_reach += r is not None
            reach.append(n_i if r is None else r)
            ratio.append(f / float(oracle_g[t]))

    has_oracle = np.repeat(served, n_s)  # per curve, task-major

    def stat(name, values, bounds):
        # clipped to what the quantity can be: few tasks give t-intervals past it
        m, lo, hi = task_interval(values, n_t, bounds)
        return {f"{name}_mean": m, f"{name}_ci95": [lo, hi]}

    counts = convergence_bounds(n_i)  # iterations to 95% of the oracle: likewise
    return {
        "init": init,
        **stat("convergence_iteration", conv, counts),
        "converged": int(n_conv),
        **stat("iterations_to_95pct_oracle", reach, counts),
        "reached_95pct_oracle": int(n_reach),
        **stat("final_G", final, G_BOUNDS),
        **stat("G_over_oracle", ratio, RATIO_BOUNDS),
        "oracle_G_mean": float(np.mean(oracle_g)),
        "oracle_curves": int(has_oracle.sum()),
        "oracle_zero_tasks": [int(t) for t in np.nonzero(~served)[0]],
        "interval_unit": "task" if n_t > 1 else "seed",
        "tasks": int(n_t),
        "seeds": int(n_s),
        "iterations": int(n_i),
        "per_curve": {
            "convergence_iteration": conv,
            "iterations_to_95pct_oracle": reach,
            "final_G": final,
            "G_over_oracle": ratio,
        },
    }


COMPARED = (
    "convergence_iteration",
    "iterations_to_95pct_oracle",
    "final_G",
    "G_over_oracle",
)
"""The per-curve quantities of `adaptation_summary` that `compare_adaptations` pairs."""


def _mean(values: np.ndarray) -> float:
    """The mean of `values`, NaN when there is none (no warning)."""
    return float(values.mean()) if values.size else float("nan")


def _paired_task_means(a: dict, b: dict, name: str) -> tuple[np.ndarray, np.ndarray, int]:
    """Quantity `name` of two paired `adaptation_summary` dicts as per-task means over
    the curves finite in both -> ``(a [U], b [U], lower)``: the U units (the tasks; the
    seeds when there is one task) with a finite pair, and on how many curves a's value
    is below b's."""
    from uavmeta.stats import finite_pairs

    x = np.asarray(a["per_curve"][name], dtype=float)
    y = np.asarray(b["per_curve"][name], dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"{name}: {x.size} curves against {y.size}")
    both = np.isfinite(x) & np.isfinite(y)
    x, y = np.where(both, x, np.nan), np.where(both, y, np.nan)
    lower = int(np.sum(x[both] < y[both]))
    tasks = int(a["tasks"])
    if tasks > 1:
        x, y = task_means(x, tasks), task_means(y, tasks)
    return *finite_pairs(x, y), lower


def _compared(x: np.ndarray, y: np.ndarray, span: float | None, lower: int) -> dict:
    """The comparison of paired unit values x, y [U] of one quantity: means, the mean
    difference with its 95% t-interval (clipped to -+`span`), the ratio of the means
    with Fieller's 95% interval (`uavmeta.stats.ratio_of_means_ci95`), and `lower`."""
    from uavmeta.stats import mean_ci95, ratio_of_means_ci95

    m, lo, hi = mean_ci95(x - y, None if span is None else (-span, span))
    ratio, r_lo, r_hi = ratio_of_means_ci95(x, y)
    return {
        "a_mean": _mean(x),
        "b_mean": _mean(y),
        "difference_mean": m,
        "difference_ci95": [lo, hi],
        "ratio_of_means": ratio,
        "ratio_ci95": [r_lo, r_hi],
        "a_lower": lower,
    }


def _spans(iterations: int) -> dict:
    """What a difference of each quantity can be: of iteration counts in 50..I (the
    rule's window to I), of G in [0, 1] (G / oracle has no upper bound)."""
    from uavmeta.runner.metrics import convergence_bounds

    lo, hi = convergence_bounds(iterations)
    return {"convergence_iteration": hi - lo, "iterations_to_95pct_oracle": hi - lo, "final_G": 1.0}


def compare_adaptations(a: dict, b: dict) -> dict:
    """Paired comparison of two adaptation studies of the same unseen tasks and seeds.

    `a`, `b`: `adaptation_summary` dicts whose curves are paired (the same T x S (task,
    seed) pairs, in the same order: studies of one meta-training run's tasks, whatever
    the initialisation). For each quantity of `COMPARED`, returns ``{"a_mean",
    "b_mean", "difference_mean", "difference_ci95": [lo, hi], "ratio_of_means",
    "ratio_ci95": [lo, hi], "a_lower": count}``, with the unseen task as the unit, as in
    `adaptation_summary` (`task_interval`): each task's mean over its seeds in a and in
    b, then the mean difference a - b of the T task means with its 95% t-interval, and
    the ratio of the means (what "a converges in 60% of b's iterations" states) with
    Fieller's 95% interval (`uavmeta.stats.ratio_of_means_ci95`); ``a_lower`` counts
    the curves where a's value is below b's. With one task, the seeds are the unit. A
    curve with a non-finite value of a quantity in either study (G / oracle on a task
    whose oracle G is 0) is left out of that quantity. Also ``"curves"``,
    ``"interval_unit"``, ``"a_init"``, ``"b_init"``. Raises ValueError when the studies
    are not paired.
    """
    shape = ("tasks", "seeds", "iterations")
    if any(a[k] != b[k] for k in shape):
        theirs = ", ".join(f"{k} {a[k]} against {b[k]}" for k in shape if a[k] != b[k])
        raise ValueError(f"the studies are not paired: {theirs}")
    out: dict = {
        "a_init": a["init"],
        "b_init": b["init"],
        "curves": a["tasks"] * a["seeds"],
        "interval_unit": "task" if a["tasks"] > 1 else "seed",
    }
    spans = _spans(a["iterations"])
    for name in COMPARED:
        x, y, lower = _paired_task_means(a, b, name)
        out[name] = _compared(x, y, spans.get(name), lower)
    return out


def compare_adaptation_groups(pairs) -> dict:
    """Paired comparison pooled over several pairs of adaptation studies.

    pairs: a list of ``(a, b)`` `adaptation_summary` dicts, each pair paired as
    `compare_adaptations` asks (typically one pair per meta-training run, that is per
    layout and its tasks). Every curve of one pair shares that pair's initialisations,
    so one meta-training run is a sample of one however many curves adapt from it: the
    unit here is the pair. Returns, for each quantity of `COMPARED`, the fields of
    `compare_adaptations` over the pairs' means (each the mean of its task means): the
    mean difference with its 95% t-interval over the P pairs, the ratio of the means
    with Fieller's interval over them, and ``a_lower`` over all curves. With a handful
    of pairs these intervals are wide, or none (NaN: the ratio's set is unbounded), which
    is what a handful of meta-training runs can say. One pair: its own comparison, task
    by task. Also ``"a_init"``, ``"b_init"``, ``"curves"`` (all of them), ``"pairs"``
    (how many), ``"interval"`` (how the intervals were made) and ``"per_pair"``:
    `compare_adaptations` of each pair alone. Raises ValueError when a pair is not
    paired, the pairs compare different initialisations (``meta`` against ``random`` in
    one, ``pre`` in another), or their studies have different numbers of iterations (a
    curve that never converges counts as its I).
    """
    from uavmeta.stats import finite_pairs

    if not pairs:
        raise ValueError("no pair of studies to compare")
    per_pair = []
    for i, (a, b) in enumerate(pairs):
        try:
            per_pair.append(compare_adaptations(a, b))
        except ValueError as err:
            raise ValueError(f"pair {i + 1}: {err}") from None
    inits = {(c["a_init"], c["b_init"]) for c in per_pair}
    if len(inits) > 1:
        theirs = ", ".join(f"{x} against {y}" for x, y in sorted(inits))
        raise ValueError(f"the pairs compare different initialisations: {theirs}")
    lengths = [int(a["iterations"]) for a, _ in pairs]
    if len(set(lengths)) > 1:  # a curve that never converges counts as I: one I for all
        i = next(i for i, n in enumerate(lengths) if n != lengths[0])
        raise ValueError(
            f"pair {i + 1}: {lengths[i]} iterations against {lengths[0]} in pair 1; pool "
            "studies of the same length"
        )
    out: dict = {
        "a_init": per_pair[0]["a_init"],
        "b_init": per_pair[0]["b_init"],
        "curves": sum(c["curves"] for c in per_pair),
        "pairs": len(pairs),
    }
    if len(pairs) == 1:
        out["interval"] = f"one pair: over its {per_pair[0]['interval_unit']}s"
        out["interval_unit"] = per_pair[0]["interval_unit"]
        out.update({name: per_pair[0][name] for name in COMPARED})
    else:
        out["interval"] = "over the pairs' means (t; Fieller for ratios)"
        out["interval_unit"] = "pair"
        spans = _spans(lengths[0])
        for name in COMPARED:
            x, y, lower = [], [], 0
            for c in per_pair:
                x.append(c[name]["a_mean"])
                y.append(c[name]["b_mean"])
                lower += c[name]["a_lower"]
            out[name] = _compared(*finite_pairs(x, y), spans.get(name), lower)
    out["per_pair"] = per_pair
    return out


def _instance_digest(inst, time_limit: float, node_limit: int | None = None) -> str:
    from uavmeta.scenario.instance import instance_to_dict

    doc = json.dumps(instance_to_dict(inst), sort_keys=True)
    limits = f"time_limit={time_limit!r}"
    if node_limit is not None:  # without one, the key of the caches written before it
        limits += f"|node_limit={node_limit!r}"
    return hashlib.sha256(f"{doc}|{limits}".encode()).hexdigest()[:32]


def oracle_lines(
    instances, time_limit: float, cache_dir=None, progress=None, node_limit: int | None = None
) -> list[dict]:
    """The oracle of every instance (`uavmeta.oracle.oracle_utility`), cached.

    instances: `Instance` list; time_limit: seconds per instance; node_limit: nodes per
    search (None: time alone; with one that binds first, the lines do not depend on the
    machine's load); cache_dir: a folder of ``<digest>.json`` files keyed by the instance and
    both limits (None: no cache); progress(i, n) after each. Returns one dict per
    instance: utility, upper_bound, proven, method, seconds, time_limit, node_limit,
    stopped_by, cached.
    """
    out = []
    for i, inst in enumerate(instances):
        if cache_dir is None:
            out.append(_oracle_line(inst, time_limit, node_limit, None))
        else:
            digest = _instance_digest(inst, time_limit, node_limit)
            # studies that share the cache and run at once compute each entry once:
            # the second waits for the first's search, then reads its result
            with exclusive_lock(Path(cache_dir) / f".{digest}.lock"):
                out.append(
                    _oracle_line(inst, time_limit, node_limit, Path(cache_dir) / f"{digest}.json")
                )
        if progress is not None:
            progress(i + 1, len(instances))
    return out


def _oracle_line(inst, time_limit: float, node_limit: int | None, path: Path | None) -> dict:
    """One line of `oracle_lines`: read from the cache file `path` where it holds one,
    else computed (and written there, unless `path` is None)."""
    from uavmeta.oracle import oracle_utility

    if path is not None and path.is_file():
        try:
            return {**json.loads(path.read_text()), "cached": True}
        except (OSError, ValueError):
            pass  # a damaged cache entry is recomputed
    res = oracle_utility(inst, time_limit=time_limit, node_limit=node_limit)
    doc = {
        "utility": float(res.utility),
        "upper_bound": float(res.upper_bound),
        "proven": bool(res.proven),
        "method": res.method,
        "seconds": float(res.seconds),
        "time_limit": float(time_limit),
        "node_limit": node_limit,
        "stopped_by": res.stopped_by,
    }
    if path is not None:
        write_json_atomic(doc, path)
    return {**doc, "cached": False}
