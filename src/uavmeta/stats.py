"""Confidence intervals over seeds and episodes, used by every layer that reports."""

from __future__ import annotations

import math
import warnings

import numpy as np

# scipy.special's Student-t inverse gives scipy.stats.t.ppf's numbers; importing it costs
# a quarter of scipy.stats' second at every command's start.
from scipy.special import stdtrit

__all__ = [
    "G_BOUNDS",
    "RATIO_BOUNDS",
    "cluster_bootstrap_ci95",
    "curve_band95",
    "finite_pairs",
    "mean_ci95",
    "ratio_of_means_ci95",
    "t_quantile_975",
]

G_BOUNDS = (0.0, 1.0)
"""The range of the team utility G (a share of users served): its intervals are clipped
to it."""
RATIO_BOUNDS = (0.0, math.inf)
"""The range of a ratio of non-negative quantities (G / oracle G: a G can exceed a
best-found oracle's, so it has no upper bound)."""


def t_quantile_975(df: int) -> float:
    """The 0.975 quantile of Student's t with `df` degrees of freedom (NaN if df < 1)."""
    return float(stdtrit(df, 0.975)) if df >= 1 else math.nan


def _half_width95(x: np.ndarray):
    """``t_{0.975, R-1} * sd / sqrt(R)`` over the first axis of x [R, ...] (R >= 2): the
    half-width of the 95% Student-t interval of the mean, one formula for `mean_ci95`
    and `curve_band95`."""
    r = x.shape[0]
    return t_quantile_975(r - 1) * np.std(x, axis=0, ddof=1) / math.sqrt(r)


def mean_ci95(values, bounds: tuple[float, float] | None = None) -> tuple[float, float, float]:
    """``(mean, lo, hi)``: the mean of a sample [S] and its 95% Student-t interval.

    The interval is ``mean -+ t_{0.975, S-1} * sd / sqrt(S)``. With `bounds` ``(a, b)``
    it is then clipped to ``[a, b]``: for a quantity whose true mean cannot leave a range,
    such as G in [0, 1] (`G_BOUNDS`), the clipped t-interval contains the true mean
    exactly when the unclipped one does (same coverage) and claims no impossible values.
    With few values it stays wide: 2 seeds give ``mean -+ 12.7 * sd / sqrt(2)``.

    One value (one seed): the interval collapses to ``[mean, mean]``, no spread being
    measurable; callers that print it say how many values it rests on. No value: all
    three are NaN. A NaN among the values makes all three NaN. Plain Python floats.
    """
    x = np.asarray(values, dtype=float).ravel()
    if x.size == 0:
        return math.nan, math.nan, math.nan
    m = float(np.mean(x))
    if x.size < 2:
        lo = hi = m
    else:
        half = float(_half_width95(x))
        lo, hi = m - half, m + half
    if bounds is not None:
        a, b = (float(v) for v in bounds)
        if not a <= b:
            raise ValueError(f"bounds: expected (lo, hi) with lo <= hi, got {bounds!r}")
        if not math.isnan(m):
            lo, hi = min(max(lo, a), b), max(min(hi, b), a)
    return m, lo, hi


def curve_band95(curves, bounds: tuple[float, float] | None = None):
    """``(mean, lo, hi)``, each [X]: at every point of curves [R, X] (R runs), the mean
    over the runs and its 95% Student-t interval, as `mean_ci95` makes it point by point
    (clipped to `bounds` when given). One run: ``lo`` and ``hi`` are None (no spread is
    measurable, so a plot draws no band)."""
    c = np.asarray(curves, dtype=float)
    mean = c.mean(0)
    if c.shape[0] < 2:
        return mean, None, None
    half = _half_width95(c)
    lo, hi = mean - half, mean + half
    if bounds is not None:
        lo, hi = np.clip(lo, *bounds), np.clip(hi, *bounds)
    return mean, lo, hi


def finite_pairs(a, b) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)``: the paired samples a, b [n] (any shape, flattened) as float arrays,
    without the pairs where either value is non-finite. Raises ValueError when a and b
    do not pair up (different sizes)."""
    x, y = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    if x.shape != y.shape:
        raise ValueError(f"a and b must pair up, got {x.size} and {y.size} values")
    keep = np.isfinite(x) & np.isfinite(y)
    return x[keep], y[keep]


def ratio_of_means_ci95(a, b, resamples: int = 10_000) -> tuple[float, float, float]:
    """``(ratio, lo, hi)``: ``mean(a) / mean(b)`` of paired samples a, b [n] and its 95%
    paired bootstrap interval (`scipy.stats.bootstrap`, BCa, `resamples` resamples of
    the pairs, fixed seed 0, so the same numbers give the same interval).

    What "a takes 60% of b's iterations" states. Unlike the mean of the per-pair ratios
    ``a_i / b_i``, one pair with a small ``b_i`` cannot dominate it. Pairs with a
    non-finite value are dropped. No pair, or ``mean(b) = 0``: NaN. Identical pairs or a
    single pair, or more generally pairs with ``a_i = ratio * b_i`` for every i: every
    resample gives the same ratio, so ``lo = hi = ratio``. Plain Python floats.
    """
    from scipy.stats import DegenerateDataWarning, bootstrap

    x, y = finite_pairs(a, b)
    if x.size == 0 or y.mean() == 0:
        return math.nan, math.nan, math.nan
    ratio = float(x.mean() / y.mean())
    # Only proportional pairs give every resample the same ratio (pairs that differ by
    # a constant do not: their ratio moves with the mean of b).
    if x.size < 2 or np.allclose(x, ratio * y, rtol=1e-12, atol=0.0):
        return ratio, ratio, ratio
    # A resample of only b = 0 pairs has no ratio (NaN), and BCa then cannot make an
    # interval: it is NaN, said as "no interval", not as warnings on the user's terminal.
    with np.errstate(divide="ignore", invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateDataWarning)
        boot = bootstrap(
            (x, y),
            lambda u, v, axis=-1: np.mean(u, axis=axis) / np.mean(v, axis=axis),
            paired=True,
            vectorized=True,
            n_resamples=resamples,
            method="BCa",
            rng=np.random.default_rng(0),
        )
    lo, hi = (float(v) for v in boot.confidence_interval)
    return ratio, lo, hi


def cluster_bootstrap_ci95(
    stat, groups, resamples: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """``(lo, hi)``: the 95% percentile interval of ``stat(x, y)`` over a two-stage
    bootstrap of paired samples that come in groups.

    groups: a list of G pairs ``(x_g, y_g)``, each of paired arrays [n_g] (non-finite
    pairs dropped). Each of `resamples` resamples draws G groups with replacement, then
    within every drawn group n_g of its pairs with replacement, and evaluates
    ``stat(x, y)`` (two 1-D arrays -> float) on the pooled draw. For samples that share
    something within a group (the adaptations of one meta-training run: its
    initialisation is one draw, whatever the number of curves), this interval carries
    the spread between groups, which a bootstrap of the pooled pairs leaves out; with
    few groups it is wide, which is what few groups say. Resampling both stages
    slightly overstates the within-group part (conservative). Fixed `seed`: the same
    data give the same interval. A group left empty by the filter is dropped; no group
    left: NaN. Plain Python floats.
    """
    clean = []
    for i, (x, y) in enumerate(groups):
        try:
            x, y = finite_pairs(x, y)
        except ValueError as err:
            raise ValueError(f"group {i + 1}: {err}") from None
        if x.size:
            clean.append((x, y))
    if not clean:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    n_groups = len(clean)
    values = np.empty(resamples)
    for r in range(resamples):
        xs, ys = [], []
        for g in rng.integers(n_groups, size=n_groups):
            x, y = clean[g]
            idx = rng.integers(x.size, size=x.size)
            xs.append(x[idx])
            ys.append(y[idx])
        values[r] = stat(np.concatenate(xs), np.concatenate(ys))
    values = values[np.isfinite(values)]
    if values.size == 0:
        return math.nan, math.nan
    lo, hi = np.percentile(values, [2.5, 97.5])
    return float(lo), float(hi)
