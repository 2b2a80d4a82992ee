"""Intervals over seeds: the Student-t interval, clipped to the bounds of G, and Fieller's
interval of a ratio of paired means."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import ttest_1samp

from uavmeta.stats import (
    G_BOUNDS,
    curve_band95,
    estimate_text,
    finite_pairs,
    interval_text,
    mean_ci95,
    ratio_of_means_ci95,
    t_quantile_975,
)


def test_t_interval_matches_the_formula():
    x = [0.2, 0.5, 0.9, 0.4]
    m, lo, hi = mean_ci95(x)
    half = t_quantile_975(3) * np.std(x, ddof=1) / 2.0
    assert m == pytest.approx(0.5) and (lo, hi) == pytest.approx((0.5 - half, 0.5 + half))


def test_two_seeds_interval_of_g_stays_in_zero_one():
    # Two seeds of G once gave the interval [-0.09, 1.38] unclipped.
    values = [0.2, 1.0]
    m, lo, hi = mean_ci95(values)
    assert lo < 0 and hi > 1  # the raw t-interval (t = 12.7) leaves [0, 1]
    mc, loc, hic = mean_ci95(values, bounds=G_BOUNDS)
    assert mc == m and (loc, hic) == (0.0, 1.0)


def test_clipping_changes_only_the_ends_that_cross_a_bound():
    x = [0.97, 0.99, 1.0]
    m, lo, hi = mean_ci95(x)
    _, loc, hic = mean_ci95(x, bounds=(0.0, 1.0))
    assert hi > 1.0 and hic == 1.0 and loc == lo  # the lower end is inside: kept
    narrow = [0.4, 0.5, 0.6]
    assert mean_ci95(narrow, bounds=(0, 1)) == mean_ci95(narrow)


def test_clipped_interval_has_the_coverage_of_the_t_interval():
    # Clipping to bounds that contain the true mean never drops it from the interval.
    rng = np.random.default_rng(0)
    hits = hits_clipped = 0
    for _ in range(400):
        x = rng.beta(0.5, 0.5, size=3)  # true mean 0.5, much mass near 0 and 1
        _, lo, hi = mean_ci95(x)
        _, loc, hic = mean_ci95(x, bounds=G_BOUNDS)
        hits += lo <= 0.5 <= hi
        hits_clipped += loc <= 0.5 <= hic
        assert 0.0 <= loc <= hic <= 1.0
    assert hits == hits_clipped


def test_one_value_gives_a_point_interval_and_none_gives_nan():
    assert mean_ci95([0.3]) == (0.3, 0.3, 0.3)
    assert mean_ci95([0.3], bounds=G_BOUNDS) == (0.3, 0.3, 0.3)
    assert all(math.isnan(v) for v in mean_ci95([]))
    assert all(math.isnan(v) for v in mean_ci95([0.1, math.nan], bounds=G_BOUNDS))


def test_reversed_bounds_are_refused():
    with pytest.raises(ValueError, match="bounds"):
        mean_ci95([0.1, 0.2], bounds=(1.0, 0.0))


def test_curve_band_is_the_t_interval_at_every_point_clipped_to_its_bounds():
    curves = np.array([[0.0, 0.5, 0.95], [0.1, 0.6, 1.0], [0.0, 0.4, 0.99]])  # [R=3, X=3]
    mean, lo, hi = curve_band95(curves, G_BOUNDS)
    for x in range(3):
        m, a, b = mean_ci95(curves[:, x], G_BOUNDS)
        assert (mean[x], lo[x], hi[x]) == pytest.approx((m, a, b))
    assert lo[0] == 0.0 and hi[2] == 1.0  # the unclipped band leaves [0, 1] there
    assert curve_band95(curves)[1][0] < 0.0
    one_mean, one_lo, one_hi = curve_band95(curves[:1])
    assert one_lo is None and one_hi is None and list(one_mean) == list(curves[0])


def test_ratio_of_means_is_paired_and_not_led_by_one_small_denominator():
    # Unit 0 of b converged at once: the per-unit ratios' mean (2.48) is led by it.
    a, b = [10.0, 400.0, 300.0, 500.0, 450.0, 350.0], [1.0, 420.0, 320.0, 480.0, 430.0, 380.0]
    ratio, lo, hi = ratio_of_means_ci95(a, b)
    assert ratio == pytest.approx(2010.0 / 2031.0)
    assert np.mean(np.divide(a, b)) > 2.4
    assert lo < ratio < hi
    # No spread of the ratio: identical or proportional pairs give a point. Pairs
    # shifted by a constant do not: their ratio moves with the mean of b.
    assert ratio_of_means_ci95([2.0, 4.0], [2.0, 4.0]) == (1.0, 1.0, 1.0)
    assert ratio_of_means_ci95([3.0, 6.0, 9.0], [1.0, 2.0, 3.0]) == (3.0, 3.0, 3.0)
    base = [300.0, 500.0, 700.0, 900.0, 1100.0]
    shifted, sh_lo, sh_hi = ratio_of_means_ci95([v + 100.0 for v in base], base)
    assert shifted == pytest.approx(1.0 + 100.0 / 700.0)
    assert sh_lo < shifted < sh_hi
    assert math.isnan(ratio_of_means_ci95([1.0], [0.0])[0])
    assert ratio_of_means_ci95([1.0, math.nan], [2.0, 5.0])[0] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="pair"):
        ratio_of_means_ci95([1.0, 2.0], [1.0])


def test_fieller_interval_is_the_set_of_ratios_a_paired_t_test_keeps():
    # r is in the interval exactly when the t-test of the differences a_i - r b_i does
    # not reject a mean of 0 at 5%: scanned over a grid, against scipy's t-test.
    rng = np.random.default_rng(4)
    b = rng.gamma(2.0, 275.0, 12)
    a = 0.5 * b * rng.lognormal(0.0, 0.6, 12)
    ratio, lo, hi = ratio_of_means_ci95(a, b)
    assert ratio == pytest.approx(a.mean() / b.mean()) and 0.0 < lo < ratio < hi
    grid = np.linspace(lo - 0.5, hi + 0.5, 2001)
    kept = np.array([ttest_1samp(a - r * b, 0.0).pvalue >= 0.05 for r in grid])
    assert grid[kept].min() == pytest.approx(lo, abs=0.001)
    assert grid[kept].max() == pytest.approx(hi, abs=0.001)
    assert kept[(grid > lo + 0.001) & (grid < hi - 0.001)].all()
    # Iteration counts and G cannot be negative, nor can their ratio: where the test
    # keeps ratios below 0 the interval stops at 0 (a speed-up above 100% otherwise).
    rng = np.random.default_rng(4)
    b = rng.gamma(2.0, 275.0, 8)
    a = 0.5 * b * rng.lognormal(0.0, 0.6, 8)
    _, lo, hi = ratio_of_means_ci95(a, b)
    assert lo == 0.0 and ttest_1samp(a + 0.01 * b, 0.0).pvalue >= 0.05  # r = -0.01 kept
    _, lo, _ = ratio_of_means_ci95(a - 400.0, b)  # values that can be negative: not clipped
    assert lo < 0.0


def test_ratio_of_means_interval_is_paired_and_none_where_few_pairs_say_nothing():
    # a follows b closely over widely varying units (paired runs on the same tasks):
    # the ratio is near 1.1 whatever the unit. The same values paired otherwise (b
    # reversed) have the same ratio of means and a much wider interval.
    b = np.array([300.0, 450.0, 600.0, 700.0, 900.0, 1200.0])
    a = 1.1 * b + np.array([3.0, -4.0, 2.0, -1.0, 5.0, -3.0])
    ratio, lo, hi = ratio_of_means_ci95(a, b)
    assert lo < ratio < hi and hi - lo < 0.02
    mixed, m_lo, m_hi = ratio_of_means_ci95(a, b[::-1])
    assert mixed == pytest.approx(ratio) and m_hi - m_lo > 0.5
    # Two pairs that vary a lot do not tell mean(b) from 0 at 95%: every ratio passes
    # the test, so there is no interval (the BCa bootstrap said [0.33, 0.80] for these).
    ratio, lo, hi = ratio_of_means_ci95([100.0, 200.0], [300.0, 250.0])
    assert ratio == pytest.approx(300.0 / 550.0) and math.isnan(lo) and math.isnan(hi)


def test_finite_pairs_drops_a_pair_when_either_value_is_not_finite():
    x, y = finite_pairs([[1, math.nan], [3, 4]], [5.0, 6.0, -math.inf, 8.0])
    assert x.tolist() == [1.0, 4.0] and y.tolist() == [5.0, 8.0]
    assert x.dtype == y.dtype == np.float64
    with pytest.raises(ValueError, match="got 2 and 1 values"):
        finite_pairs([1, 2], [3])


def test_interval_text_writes_bounds_or_says_there_is_none():
    assert interval_text((0.25, 0.5)) == "[0.250, 0.500]"
    assert interval_text([1.0, 2.0], "{:+.1f}") == "[+1.0, +2.0]"
    assert interval_text((0.1, 0.2), lambda x: f"{100 * x:.0f}%") == "[10%, 20%]"
    for unbounded in [(math.nan, 1.0), (0.0, math.inf), (None, None)]:  # None: JSON's NaN
        assert interval_text(unbounded) == "(no interval)"


def test_estimate_text_puts_the_value_before_its_interval_and_na_for_no_value():
    assert estimate_text(0.77, (0.17, 1.13), "{:.2f}") == "0.77 [0.17, 1.13]"
    assert estimate_text(2.37, (math.nan, math.nan), "{:.2f}") == "2.37 (no interval)"
    assert estimate_text(None, (0.0, 1.0)) == "n/a"
    assert estimate_text(math.nan, (0.0, 1.0)) == "n/a"
