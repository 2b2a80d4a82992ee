"""Summaries of learning curves: tidy tables, 95% intervals over seeds, convergence."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

__all__ = [
    "convergence_iteration",
    "mean_ci95",
    "metrics_table",
    "moving_average",
    "t_quantile_975",
]

_T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228]


def t_quantile_975(df: int) -> float:
    """The 0.975 quantile of Student's t with `df` degrees of freedom (table for df <= 10,
    Cornish-Fisher expansion above; error < 1e-3)."""
    if df < 1:
        return math.nan
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959964
    return (z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3))


def mean_ci95(values) -> tuple[float, float, float]:
    """(mean, lo, hi): mean of `values` [S] and its 95% t-interval (lo = hi = mean if S = 1)."""
    x = np.asarray(values, dtype=float).ravel()
    m = float(np.mean(x))
    if x.size < 2:
        return m, m, m
    half = t_quantile_975(x.size - 1) * float(np.std(x, ddof=1)) / math.sqrt(x.size)
    return m, m - half, m + half


def moving_average(curve, window: int = 50) -> np.ndarray:
    """Trailing moving average [I - window + 1] of a curve [I] (entry i ends at i+window-1)."""
    x = np.asarray(curve, dtype=float)
    window = max(1, min(window, x.size))
    c = np.cumsum(np.insert(x, 0, 0.0))
    return (c[window:] - c[:-window]) / window


def convergence_iteration(curve, window: int = 50, tol: float = 0.02,
                          plateau_frac: float = 0.1) -> int | None:
    """Convergence iteration of a learning curve `curve` [I] of G (SPEC section 5).

    The plateau is the mean of the last ``plateau_frac`` of the iterations; the result is
    the first iteration (1-based) after which the moving average (window 50) stays within
    ``tol`` (relative) of the plateau. It is None -- not converged -- when that iteration
    falls inside the plateau window itself, i.e. the curve only settles because the
    window it is compared with is its own tail.
    """
    x = np.asarray(curve, dtype=float)
    n = x.size
    tail = max(1, int(round(plateau_frac * n)))
    plateau = float(np.mean(x[-tail:]))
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


def metrics_table(metrics: dict, seeds) -> pd.DataFrame:
    """Tidy table of `uavmeta.algos.train` metrics (leaves [S, I] or [S, I, N]).

    One row per (seed, iteration) with columns seed, iteration (1-based), G, v0,
    critic_loss, actor_loss, entropy, and ``served_n`` / ``v0_n`` for each drone n.
    """
    m = {k: np.asarray(v) for k, v in metrics.items()}
    s, i = m["G"].shape
    cols = {
        "seed": np.repeat(np.asarray(list(seeds), dtype=np.int64), i),
        "iteration": np.tile(np.arange(1, i + 1, dtype=np.int64), s),
    }
    for name in ("G", "v0", "critic_loss", "actor_loss", "entropy"):
        cols[name] = m[name].reshape(-1).astype(np.float64)
    for name, prefix in (("served", "served"), ("v0_parts", "v0")):
        for n in range(m[name].shape[-1]):
            cols[f"{prefix}_{n}"] = m[name][:, :, n].reshape(-1).astype(np.float64)
    return pd.DataFrame(cols)
