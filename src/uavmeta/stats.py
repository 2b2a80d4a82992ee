"""Confidence intervals over seeds and episodes, used by every layer that reports."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats as _scipy_stats

__all__ = ["mean_ci95", "t_quantile_975"]


def t_quantile_975(df: int) -> float:
    """The 0.975 quantile of Student's t with `df` degrees of freedom (NaN if df < 1)."""
    return float(_scipy_stats.t.ppf(0.975, df)) if df >= 1 else math.nan


def mean_ci95(values) -> tuple[float, float, float]:
    """``(mean, lo, hi)``: the mean of a sample [S] and its 95% Student-t interval.

    With one value the interval collapses to the mean. Plain Python floats.
    """
    x = np.asarray(values, dtype=float).ravel()
    m = float(np.mean(x))
    if x.size < 2:
        return m, m, m
    half = t_quantile_975(x.size - 1) * float(np.std(x, ddof=1)) / math.sqrt(x.size)
    return m, m - half, m + half
