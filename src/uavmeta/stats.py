"""Confidence intervals over seeds and episodes, used by every layer that reports."""

from __future__ import annotations

import math

import numpy as np

# scipy.special's Student-t inverse gives scipy.stats.t.ppf's numbers; importing it costs
# a quarter of scipy.stats' second at every command's start.
from scipy.special import stdtrit

__all__ = ["G_BOUNDS", "mean_ci95", "t_quantile_975"]

G_BOUNDS = (0.0, 1.0)
"""The range of the team utility G (a share of users served): its intervals are clipped
to it."""


def t_quantile_975(df: int) -> float:
    """The 0.975 quantile of Student's t with `df` degrees of freedom (NaN if df < 1)."""
    return float(stdtrit(df, 0.975)) if df >= 1 else math.nan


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
        half = t_quantile_975(x.size - 1) * float(np.std(x, ddof=1)) / math.sqrt(x.size)
        lo, hi = m - half, m + half
    if bounds is not None:
        a, b = (float(v) for v in bounds)
        if not a <= b:
            raise ValueError(f"bounds: expected (lo, hi) with lo <= hi, got {bounds!r}")
        if not math.isnan(m):
            lo, hi = min(max(lo, a), b), max(min(hi, b), a)
    return m, lo, hi
