"""Confidence intervals over seeds and episodes, used by every layer that reports."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

# scipy.special's Student-t inverse gives scipy.stats.t.ppf's numbers; importing it costs
# a quarter of scipy.stats' second at every command's start.
from scipy.special import stdtrit

if TYPE_CHECKING:
    from collections.abc import Callable

__all__ = [
    "G_BOUNDS",
    "RATIO_BOUNDS",
    "curve_band95",
    "estimate_text",
    "finite_pairs",
    "group_means",
    "interval_text",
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


def group_means(values, groups) -> np.ndarray:
    """Mean of the finite `values` [R] within each group of `groups` [R] (labels) ->
    [G], groups in sorted order; NaN for a group without a finite value. The unit of an
    interval over clustered rows: a task's seeds, a task's drone counts."""
    v = np.asarray(values, dtype=float).ravel()
    keys, inv = np.unique(np.asarray(groups).ravel(), return_inverse=True)
    ok = np.isfinite(v)
    sums = np.bincount(inv[ok], weights=v[ok], minlength=keys.size)
    counts = np.bincount(inv[ok], minlength=keys.size)
    out = np.full(keys.size, math.nan)
    np.divide(sums, counts, out=out, where=counts > 0)
    return out


def finite_pairs(a, b) -> tuple[np.ndarray, np.ndarray]:
    """``(x, y)``: the paired samples a, b [n] (any shape, flattened) as float arrays,
    without the pairs where either value is non-finite. Raises ValueError when a and b
    do not pair up (different sizes)."""
    x, y = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    if x.shape != y.shape:
        raise ValueError(f"a and b must pair up, got {x.size} and {y.size} values")
    keep = np.isfinite(x) & np.isfinite(y)
    return x[keep], y[keep]


def ratio_of_means_ci95(a, b) -> tuple[float, float, float]:
    """``(ratio, lo, hi)``: ``mean(a) / mean(b)`` of paired samples a, b [n] and Fieller's
    95% interval of the ratio of their true means.

    What "a takes 60% of b's iterations" states. Unlike the mean of the per-pair ratios
    ``a_i / b_i``, one pair with a small ``b_i`` cannot dominate it. The interval is the
    set of ratios r whose paired differences ``a_i - r b_i`` have a mean that the 95%
    Student-t interval does not reject as 0: ``(mean(a) - r mean(b))^2 <= t^2 / n *
    (s_aa - 2 r s_ab + r^2 s_bb)`` with the sample (co)variances and t the 0.975 quantile
    with n - 1 degrees of freedom (E. C. Fieller, J. R. Stat. Soc. B 16, 1954). With few
    pairs it says less than a bootstrap and keeps closer to its 95%: on skewed iteration
    counts (`benchmarks/interval_coverage.py`, results/interval_coverage.txt) it held the
    true ratio in 94%, 94%, 92% and 92% of the draws that gave an interval at n = 3, 5,
    10 and 20 (none in 74% and 20% of the draws at n = 3 and 5), the BCa bootstrap,
    which always gives one, in 68%, 77%, 85% and 88%.

    Pairs with a non-finite value are dropped. No pair, or ``mean(b) = 0``: all NaN. A
    single pair, or pairs with ``a_i = ratio * b_i`` for every i (no spread of the
    ratio): ``lo = hi = ratio``. Where ``mean(b)`` itself is not told apart from 0 at
    95% (two or three pairs that vary a lot, typically) the set of such r is unbounded:
    the interval is then NaN, "no interval", as few pairs say. For samples that cannot be
    negative (iteration counts, G) the interval is clipped at 0 from below, as the ratio
    cannot be less. Plain Python floats.
    """
    x, y = finite_pairs(a, b)
    n = x.size
    if n == 0 or not np.any(y):
        return math.nan, math.nan, math.nan
    scale = float(max(np.abs(x).max(), np.abs(y).max()))  # r is scale-free; squares and
    x, y = x / scale, y / scale  # sums of 1e200 are not
    mx, my = float(x.mean()), float(y.mean())
    if my == 0:
        return math.nan, math.nan, math.nan
    ratio = mx / my
    if n < 2 or np.allclose(x, ratio * y, rtol=1e-12, atol=0.0):
        return ratio, ratio, ratio
    cov = np.cov(x, y, ddof=1)
    t2 = t_quantile_975(n - 1) ** 2 / n
    # (mx - r my)^2 - t2 (s_aa - 2 r s_ab + r^2 s_bb) <= 0, a quadratic in r
    qa = my * my - t2 * cov[1, 1]
    qb = -2.0 * (mx * my - t2 * cov[0, 1])
    qc = mx * mx - t2 * cov[0, 0]
    if qa <= 0.0:  # unbounded: the whole line, or all of it but an interval
        return ratio, math.nan, math.nan
    root = math.sqrt(max(qb * qb - 4.0 * qa * qc, 0.0))  # >= 0: the ratio itself is in it
    lo, hi = float((-qb - root) / (2.0 * qa)), float((-qb + root) / (2.0 * qa))
    if (x >= 0).all() and (y >= 0).all():  # a ratio of quantities that cannot be negative
        lo = max(lo, 0.0)
    return ratio, min(lo, ratio), max(hi, ratio)


def _as_float(x) -> float:
    return math.nan if x is None else float(x)  # JSON writes NaN as null


def interval_text(ci95, fmt: str | Callable[[float], str] = "{:.3f}") -> str:
    """An interval ``(lo, hi)`` as ``[lo, hi]``, each bound written by `fmt` (a format
    string such as ``"{:.2f}"`` or a function of one float); ``(no interval)`` where a
    bound is NaN, infinite or None (a JSON null): Fieller's set of a ratio over a few
    units can be unbounded, and one unit's ``[m, m]`` would read as certain."""
    lo, hi = (_as_float(v) for v in ci95)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "(no interval)"
    write = fmt if callable(fmt) else fmt.format
    return f"[{write(lo)}, {write(hi)}]"


def estimate_text(value, ci95, fmt: str | Callable[[float], str] = "{:.3f}") -> str:
    """``value [lo, hi]`` or ``value (no interval)`` (`interval_text`), the value written by
    `fmt` too; ``n/a`` for a NaN or None value (a quantity that was not measured)."""
    value = _as_float(value)
    if not math.isfinite(value):
        return "n/a"
    write = fmt if callable(fmt) else fmt.format
    return f"{write(value)} {interval_text(ci95, fmt)}"
