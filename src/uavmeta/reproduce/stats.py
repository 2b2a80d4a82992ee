"""Summaries of the reproduction's measurements: intervals, paired ratios, trends.

Every quantity is a mean with a 95% Student-t interval (`uavmeta.stats.mean_ci95`) over
independent units (seeds, or unseen tasks), and comparisons are paired: the two
algorithms ran on the same worlds, so the interval is that of the per-unit differences.

Where one unit gives several rows (the drone-count sweep adapts on the same unseen tasks
for every N), the ``clustered_*`` functions reduce the rows to one value per unit first,
so n is the number of units, not of rows: rows of one task share its layout and
requests, and counting them as independent makes the interval too narrow.
"""

from __future__ import annotations

import math

import numpy as np

from uavmeta.stats import (
    G_BOUNDS,
    RATIO_BOUNDS,
    finite_pairs,
    group_means,
    mean_ci95,
    ratio_of_means_ci95,
)

__all__ = [
    "clustered_gain",
    "clustered_quadratic",
    "clustered_slope",
    "clustered_speedup",
    "convergence_interval",
    "interval",
    "paired_gain",
    "paired_speedup",
    "ratio_interval",
    "share_interval",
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


def convergence_interval(values, iterations: int) -> dict:
    """`interval` of convergence iterations of runs of `iterations` iterations, clipped
    from the earliest the rule can answer (its window, 50: a curve flat from the start)
    to `iterations` (a run that does not converge counts as that), so that few runs give
    no interval reaching below 50 (trial 35: ``90 [0, 100]``;
    `uavmeta.runner.metrics.convergence_bounds`)."""
    from uavmeta.runner.metrics import convergence_bounds

    return interval(values, bounds=convergence_bounds(iterations))


def paired_gain(a, b) -> dict:
    """Relative gain of `a` over `b` on the same units (a, b [n], e.g. final G per seed):
    ``mean(a) / mean(b) - 1``, what "+53% service over IAC" states, with Fieller's 95%
    interval of the ratio of means (`uavmeta.stats.ratio_of_means_ci95`) ->
    ``{"mean", "ci95", "n"}`` (n: the pairs with finite values; none is dropped for a
    small b_i). The same estimator as `paired_speedup`'s: the mean of the per-unit
    ratios ``a_i / b_i`` is led by the units where b_i is small (VD-RL over the greedy
    heuristic on ten worlds: 298% that way, 245% by the means)."""
    ratio, lo, hi = ratio_of_means_ci95(a, b)
    return {"mean": ratio - 1.0, "ci95": [lo - 1.0, hi - 1.0], "n": finite_pairs(a, b)[0].size}


def paired_speedup(a, b, converged=None) -> dict:
    """How much faster `a` converges than `b`: ``1 - mean(a) / mean(b)`` (a, b [n]:
    iterations to converge on the same units), what "x% fewer iterations" states, with
    Fieller's 95% interval of the ratio of means (`uavmeta.stats.ratio_of_means_ci95`;
    NaN, no interval, where a few units leave it unbounded) -> ``{"mean", "ci95",
    "n"}``.

    converged: optional ``(converged_a, converged_b)``, bool [n] each (whether each run
    converged); the result then also has ``"converged": [count_a, count_b]``. If neither
    learner converged on any unit, every iteration count is the horizon, so the 0% that
    the ratio gives is not a measurement: mean and interval are NaN instead.

    Not the mean of the per-unit ``1 - a_i / b_i``: the units where `b` converges at once
    dominate that mean (seen on 10 tasks: b converged at iteration 50, the earliest the
    rule allows, on 6 of them, where a took up to 1500; that mean was -607% [-1295%,
    +81%], the ratio of the means -29%)."""
    n = finite_pairs(a, b)[0].size
    counts = None
    if converged is not None:
        counts = [int(np.sum(np.asarray(c, dtype=bool))) for c in converged]
        if counts == [0, 0]:
            return {"mean": math.nan, "ci95": [math.nan, math.nan], "n": n, "converged": counts}
    ratio, lo, hi = ratio_of_means_ci95(a, b)
    out = {"mean": 1.0 - ratio, "ci95": [1.0 - hi, 1.0 - lo], "n": n}
    return out if counts is None else {**out, "converged": counts}


def _paired_group_means(a, b, groups) -> tuple[np.ndarray, np.ndarray]:
    """Each group's mean of `a` and of `b` [R] over the rows where both are finite, so
    that a group's two means cover the same pairs -> ([G], [G])."""
    x, y = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    both = np.isfinite(x) & np.isfinite(y)
    x, y = np.where(both, x, np.nan), np.where(both, y, np.nan)
    return group_means(x, groups), group_means(y, groups)


def clustered_gain(a, b, groups) -> dict:
    """`paired_gain` with the group as the unit: a, b, groups [R] (rows of paired
    values, e.g. one per (N, unseen task), and each row's task) -> each group's mean of
    a and of b over its pairs, then the gain of the means over the G groups with its
    interval (n = G). With as many rows in every group the gain is that of the pooled
    rows."""
    return paired_gain(*_paired_group_means(a, b, groups))


def clustered_speedup(a, b, groups, converged=None) -> dict:
    """`paired_speedup` with the group as the unit: a, b, groups [R] (iterations to
    converge per row, e.g. per (N, unseen task), and each row's task) -> each group's
    mean of a and of b over its pairs, then the ratio of the means over the G groups with
    Fieller's interval over them (n = G). With as many rows
    in every group the ratio is that of the pooled rows. converged: as in
    `paired_speedup`, per row."""
    return paired_speedup(*_paired_group_means(a, b, groups), converged)


def _group_coefficient(x, y, groups, degree: int) -> dict:
    """The leading coefficient of a least-squares polynomial of `degree` in x fitted to
    each group's finite rows (x, y, groups [R]; a group with fewer than degree + 1
    distinct x gives none) -> `interval` over the groups."""
    x, y, g = (np.asarray(v).ravel() for v in (x, y, groups))
    x, y = x.astype(float), y.astype(float)
    coefs = []
    for key in np.unique(g):
        m = (g == key) & np.isfinite(x) & np.isfinite(y)
        if np.unique(x[m]).size > degree:
            coefs.append(float(np.polyfit(x[m], y[m], degree)[0]))
    return interval(coefs)


def clustered_slope(x, y, groups) -> dict:
    """Slope of y on x with the group as the unit: x, y, groups [R] (e.g. N, a per-task
    value and the task) -> each group's least-squares slope, and the t-`interval` over
    the groups (n = G groups with at least 2 distinct x). The mean equals the pooled
    rows' least-squares slope when every group has the same x values."""
    return _group_coefficient(x, y, groups, 1)


def clustered_quadratic(x, y, groups) -> dict:
    """The quadratic term with the group as the unit: each group's coefficient c of
    ``y ~ a + b x + c x^2`` (groups with at least 3 distinct x), and the t-`interval`
    over the groups (n = G)."""
    return _group_coefficient(x, y, groups, 2)
