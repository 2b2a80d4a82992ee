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
iterations) and final G / oracle G. `adaptation_summary` averages over the T x S curves
with 95% t-intervals.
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


def adaptation_summary(curves, oracle_g, init: str, fraction: float = 0.95) -> dict:
    """Summary of the study's learning curves.

    curves [T, S, I] G per task, seed and iteration; oracle_g [T] the oracle's G of each
    task. Returns a dict with, for each quantity, the mean and 95% t-interval over the
    T x S curves: convergence_iteration (non-converged count as I; ``converged`` is how
    many converged), iterations_to_95pct_oracle (never: I; ``reached_95pct_oracle``),
    final_G (mean of the last 10% of iterations), G_over_oracle, plus tasks, seeds,
    iterations and the per-curve values.

    A task whose oracle G is 0 (no plan serves a request) has no G / oracle and no 95%
    of it to reach: its curves are NaN there, and both quantities are over the other
    curves (``oracle_curves`` of them; ``oracle_zero_tasks`` lists the tasks), as
    `compare_adaptations` leaves out non-finite values.
    """
    from uavmeta.runner.metrics import convergence_counted, tail_mean
    from uavmeta.stats import G_BOUNDS, RATIO_BOUNDS, mean_ci95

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

    def stat(name, values, bounds, curves=None):
        # clipped to what the quantity can be: few curves give t-intervals past it
        values = np.asarray(values, dtype=float)
        m, lo, hi = mean_ci95(values if curves is None else values[curves], bounds)
        return {f"{name}_mean": m, f"{name}_ci95": [lo, hi]}

    counts = (0.0, float(n_i))
    return {
        "init": init,
        **stat("convergence_iteration", conv, counts),
        "converged": int(n_conv),
        **stat("iterations_to_95pct_oracle", reach, counts, has_oracle),
        "reached_95pct_oracle": int(n_reach),
        **stat("final_G", final, G_BOUNDS),
        **stat("G_over_oracle", ratio, RATIO_BOUNDS, has_oracle),
        "oracle_G_mean": float(np.mean(oracle_g)),
        "oracle_curves": int(has_oracle.sum()),
        "oracle_zero_tasks": [int(t) for t in np.nonzero(~served)[0]],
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


def compare_adaptations(a: dict, b: dict, resamples: int = 10_000) -> dict:
    """Paired comparison of two adaptation studies of the same unseen tasks and seeds.

    `a`, `b`: `adaptation_summary` dicts whose curves are paired (the same T x S (task,
    seed) pairs, in the same order: studies of one meta-training run's tasks, whatever
    the initialisation). For each quantity of `COMPARED`, returns ``{"a_mean",
    "b_mean", "difference_mean", "difference_ci95": [lo, hi], "ratio_of_means",
    "ratio_ci95": [lo, hi], "a_lower": count}``: the mean per-curve difference a - b
    with its 95% t-interval over the curves, the ratio of the two means (what "a
    converges in 60% of b's iterations" states) with a 95% paired bootstrap interval
    (`uavmeta.stats.ratio_of_means_ci95`, `resamples` resamples of the curves),
    and the number of curves where a's value is below b's. A curve with a non-finite
    value of a quantity in either study (G / oracle on a task whose oracle G is 0) is
    left out of that quantity, as `compare_adaptation_groups` leaves it out. Also
    ``"curves"``, ``"a_init"``, ``"b_init"``. Raises ValueError when the studies are not
    paired.
    """
    from uavmeta.stats import finite_pairs, mean_ci95, ratio_of_means_ci95

    shape = ("tasks", "seeds", "iterations")
    if any(a[k] != b[k] for k in shape):
        theirs = ", ".join(f"{k} {a[k]} against {b[k]}" for k in shape if a[k] != b[k])
        raise ValueError(f"the studies are not paired: {theirs}")
    out: dict = {"a_init": a["init"], "b_init": b["init"], "curves": a["tasks"] * a["seeds"]}
    n_i = float(a["iterations"])
    # what a difference can be: of iteration counts in 0..I, of G in [0, 1]
    spans = {"convergence_iteration": n_i, "iterations_to_95pct_oracle": n_i, "final_G": 1.0}
    for name in COMPARED:
        x, y = finite_pairs(a["per_curve"][name], b["per_curve"][name])
        span = spans.get(name)
        m, lo, hi = mean_ci95(x - y, None if span is None else (-span, span))
        ratio, r_lo, r_hi = ratio_of_means_ci95(x, y, resamples)
        out[name] = {
            "a_mean": _mean(x),
            "b_mean": _mean(y),
            "difference_mean": m,
            "difference_ci95": [lo, hi],
            "ratio_of_means": ratio,
            "ratio_ci95": [r_lo, r_hi],
            "a_lower": int(np.sum(x < y)),
        }
    return out


def compare_adaptation_groups(pairs, resamples: int = 10_000) -> dict:
    """Paired comparison pooled over several pairs of adaptation studies.

    pairs: a list of ``(a, b)`` `adaptation_summary` dicts, each pair paired as
    `compare_adaptations` asks (typically one pair per meta-training run, that is per
    layout and its tasks). Every curve of one pair shares that pair's initialisations,
    so the curves are grouped, and one meta-training run is a sample of one however many
    curves adapt from it. Returns, for each quantity of `COMPARED`, the same fields as
    `compare_adaptations` over all curves pooled (``a_mean``, ``b_mean``,
    ``difference_mean``, ``ratio_of_means``, ``a_lower``), with both intervals from
    `uavmeta.stats.cluster_bootstrap_ci95` (pairs of studies, then curves within each):
    they carry the spread between meta-training runs. Also ``"a_init"``, ``"b_init"``,
    ``"curves"`` (all of them), ``"pairs"`` (how many), ``"interval"`` (how the
    intervals were made) and ``"per_pair"``: `compare_adaptations` of each pair alone.
    Raises ValueError when a pair is not paired, the pairs compare different
    initialisations (``meta`` against ``random`` in one, ``pre`` in another), or their
    studies have different numbers of iterations (a curve that never converges counts as
    its I).
    """
    from uavmeta.stats import cluster_bootstrap_ci95, finite_pairs

    if not pairs:
        raise ValueError("no pair of studies to compare")
    per_pair = []
    for i, (a, b) in enumerate(pairs):
        try:
            per_pair.append(compare_adaptations(a, b, resamples))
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
        "interval": "two-stage bootstrap: pairs of studies, then curves within each",
    }
    for name in COMPARED:
        groups = [
            (np.asarray(a["per_curve"][name], float), np.asarray(b["per_curve"][name], float))
            for a, b in pairs
        ]
        xk, yk = finite_pairs(
            np.concatenate([g[0] for g in groups]), np.concatenate([g[1] for g in groups])
        )
        ratio = float(xk.mean() / yk.mean()) if xk.size and yk.mean() != 0 else float("nan")
        d_lo, d_hi = cluster_bootstrap_ci95(lambda u, v: np.mean(u - v), groups, resamples)
        r_lo, r_hi = cluster_bootstrap_ci95(
            lambda u, v: np.mean(u) / np.mean(v) if np.mean(v) != 0 else np.nan,
            groups,
            resamples,
        )
        out[name] = {
            "a_mean": _mean(xk),
            "b_mean": _mean(yk),
            "difference_mean": _mean(xk - yk),
            "difference_ci95": [d_lo, d_hi],
            "ratio_of_means": ratio,
            "ratio_ci95": [r_lo, r_hi],
            "a_lower": int(np.sum(xk < yk)),
        }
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
