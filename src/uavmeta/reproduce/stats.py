"""Summaries of the reproduction's measurements: intervals, paired ratios, trends.

Every quantity is a mean with a 95% Student-t interval (`uavmeta.stats.mean_ci95`) over
independent units (seeds, or unseen tasks), and comparisons are paired: the two
algorithms ran on the same worlds, so the interval is that of the per-unit differences.
"""

from __future__ import annotations

import math

import numpy as np

from uavmeta.stats import (
    G_BOUNDS,
    RATIO_BOUNDS,
    finite_pairs,
    mean_ci95,
    ratio_of_means_ci95,
    t_quantile_975,
)

__all__ = [
    "count_interval",
    "interval",
    "paired_gain",
    "paired_speedup",
    "quadratic_term",
    "ratio_interval",
    "share_interval",
    "slope",
]


def interval(values, bounds: tuple[float, float] | None = None) -> dict:
    """``{"mean", "ci95": [lo, hi], "n"}`` of a sample [n] (NaN entries dropped); with
    `bounds` the interval is clipped to them (`uavmeta.stats.G_BOUNDS` for a share of
    users, whose mean cannot leave [0, 1]: `share_interval`)."""
    x = np.asarray(values, dtype=float).ravel()
    x = x[np.isfinite(x)]
    m, lo, hi = mean_ci95(x, bounds=bounds)
    return {"mean": m, "ci95": [lo, hi], "n": int(x.size)}


def share_interval(values) -> dict:
    """`interval` of a quantity in [0, 1] (G, a drone's served share, a share of
    iterations), clipped to `uavmeta.stats.G_BOUNDS`: few seeds give a t-interval wider
    than the range, and values outside it are impossible, not uncertain."""
    return interval(values, bounds=G_BOUNDS)


def ratio_interval(values) -> dict:
    """`interval` of a ratio of non-negative quantities (G / oracle G), clipped below at
    0: a G can exceed a best-found oracle's, so there is no upper bound."""
    return interval(values, bounds=RATIO_BOUNDS)


def count_interval(values, most: int) -> dict:
    """`interval` of a count in 0..`most` (a convergence iteration, with `most`
    iterations in all), clipped to that range."""
    return interval(values, bounds=(0.0, float(most)))


def paired_gain(a, b) -> dict:
    """Relative gain of `a` over `b`, per unit: ``a_i / b_i - 1`` [n] -> `interval`
    (units where b_i = 0 are dropped)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return interval(np.where(b != 0, a / b - 1.0, np.nan))


def paired_speedup(a, b) -> dict:
    """How much faster `a` converges than `b`: ``1 - mean(a) / mean(b)`` (a, b [n]:
    iterations to converge on the same units), what "x% fewer iterations" states, with
    the 95% paired bootstrap interval of the ratio of means
    (`uavmeta.stats.ratio_of_means_ci95`) -> ``{"mean", "ci95", "n"}``.

    Not the mean of the per-unit ``1 - a_i / b_i``: the units where `b` converges at once
    dominate that mean (seen on 10 tasks: b converged at iteration 50, the earliest the
    rule allows, on 6 of them, where a took up to 1500; that mean was -607% [-1295%,
    +81%], the ratio of the means -29%)."""
    ratio, lo, hi = ratio_of_means_ci95(a, b)
    n = finite_pairs(a, b)[0].size
    return {"mean": 1.0 - ratio, "ci95": [1.0 - hi, 1.0 - lo], "n": n}


def slope(x, y) -> dict:
    """Least-squares slope of y on x with its 95% t-interval (n - 2 degrees of freedom):
    ``{"mean", "ci95", "n"}``; NaN interval with fewer than 3 points or one x value."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = x.size
    if n < 3 or np.ptp(x) == 0:
        b = float(np.polyfit(x, y, 1)[0]) if n >= 2 and np.ptp(x) > 0 else math.nan
        return {"mean": b, "ci95": [math.nan, math.nan], "n": int(n)}
    xc = x - x.mean()
    b = float(np.sum(xc * (y - y.mean())) / np.sum(xc**2))
    resid = y - y.mean() - b * xc
    se = math.sqrt(float(np.sum(resid**2)) / (n - 2) / float(np.sum(xc**2)))
    half = t_quantile_975(n - 2) * se
    return {"mean": b, "ci95": [b - half, b + half], "n": int(n)}


def quadratic_term(x, y) -> dict:
    """Coefficient c of ``y ~ a + b x + c x^2`` (least squares) with its 95% t-interval
    (n - 3 degrees of freedom): c < 0 means y grows ever more slowly with x."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = x.size
    if n < 4 or np.unique(x).size < 3:
        return {"mean": math.nan, "ci95": [math.nan, math.nan], "n": int(n)}
    design = np.stack([np.ones_like(x), x, x**2], axis=1)
    beta, *_ = np.linalg.lstsq(design, y, rcond=None)
    resid = y - design @ beta
    s2 = float(np.sum(resid**2)) / (n - 3)
    cov = s2 * np.linalg.inv(design.T @ design)
    c, se = float(beta[2]), math.sqrt(max(0.0, float(cov[2, 2])))
    half = t_quantile_975(n - 3) * se
    return {"mean": c, "ci95": [c - half, c + half], "n": int(n)}
