"""Intervals over seeds: the Student-t interval, clipped to the bounds of G; the paired
bootstrap interval of a ratio of means; the two-stage bootstrap of grouped pairs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import bootstrap

from uavmeta.stats import (
    G_BOUNDS,
    cluster_bootstrap_ci95,
    curve_band95,
    finite_pairs,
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
    # Unit 0 of b converged at once: the per-unit ratios' mean (5.5) is that unit alone.
    a, b = [10.0, 400.0, 300.0, 500.0], [1.0, 420.0, 320.0, 480.0]
    ratio, lo, hi = ratio_of_means_ci95(a, b, resamples=2000)
    assert ratio == pytest.approx(1210.0 / 1221.0)
    assert np.mean(np.divide(a, b)) > 3.0
    assert lo < ratio < hi
    # Paired: the same shift of every pair moves the ratio, not the pairing's spread.
    same, s_lo, s_hi = ratio_of_means_ci95([2.0, 4.0], [2.0, 4.0])
    assert (same, s_lo, s_hi) == (1.0, 1.0, 1.0)
    # Proportional pairs: every resample has the same ratio. Pairs shifted by a
    # constant are not: their ratio moves with the resample's mean of b.
    assert ratio_of_means_ci95([3.0, 6.0, 9.0], [1.0, 2.0, 3.0]) == (3.0, 3.0, 3.0)
    base = [100.0, 300.0, 500.0, 900.0, 1500.0]
    shifted, sh_lo, sh_hi = ratio_of_means_ci95([v + 100.0 for v in base], base)
    assert shifted == pytest.approx(1.0 + 100.0 / 660.0)
    assert sh_lo < shifted < sh_hi
    assert math.isnan(ratio_of_means_ci95([1.0], [0.0])[0])
    assert ratio_of_means_ci95([1.0, math.nan], [2.0, 5.0])[0] == pytest.approx(0.5)
    # The same numbers give the same interval (fixed resampling seed).
    assert ratio_of_means_ci95(a, b, resamples=2000) == (ratio, lo, hi)
    with pytest.raises(ValueError, match="pair"):
        ratio_of_means_ci95([1.0, 2.0], [1.0])


def test_ratio_of_means_interval_resamples_pairs_together():
    # a follows b closely over widely varying units (paired runs on the same tasks): a
    # paired bootstrap sees a ratio near 1.1 in every resample, an unpaired one (a and b
    # resampled apart) spans several tenths.
    b = np.array([100.0, 300.0, 500.0, 900.0, 1500.0, 2500.0])
    a = 1.1 * b + np.array([3.0, -4.0, 2.0, -1.0, 5.0, -3.0])
    ratio, lo, hi = ratio_of_means_ci95(a, b, resamples=2000)
    assert lo < ratio < hi and hi - lo < 0.02
    unpaired = bootstrap(
        (a, b), _ratio_vec, paired=False, vectorized=True, n_resamples=2000, method="BCa",
        rng=np.random.default_rng(0),
    ).confidence_interval  # fmt: skip
    assert unpaired.high - unpaired.low > 0.5


def _ratio(u, v):
    return np.mean(u) / np.mean(v)


def _ratio_vec(u, v, axis=-1):
    return np.mean(u, axis=axis) / np.mean(v, axis=axis)


def test_cluster_bootstrap_carries_the_spread_between_groups():
    # Two groups of 50 pairs: a is about 1 in one, 3 in the other, with little spread
    # inside each. Pooled pairs alone look like a precise ratio near 2; the groups say
    # that a second group could as well have been like either.
    rng = np.random.default_rng(1)
    groups = [(1.0 + 0.01 * rng.standard_normal(50), np.ones(50)),
              (3.0 + 0.01 * rng.standard_normal(50), np.ones(50))]  # fmt: skip
    x, y = np.concatenate([g[0] for g in groups]), np.concatenate([g[1] for g in groups])
    _, p_lo, p_hi = ratio_of_means_ci95(x, y, resamples=2000)
    lo, hi = cluster_bootstrap_ci95(_ratio, groups, resamples=2000)
    assert lo < 1.1 and hi > 2.9  # from all-first-group to all-second-group draws
    assert p_lo > 1.7 and p_hi < 2.3
    assert cluster_bootstrap_ci95(_ratio, groups, resamples=2000) == (lo, hi)  # fixed seed
    # One group: a plain bootstrap of its pairs, near the ratio's own interval.
    one_lo, one_hi = cluster_bootstrap_ci95(_ratio, groups[:1], resamples=2000)
    assert 0.99 < one_lo < 1.0 < one_hi < 1.01
    # Non-finite pairs are dropped; a group with none left is dropped.
    nan_group = (np.array([math.nan, math.nan]), np.array([1.0, 1.0]))
    assert cluster_bootstrap_ci95(_ratio, [groups[0], nan_group], resamples=500) == (
        cluster_bootstrap_ci95(_ratio, [groups[0]], resamples=500)
    )
    assert all(math.isnan(v) for v in cluster_bootstrap_ci95(_ratio, [nan_group]))
    # A 95% interval: of one group of 400 standard normals' mean, about 2 x 1.96 / 20
    # wide (a 90% one would be 16% narrower).
    draws = rng.standard_normal(400)
    m_lo, m_hi = cluster_bootstrap_ci95(lambda u, v: np.mean(u), [(draws, draws)], 4000)
    assert (m_hi - m_lo) / (2 * 1.96 * draws.std(ddof=1) / 20) == pytest.approx(1.0, abs=0.07)
    with pytest.raises(ValueError, match="pair"):
        cluster_bootstrap_ci95(_ratio, [(np.ones(2), np.ones(3))])
    with pytest.raises(ValueError, match="group 2: a and b must pair up, got 2 and 3"):
        cluster_bootstrap_ci95(_ratio, [groups[0], (np.ones(2), np.ones(3))])


def test_finite_pairs_drops_a_pair_when_either_value_is_not_finite():
    x, y = finite_pairs([[1, math.nan], [3, 4]], [5.0, 6.0, -math.inf, 8.0])
    assert x.tolist() == [1.0, 4.0] and y.tolist() == [5.0, 8.0]
    assert x.dtype == y.dtype == np.float64
    with pytest.raises(ValueError, match="got 2 and 1 values"):
        finite_pairs([1, 2], [3])
