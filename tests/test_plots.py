"""Learning-curve figures: short runs draw their curve too."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from uavmeta.runner.plots import curve_window, learning_curve_figure, plot_learning_curve


def _table(n_iterations: int, n_seeds: int) -> pd.DataFrame:
    rng = np.random.default_rng(n_iterations)
    rows = [
        {"seed": s, "iteration": i + 1, "G": float(rng.uniform(0.2, 0.8))}
        for s in range(n_seeds)
        for i in range(n_iterations)
    ]
    return pd.DataFrame(rows)


@pytest.mark.parametrize(("n", "w"), [(1, 1), (4, 1), (10, 2), (50, 10), (250, 50), (2000, 50)])
def test_window_shrinks_for_short_runs(n, w):
    assert curve_window(n) == w


@pytest.mark.parametrize("n_seeds", [1, 3])
def test_a_ten_iteration_curve_draws_lines(n_seeds):
    fig = learning_curve_figure(_table(10, n_seeds), title="t")
    ax = fig.axes[0]
    raw, smooth = ax.lines
    assert len(raw.get_xdata()) == 10 and np.isfinite(raw.get_ydata()).all()
    assert len(smooth.get_xdata()) == 9  # window 2: iterations 2..10
    assert list(smooth.get_xdata()) == list(range(2, 11))
    assert np.ptp(smooth.get_ydata()) > 0
    bands = ax.collections
    assert len(bands) == (1 if n_seeds > 1 else 0)
    if bands:  # the band lies in [0, 1]
        ys = np.concatenate([p.vertices[:, 1] for p in bands[0].get_paths()])
        assert ys.min() >= 0.0 and ys.max() <= 1.0


def test_plotting_leaves_the_users_backend_and_pyplot_alone(tmp_path):
    # A notebook's inline backend must survive a call to the library's plots, and
    # no figure may be left registered with pyplot (to leak, or to show twice).
    import matplotlib
    import matplotlib.pyplot as plt

    from uavmeta.meta.runs import curve_band_png, meta_curves_png

    before = matplotlib.get_backend()
    matplotlib.use("svg")
    figures = plt.get_fignums()
    try:
        learning_curve_figure(_table(30, 2))
        plot_learning_curve(_table(30, 2), tmp_path / "curve.png")
        rng = np.random.default_rng(0)
        meta = pd.DataFrame({c: rng.uniform(size=40) for c in ("meta_loss", "G_inner", "G_outer")})
        assert meta_curves_png(meta, "m")[:4] == b"\x89PNG"
        assert curve_band_png(rng.uniform(size=(3, 40)), "a", oracle=0.9)[:4] == b"\x89PNG"
        assert matplotlib.get_backend() == "svg"
        assert plt.get_fignums() == figures
    finally:
        matplotlib.use(before)


def test_short_curve_png_is_not_blank(tmp_path):
    from matplotlib.image import imread

    path = tmp_path / "curve.png"
    plot_learning_curve(_table(10, 2), path)
    img = imread(path)[..., :3]
    # The curve's colour (matplotlib's C0, blue) covers a visible share of the pixels.
    blue = (img[..., 2] > 0.6) & (img[..., 0] < 0.4)
    assert blue.mean() > 0.002


@pytest.mark.parametrize("n", [1, 2, 5, 24, 50])
def test_route_offsets_stay_near_the_clusters_for_any_number_of_drones(n):
    from uavmeta.runner.plots import ROUTE_FAN, ROUTE_GAP, route_offsets

    span = 15_000.0  # the paper's area: radius 7.5 km
    points = np.array([[-span / 2, 0.0], [span / 2, 100.0]])
    off = route_offsets(points, n)
    assert off.shape == (n,)
    assert abs(off.sum()) < 1e-6  # centred on the route
    # +-2% of 15 km: inside the 300 m service disc of the cluster a leg visits.
    assert np.abs(off).max() <= ROUTE_FAN / 2 * span + 1e-9 <= 300.0 + 1e-9
    if n > 1:
        gaps = np.diff(off)
        assert (gaps > 0).all() and gaps.max() <= ROUTE_GAP * span + 1e-9
