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


# ------------------------------------------------------------------ drones on the maps

FIRST = 30
"""Drones that must all be told apart without colour (the brief's "first ~30")."""


def _luma(color) -> float:
    """Grey level 0..1 of a colour in a greyscale print (ITU-R BT.601 luma)."""
    from matplotlib.colors import to_rgb

    r, g, b = to_rgb(color)
    return 0.299 * r + 0.587 * g + 0.114 * b


def test_any_two_of_the_first_drones_differ_in_more_than_colour():
    from uavmeta._plot import drone_cycler, drone_style

    assert len(drone_cycler()) >= FIRST
    shapes = [(str(drone_style(i)["linestyle"]), drone_style(i)["marker"]) for i in range(FIRST)]
    assert len(set(shapes)) == FIRST, "two drones differ only in colour"
    # The default N=5 (and the reproduce figures' 2 drones): a line style each.
    assert len({str(drone_style(i)["linestyle"]) for i in range(5)}) == 5


def test_drones_alike_in_grey_differ_in_line_style():
    from matplotlib.colors import same_color

    from uavmeta._plot import DEPOT_COLOR, DRONE_COLORS, drone_style

    assert len(set(DRONE_COLORS)) == len(DRONE_COLORS) >= 6
    for i in range(FIRST):
        for j in range(i + 1, FIRST):
            a, b = drone_style(i), drone_style(j)
            if same_color(a["color"], b["color"]):
                assert a["marker"] != b["marker"], (i, j)
            elif abs(_luma(a["color"]) - _luma(b["color"])) < 0.1:
                assert str(a["linestyle"]) != str(b["linestyle"]), (i, j)
    # The depot is in no drone's colour, and darker in grey than any of them.
    assert not any(same_color(DEPOT_COLOR, c) for c in DRONE_COLORS)
    assert min(_luma(c) for c in DRONE_COLORS) - _luma(DEPOT_COLOR) > 0.25
    # Not tab10 (whose red, green and blue print alike), nor a light yellow on white.
    assert all(_luma(c) < 0.75 for c in DRONE_COLORS)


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


def _map_figure(tmp_path, monkeypatch, n_drones: int):
    """The figure `plot_trajectories` draws of a synthetic episode: every drone flies
    O -> cluster 0 -> cluster 1 -> O (the case the offsets are for)."""
    from types import SimpleNamespace

    from uavmeta.runner import plots

    clusters = np.array([[6000.0, 1000.0], [-2000.0, -7000.0], [-7000.0, 3000.0]])
    users = np.concatenate([c + np.array([[150.0, 0.0], [0.0, -150.0]]) for c in clusters])
    action = np.full((n_drones, 4), 3)
    action[:, :2] = [0, 1]
    episode = SimpleNamespace(
        action=action,
        valid=action < 3,
        utility=np.float32(0.5),
        served_by=np.full((3, 2), -1),
    )
    layout = SimpleNamespace(clusters=clusters, user_xy=users)
    drawn = []
    monkeypatch.setattr(plots, "png_bytes", lambda fig: drawn.append(fig) or b"")
    plots.plot_trajectories(episode, layout, tmp_path / "map.png")
    return drawn[0], clusters, users


@pytest.mark.parametrize("n_drones", [5, 24])
def test_the_map_draws_every_drone_in_its_style_and_near_its_clusters(
    tmp_path, monkeypatch, n_drones
):
    from matplotlib.colors import same_color

    from uavmeta._plot import DEPOT_COLOR, drone_style
    from uavmeta.runner.plots import ROUTE_FAN

    fig, clusters, users = _map_figure(tmp_path, monkeypatch, n_drones)
    ax = fig.axes[0]
    handles, labels = ax.get_legend_handles_labels()
    drones = {lab: h for h, lab in zip(handles, labels, strict=True) if lab.startswith("DBS")}
    assert list(drones) == [f"DBS {n + 1}" for n in range(n_drones)]
    for n, h in enumerate(drones.values()):
        st = drone_style(n)
        assert same_color(h.get_color(), st["color"])
        assert h.get_marker() in (st["marker"], "None" if st["marker"] is None else None)
    # Every leg ends within the fan's half width of the point it flies to or from.
    span = float(np.ptp(np.concatenate([clusters, users]), axis=0).max())
    stops = np.concatenate([clusters, [[0.0, 0.0]]])
    legs = [line.get_xydata() for line in ax.lines if len(line.get_xdata()) == 3]
    assert len(legs) == 3 * n_drones
    for xy in legs:
        for end in (xy[0], xy[-1]):
            assert np.hypot(*(stops - end).T).min() <= ROUTE_FAN / 2 * span + 1e-6
    depot = [c for c in ax.collections if c.get_label() == "O"]
    assert len(depot) == 1 and same_color(depot[0].get_facecolor()[0], DEPOT_COLOR)


def test_the_reproduce_figures_draw_each_drone_in_its_map_style():
    from matplotlib.colors import same_color

    from uavmeta._plot import drone_style, new_figure
    from uavmeta.reproduce.figures import _drone_band

    _, ax = new_figure()
    x = np.arange(10.0)
    for n in range(2):
        _drone_band(ax, x, np.random.default_rng(n).uniform(size=(3, 10)), f"DBS {n + 1}", n)
    one, two = ax.lines
    assert one.get_linestyle() != two.get_linestyle()
    for n, line in enumerate((one, two)):
        assert same_color(line.get_color(), drone_style(n)["color"])


# ---------------------------------------------------------------------------- titles


@pytest.mark.parametrize(
    ("algo", "title"),
    [
        ("/very/long/path/my_learner.py:ALGO", "my_learner.py:ALGO"),
        ("examples/rloo.py:ALGO", "rloo.py:ALGO"),
        ("rloo.py:ALGO", "rloo.py:ALGO"),
        ("vdrl", "vdrl"),
        ("my_package.learners:ALGO", "my_package.learners:ALGO"),
    ],
)
def test_a_title_names_a_learner_file_without_its_folders(algo, title):
    from uavmeta.runner.plots import algo_title

    assert algo_title(algo) == title


def test_a_long_learner_name_is_cut_in_its_middle():
    from uavmeta.runner.plots import algo_title

    algo = "/deep/cluster/path/" + "a_learner_with_a_very_long_name" * 3 + ".py:ALGO"
    short = algo_title(algo)
    assert len(short) == 40 and "..." in short and "/" not in short
    assert short.startswith("a_learner") and short.endswith(".py:ALGO")


def test_the_curve_of_a_run_is_titled_by_the_file_name_and_fits(tmp_path, monkeypatch):
    from uavmeta.runner import plots, runs

    drawn = []
    monkeypatch.setattr(plots, "png_bytes", lambda fig: drawn.append(fig) or b"")
    algo = "/very/long/path/with many folders/and spaces/" + "x" * 80 + "/my_learner.py:ALGO"
    runs._final_files(tmp_path, algo, [0, 1], {"w": np.zeros(2)}, _table(10, 2))
    (fig,) = drawn
    title = fig.axes[0].title
    assert title.get_text() == "my_learner.py:ALGO, 2 seeds"
    assert "path" not in title.get_text()
    # Drawn, the title is no wider than the figure.
    renderer = fig.canvas.get_renderer()
    box, page = title.get_window_extent(renderer), fig.bbox
    assert page.x0 <= box.x0 and box.x1 <= page.x1


def test_a_long_title_wraps_within_the_figure():
    fig = learning_curve_figure(_table(10, 1), title=", ".join(["a_learner.py:ALGO"] * 6))
    fig.canvas.draw()
    title = fig.axes[0].title
    box = title.get_window_extent(fig.canvas.get_renderer())
    assert fig.bbox.x0 <= box.x0 and box.x1 <= fig.bbox.x1
