"""Summaries of learning curves: tidy tables, 95% intervals over seeds, convergence."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from uavmeta.stats import mean_ci95, t_quantile_975

__all__ = [
    "CONVERGENCE_WINDOW",
    "convergence_bounds",
    "convergence_counted",
    "convergence_iteration",
    "mean_ci95",
    "metrics_table",
    "moving_average",
    "t_quantile_975",
    "tail_length",
    "tail_mean",
]


def moving_average(curve, window: int = 50) -> np.ndarray:
    """Trailing moving average [I - window + 1] of a curve [I] (entry i ends at i+window-1)."""
    x = np.asarray(curve, dtype=float)
    window = max(1, min(window, x.size))
    c = np.cumsum(np.insert(x, 0, 0.0))
    return (c[window:] - c[:-window]) / window


def tail_length(iterations: int, frac: float = 0.1) -> int:
    """How many of `iterations` iterations "the last `frac`" is: ``ceil(frac * I)``, at
    least 1 (docs/model.md section 5.12). 10% of 2000 is 200, of 55 is 6 and of 65 is 7.

    The 1e-9 keeps float rounding from adding one: ``0.1 * 30`` is 3.0000000000000004.
    """
    return max(1, math.ceil(frac * iterations - 1e-9))


def tail_mean(curve, frac: float = 0.1):
    """Mean of the last `frac` of the iterations (`tail_length`) along the last axis:
    curve [..., I] -> [...], in the curve's own dtype. With the default 10% this is a
    run's final G (docs/model.md section 5.12) and the plateau of
    `convergence_iteration`."""
    x = np.asarray(curve)
    return x[..., -tail_length(x.shape[-1], frac) :].mean(axis=-1)


CONVERGENCE_WINDOW = 50
"""The moving average's window of the convergence rule (docs/model.md section 5.12): the
earliest iteration at which a curve can have converged."""


def convergence_bounds(iterations: int) -> tuple[float, float]:
    """``(lo, hi)``: the values a convergence iteration of a run of `iterations` can
    take, a run that does not converge counting as `iterations`: from the rule's window
    (`CONVERGENCE_WINDOW`; all of them when the run is shorter) to `iterations`. What
    its intervals are clipped to."""
    return float(min(CONVERGENCE_WINDOW, iterations)), float(iterations)


def convergence_iteration(
    curve, window: int = CONVERGENCE_WINDOW, tol: float = 0.02, plateau_frac: float = 0.1
) -> int | None:
    """Convergence iteration of a learning curve `curve` [I] of G (docs/model.md section 5.12).

    The plateau is the mean of the last ``plateau_frac`` of the iterations
    (`tail_length`). The trailing moving average over `window` iterations "stays within
    ``tol`` of the plateau" from the first window after which every window has
    ``|average - plateau| <= tol * |plateau|`` (so a plateau of 0 needs averages of
    exactly 0); the result is the 1-based iteration at which that first window ends, so
    the earliest possible answer is `window` (50: a curve flat from the start). It is
    None -- not converged -- when that iteration falls inside the plateau window itself,
    i.e. the curve only settles because the window it is compared with is its own tail.
    A curve holding a NaN or inf has not converged either.
    """
    x = np.asarray(curve, dtype=float)
    if x.size == 0 or not np.all(np.isfinite(x)):
        return None  # a curve with NaN or inf never counts as converged
    n = x.size
    tail = tail_length(n, plateau_frac)
    plateau = float(tail_mean(x, plateau_frac))
    ma = moving_average(x, window)
    outside = np.abs(ma - plateau) > tol * abs(plateau)
    if not outside.any():
        first = 0
    else:
        last_bad = int(np.nonzero(outside)[0][-1])
        if last_bad == ma.size - 1:
            return None
        first = last_bad + 1
    iteration = first + window  # 1-based iteration at which that average ends
    return iteration if iteration <= n - tail else None


def convergence_counted(curves) -> tuple[np.ndarray, np.ndarray]:
    """Convergence iteration of every curve of ``curves [R, I]``, a curve that does not
    converge counted as I (docs/model.md section 5.12) -> (float [R], converged bool [R]).

    Averaging over the converged curves only would leave out exactly the slow ones.
    """
    c = np.asarray(curves, dtype=float)
    its = [convergence_iteration(row) for row in c]
    counted = np.array([c.shape[-1] if i is None else i for i in its], dtype=float)
    return counted, np.array([i is not None for i in its], dtype=bool)


def metrics_table(metrics: dict, seeds) -> pd.DataFrame:
    """Tidy table of `uavmeta.algos.train` metrics (leaves [S, I] or [S, I, N]).

    One row per (seed, iteration) with columns seed, iteration (1-based), G, v0,
    critic_loss, actor_loss, entropy, grad_norm, nonfinite (bit field, see
    `uavmeta.algos.train.NONFINITE_QUANTITIES`), and ``served_n`` / ``v0_n`` per drone n.
    """
    m = {k: np.asarray(v) for k, v in metrics.items()}
    s, i = m["G"].shape
    cols = {
        "seed": np.repeat(np.asarray(list(seeds), dtype=np.int64), i),
        "iteration": np.tile(np.arange(1, i + 1, dtype=np.int64), s),
    }
    for name in ("G", "v0", "critic_loss", "actor_loss", "entropy", "grad_norm"):
        if name in m:
            cols[name] = m[name].reshape(-1).astype(np.float64)
    if "nonfinite" in m:
        cols["nonfinite"] = m["nonfinite"].reshape(-1).astype(np.int64)
    for name, prefix in (("served", "served"), ("v0_parts", "v0")):
        for n in range(m[name].shape[-1]):
            cols[f"{prefix}_{n}"] = m[name][:, :, n].reshape(-1).astype(np.float64)
    return pd.DataFrame(cols)
