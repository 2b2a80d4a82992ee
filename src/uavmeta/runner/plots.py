"""Figures of runs: learning curves with 95% bands, and trajectories on the map."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uavmeta._io import write_bytes_atomic
from uavmeta._plot import DEPOT_COLOR, drone_style, legend_beside, new_figure, png_bytes
from uavmeta.stats import G_BOUNDS, curve_band95

__all__ = [
    "ROUTE_FAN",
    "ROUTE_GAP",
    "algo_title",
    "curve_window",
    "draw_route",
    "route_offsets",
    "learning_curve_figure",
    "plot_learning_curve",
    "plot_trajectories",
    "smoothed_curves",
]


def curve_window(n_iterations: int, window: int = 50) -> int:
    """Moving-average window of a learning curve of `n_iterations`: `window`, shrunk to a
    fifth of the run (at least 1) so that a short run still draws a curve."""
    return max(1, min(window, n_iterations // 5))


def plot_learning_curve(table, path, title: str = "", window: int = 50) -> None:
    """PNG at `path` of `learning_curve_figure` (see there)."""
    write_bytes_atomic(png_bytes(learning_curve_figure(table, title, window)), path)


def smoothed_curves(curves, window: int = 50) -> tuple[np.ndarray, np.ndarray, int]:
    """``(x, smoothed, w)`` of curves [R, I] (R runs of I iterations): the moving
    averages [R, I - w + 1] with the window ``w = curve_window(I, window)``, and x
    [I - w + 1], the 1-based iteration at which each average ends."""
    from uavmeta.runner.metrics import moving_average

    c = np.asarray(curves, dtype=float)
    w = curve_window(c.shape[1], window)
    return np.arange(w, c.shape[1] + 1), np.stack([moving_average(r, w) for r in c]), w


def learning_curve_figure(table, title: str = "", window: int = 50):
    """Matplotlib figure of G against iteration: per iteration, the mean over seeds of G
    (thin) and of its moving average (`curve_window`: 50, fewer for runs under 250
    iterations), with the 95% t-band over seeds of the latter clipped to [0, 1] where G
    lies (`uavmeta.stats.mean_ci95`'s method; no band for one seed).

    table: a `uavmeta.runner.metrics.metrics_table` (columns seed, iteration, G).
    The figure is on its own canvas (`uavmeta._plot.new_figure`): matplotlib's backend
    is left as it is, and there is nothing to close.
    """
    per_seed = [g for _, g in table.sort_values("iteration").groupby("seed")]
    iterations = per_seed[0]["iteration"].to_numpy()
    raw = np.stack([g["G"].to_numpy(dtype=float) for g in per_seed])  # [S, I]
    _, curves, w = smoothed_curves(raw, window)  # [S, I - w + 1]
    s = curves.shape[0]
    x = iterations[w - 1 :]  # entry i of the moving average ends at iteration i + w
    mean, lo, hi = curve_band95(curves, G_BOUNDS)
    fig, ax = new_figure(figsize=(6, 3.6))
    seeds = f"{s} seed{'s' if s != 1 else ''}"
    ax.plot(iterations, raw.mean(0), lw=0.6, alpha=0.4, color="C0", label="each iteration")
    ax.plot(x, mean, lw=1.5, color="C0", label=f"moving average ({w}), mean of {seeds}")
    if lo is not None:
        ax.fill_between(x, lo, hi, alpha=0.3, color="C0", label="95% CI")
    ax.set_xlabel("iteration")
    ax.set_ylabel("team utility G (served share)")
    # Wrapped at its spaces where it is wider than the figure (`algo_title` shortens
    # a name without spaces).
    ax.set_title(title, wrap=True)
    ax.grid(alpha=0.3)
    # Outside the axes: "lower right" covered the early, wide part of the band.
    legend_beside(ax)
    return fig


ROUTE_GAP = 0.012
"""`route_offsets`: the largest distance between neighbouring drones' routes, as a share
of the map's span."""
ROUTE_FAN = 0.04
"""`route_offsets`: the largest width of all N routes together, as a share of the map's
span: +-2%, for the paper's 15 km wide area about the 300 m service radius, so that a
shifted leg still ends in the service disc of the cluster it visits."""


def route_offsets(points, n_drones: int) -> np.ndarray:
    """[N] metres by which `draw_route` shifts each drone's legs on a map of `points`
    [P, 2] (metres), so that drones flying the same legs stay apart: centred on 0,
    neighbours `ROUTE_GAP` of the map's span apart, closer where N of them would
    otherwise fan wider than `ROUTE_FAN` of it (many drones: a band on the legs they
    share, not routes kilometres off their clusters)."""
    span = float(np.ptp(np.asarray(points, dtype=float), axis=0).max())
    spacing = min(ROUTE_GAP, ROUTE_FAN / max(n_drones - 1, 1)) * span
    return spacing * (np.arange(n_drones) - (n_drones - 1) / 2)


def draw_route(ax, pts, style, offset: float = 0.0, lw: float = 1.2) -> None:
    """Draw a route (points [P, 2], metres) leg by leg in `style` (line properties:
    color, linestyle, marker; `uavmeta._plot.drone_style`), each leg shifted by `offset`
    metres across its own direction (drones flying the same legs stay apart), with an
    arrow at its middle (the direction of flight) and the marker, if any, a quarter of
    the way along it (not at its ends, where every route meets at a cluster)."""
    pts = np.asarray(pts, dtype=float)
    line = {"linestyle": "-", "marker": None, **style}
    color = line["color"]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        d = b - a
        length = float(np.hypot(*d))
        if length == 0:
            continue
        normal = np.array([-d[1], d[0]]) / length
        a2, b2 = a + offset * normal, b + offset * normal
        xy = np.stack([a2, a2 + 0.25 * d, b2])
        ax.plot(*xy.T, lw=lw, ms=4, markevery=[1], zorder=3, **line)
        mid = (a2 + b2) / 2
        ax.annotate(
            "",
            xy=mid + 0.02 * d,
            xytext=mid,
            zorder=4,
            arrowprops={"arrowstyle": "-|>", "color": color, "lw": lw},
        )


def algo_title(algo: str, limit: int = 40) -> str:
    """`algo` as a figure's title names it: a learner's ``FILE.py:NAME`` by the file's
    name without its folders (``/a/b/my_learner.py:ALGO`` -> ``my_learner.py:ALGO``),
    a name of more than `limit` characters cut in its middle to `limit` with ``...``, so
    that the title fits above the plot; a library name as it is."""
    where, sep, name = algo.rpartition(":")
    if sep and where.endswith(".py"):
        algo = f"{Path(where).name}:{name}"
    if len(algo) <= limit:
        return algo
    keep = limit - 3
    return f"{algo[: keep - keep // 2]}...{algo[len(algo) - keep // 2 :]}"


def plot_trajectories(episode, layout, path, title: str = "", user_index=None) -> None:
    """PNG map of one episode: clusters (service discs), users (served ones filled), the
    depot O and each drone's route O -> clusters -> O.

    episode: an unbatched `uavmeta.env.core.Episode`; layout: `uavmeta.scenario.Layout`;
    user_index: `EnvParams.user_index` [C, M] (slot -> user), to mark the served users.
    """
    ep = {k: np.asarray(v) for k, v in vars(episode).items()}
    clusters = np.asarray(layout.clusters)
    users = np.asarray(layout.user_xy)
    n_drones, n_steps = ep["action"].shape
    n_clusters = clusters.shape[0]
    served_users = np.zeros(users.shape[0], bool)
    fig, ax = new_figure(figsize=(6, 6))
    ax.scatter(users[:, 0], users[:, 1], s=3, c="0.75", label="users")
    # Above the routes, which would hide where the clusters are.
    ax.scatter(
        clusters[:, 0], clusters[:, 1], s=40, marker="s", c="k", label="clusters", zorder=4.5
    )
    for c, (x, y) in enumerate(clusters):
        ax.annotate(str(c), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
    offsets = route_offsets(np.concatenate([clusters, users]), n_drones)
    for n in range(n_drones):
        pts = [(0.0, 0.0)]
        for j in range(n_steps):
            a = int(ep["action"][n, j])
            if not ep["valid"][n, j] or a >= n_clusters:
                break
            pts.append(tuple(clusters[a]))
        pts.append((0.0, 0.0))
        pts = np.asarray(pts)
        label = f"DBS {n + 1}" + (" (stays at O)" if len(pts) == 2 else "")
        draw_route(ax, pts, drone_style(n), offsets[n])
        ax.plot([], [], lw=1.2, ms=4, label=label, **drone_style(n))
    if user_index is not None:
        idx = np.asarray(user_index)[ep["served_by"] >= 0]
        served_users[idx[idx >= 0]] = True
        # Black rings: a colour of their own would be taken for a drone's.
        ax.scatter(
            users[served_users, 0],
            users[served_users, 1],
            s=10,
            facecolors="none",
            edgecolors="k",
            lw=0.5,
            label="served users",
            zorder=4,
        )
    # Black, a colour no drone has; white-edged so that it shows over the routes.
    ax.scatter(
        [0], [0], s=140, marker="*", c=DEPOT_COLOR, edgecolors="w", lw=0.6, label="O", zorder=5
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"G = {float(ep['utility']):.3f}", wrap=True)
    # Long handles: a short one shows the drones' dash patterns as solid lines.
    legend_beside(ax, fontsize=7, handlelength=3.5, ncols=2 if n_drones > 30 else 1)
    write_bytes_atomic(png_bytes(fig), path)
