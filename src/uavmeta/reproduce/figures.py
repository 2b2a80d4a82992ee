"""The paper's figures, one function each: (context) -> `FigureResult`.

A figure function asks the recipes for its parts (`uavmeta.reproduce.recipes`), turns
them into a tidy table (one row per observation), a summary (means with 95% intervals,
JSON-able) and a drawing with 95% bands over seeds or unseen tasks. `write_figure`
writes ``NAME.csv``, ``NAME.json``, ``NAME.png`` and ``NAME.pdf`` atomically.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np
import pandas as pd

from uavmeta._io import npz_bytes, read_npz, to_json, write_bytes_atomic, write_json_atomic
from uavmeta._plot import (
    DEPOT_COLOR,
    drone_style,
    legend_beside,
    new_figure,
    pdf_bytes,
    png_bytes,
)
from uavmeta.reproduce.names import FIGURE_LABELS
from uavmeta.reproduce.recipes import (
    CONVERGENCE_ALGOS,
    META_INITS,
    META_SEED,
    Context,
    adaptation,
    meta_config,
    meta_inits,
    oracle_of_seeds,
    training,
)
from uavmeta.reproduce.stats import (
    clustered_gain,
    clustered_quadratic,
    clustered_slope,
    clustered_speedup,
    convergence_interval,
    interval,
    paired_gain,
    paired_speedup,
    ratio_interval,
    share_interval,
)
from uavmeta.runner.metrics import convergence_bounds, convergence_counted, tail_mean
from uavmeta.runner.plots import draw_route, route_offsets, smoothed_curves
from uavmeta.stats import G_BOUNDS, curve_band95

__all__ = ["FIGURES", "FigureResult", "write_figure"]

VALUE_WINDOW = 5
"""value-within-iterations: consecutive iterations recorded (the paper's figure: 5)."""


@dataclasses.dataclass(frozen=True)
class FigureResult:
    """One figure: its tidy data, its summary and how to draw it."""

    name: str
    data: pd.DataFrame  # tidy: one row per observation
    summary: dict  # JSON-able; means with ``ci95`` intervals
    draw: Callable[[], Any]  # -> matplotlib Figure (`uavmeta._plot.new_figure`)


def write_figure(out: Path, result: FigureResult) -> dict[str, Path]:
    """Write ``OUT/NAME.csv``, ``NAME.json``, ``NAME.png`` and ``NAME.pdf`` (the same
    drawing as vector graphics, for a paper), each atomically."""
    out = Path(out)
    paths = {ext: out / f"{result.name}.{ext}" for ext in ("csv", "json", "png", "pdf")}
    write_bytes_atomic(result.data.to_csv(index=False).encode(), paths["csv"])
    doc = to_json({"figure": result.name, **result.summary}, indent=1)
    write_bytes_atomic((doc + "\n").encode(), paths["json"])
    fig = result.draw()
    write_bytes_atomic(png_bytes(fig), paths["png"])
    write_bytes_atomic(pdf_bytes(fig), paths["pdf"])
    return paths


# ---------------------------------------------------------------------------- helpers


def _band(
    ax, x, curves, label: str, color, bounds=None, lw: float = 1.5, ls="-", marker=None
) -> None:
    """Mean over rows of `curves` [R, X] with its 95% t-band (`curve_band95`; none for
    one row); `marker` every ~1/8 of the curve (a cue that does not need colour)."""
    mean, lo, hi = curve_band95(curves, bounds)
    if lo is not None:
        ax.fill_between(x, lo, hi, alpha=0.2, color=color, lw=0)
    every = max(1, len(x) // 8)
    ax.plot(x, mean, color=color, lw=lw, ls=ls, label=label, marker=marker, ms=4, markevery=every)


def _curves(table: pd.DataFrame, column: str, by: str = "seed") -> np.ndarray:
    """[R, I] curves of `column` from a tidy table with columns `by` and iteration."""
    t = table.sort_values([by, "iteration"])
    return np.stack([g[column].to_numpy(dtype=float) for _, g in t.groupby(by)])


def _curves_table(curves: dict, name_col: str, unit_col: str, units=None) -> pd.DataFrame:
    """G curves ``name -> [U, I]`` (one row per seed or task) as a tidy table with columns
    name_col, unit_col (`units` [U], default 0..U-1), iteration (1..I) and G."""
    frames = []
    for name, c in curves.items():
        u, i = c.shape
        ids = np.arange(u) if units is None else np.asarray(units)
        frames.append(
            pd.DataFrame(
                {
                    name_col: name,
                    unit_col: np.repeat(ids, i),
                    "iteration": np.tile(np.arange(1, i + 1), u),
                    "G": c.reshape(-1),
                }
            )
        )
    return pd.concat(frames, ignore_index=True)


def _tail(curves) -> np.ndarray:
    """Mean of the last 10% of every curve [R, I] -> [R] (the runs' final G)."""
    return tail_mean(np.asarray(curves, dtype=float))


def _speedup(convs: dict, a: str, b: str) -> dict:
    """`paired_speedup` of learner `a` over `b` from ``convs`` (learner ->
    `convergence_counted`'s (iterations [U], converged [U])), with the converged counts,
    so that a pair of learners neither of which converged reads "not measured"."""
    return paired_speedup(convs[a][0], convs[b][0], (convs[a][1], convs[b][1]))


def _drone(n: int) -> str:
    return f"DBS {n + 1}"


def _drone_band(ax, x, curves, label: str, n: int, bounds=None, lw: float = 1.5) -> None:
    """`_band` of drone `n` in its own style (`uavmeta._plot.drone_style`: colour, line
    style, marker), the one it has on the maps."""
    st = drone_style(n)
    _band(ax, x, curves, label, st["color"], bounds, lw, st["linestyle"], st["marker"])


# Each line of the convergence figure has its own (colour, line style) (`STYLES`): the
# two heuristics were both grey and dashed, which the legend could not tell apart.
COLORS = {
    "vdrl": "C0",
    "qmix": "C1",
    "iac": "C2",
    "as_written": "C3",
    "ippo": "C4",
    "mappo": "C5",
    "random": "0.5",
    "greedy": "C8",
}
STYLES = {"random": "--", "greedy": ":"}
"""Line style of the convergence figure's heuristics (the learners: solid)."""
# A marker per learner, so that lines whose colours a colour-blind reader confuses
# (tab10's green IAC and red "as written", blue VD-RL and purple IPPO under
# deuteranopia) stay apart.
MARKERS = {
    "vdrl": "o",
    "qmix": "s",
    "iac": "^",
    "as_written": "v",
    "ippo": "D",
    "mappo": "P",
    "meta": "*",
    "pre": "X",
    "random": "o",
}
LABELS = {
    "vdrl": "VD-RL",
    "qmix": "QMIX",
    "iac": "IAC",
    "as_written": "VD-RL as written (step credit)",
    "ippo": "IPPO",
    "mappo": "MAPPO",
    "random": "random feasible",
    "greedy": "greedy",
    "meta": "meta-trained VD-RL",
    "pre": "pre-trained VD-RL",
}
INIT_LABELS = {**LABELS, "random": "original VD-RL (random init)", "iac": "IAC"}
# The original VD-RL of the meta figures is the convergence figure's VD-RL: the same
# colour (C0); the two initialisations get colours no convergence line uses.
INIT_COLORS = {**COLORS, "random": COLORS["vdrl"], "meta": "C6", "pre": "C9"}
INIT_STYLES = {"pre": "-."}


# ------------------------------------------------------------------ 2-drone VD-RL figures


def _arrival_interval(times, horizon: float) -> dict:
    """A drone's arrival time at one of its clusters, seconds: times [S, E] (per seed and
    episode; NaN where the drone did not get there) -> `interval` over the seeds of each
    seed's mean over the episodes where it got there, clipped to 0..`horizon` (the
    mission time: an arrival lies within the mission), with ``seeds_without`` (seeds in
    none of whose episodes it got there: not in n) and ``episodes_with`` (of S E)."""
    t = np.asarray(times, dtype=float)
    got = np.isfinite(t)
    count = got.sum(1)
    # Per-seed mean without np.nanmean, whose all-NaN rows warn on the terminal.
    per_seed = np.full(t.shape[0], np.nan)
    np.divide(np.where(got, t, 0.0).sum(1), count, out=per_seed, where=count > 0)
    return {
        **interval(per_seed, bounds=(0.0, float(horizon))),
        "seeds_without": int(np.sum(count == 0)),
        "episodes_with": int(got.sum()),
    }


def service_over_time(ctx: Context) -> FigureResult:
    """[VDRL4] Each drone's cumulative served share over mission time, 2 drones, the
    trained VD-RL: 8 fresh episodes per seed with the final policies, averaged per seed;
    a drone's share rises while it hovers over a cluster (linear over the hover)."""
    run = training(ctx, "vdrl", 2)
    from uavmeta.algos.train import evaluate_worlds

    _, batch = evaluate_worlds(run.cfg, "vdrl", run.params, run.seeds, n_episodes=8)
    eps = jax.tree.map(np.asarray, batch.episodes)  # leaves [S, E, ...]
    horizon = float(run.cfg.world.mission_time)
    grid = np.linspace(0.0, horizon, 121)
    arr, hov = eps.arrival[..., None], np.maximum(eps.hover[..., None], 1e-6)
    frac = np.clip((grid - arr) / hov, 0.0, 1.0)  # [S, E, N, K, G]
    share = (eps.mu[..., None] * frac * eps.valid[..., None]).sum(3).mean(1)  # [S, N, G]
    s, n, g = share.shape
    data = pd.DataFrame(
        {
            "seed": np.repeat(np.asarray(run.seeds), n * g),
            "drone": np.tile(np.repeat(np.arange(1, n + 1), g), s),
            "time_s": np.tile(grid, s * n),
            "served_share": share.reshape(-1),
        }
    )
    first = np.where(eps.valid[..., 0], eps.arrival[..., 0], np.nan)  # [S, E, N]
    second = (
        np.where(eps.valid[..., 1], eps.arrival[..., 1], np.nan)
        if eps.valid.shape[-1] > 1
        else first
    )
    summary = {
        "paper_figure": "VDRL4",
        "drones": n,
        "seeds": list(run.seeds),
        "episodes_per_seed": 8,
        "final_share": {_drone(i): share_interval(share[:, i, -1]) for i in range(n)},
        "team_G": share_interval(share[:, :, -1].sum(1)),
        "first_arrival_s": {_drone(i): _arrival_interval(first[..., i], horizon) for i in range(n)},
        "second_arrival_s": {
            _drone(i): _arrival_interval(second[..., i], horizon) for i in range(n)
        },
    }

    def draw():
        fig, ax = new_figure(figsize=(6.4, 3.8))
        for i in range(n):
            _drone_band(ax, grid, share[:, i], _drone(i), i, bounds=(0, 1))
        _band(ax, grid, share.sum(1), "team (G)", "k", bounds=(0, 1), lw=1.0, ls="--")
        # The seed mean smooths each drone's steps away: mark its mean arrival at its
        # first and second cluster (with the 95% interval over seeds), the asynchrony
        # the paper's VDRL4 is about.
        for i in range(n):
            for key, marker in (("first_arrival_s", "v"), ("second_arrival_s", "s")):
                a = summary[key][_drone(i)]
                m = a.get("mean")
                if m is None or not np.isfinite(m):
                    continue
                y = float(np.interp(m, grid, share[:, i].mean(0)))
                lo, hi = a["ci95"]
                ax.errorbar(
                    [m],
                    [y],
                    xerr=[[m - lo], [hi - m]],
                    fmt=marker,
                    color=drone_style(i)["color"],
                    ms=6,
                    mec="k",
                    mew=0.5,
                    capsize=3,
                    zorder=5,
                )
        ax.plot([], [], "v", color="0.5", mec="k", mew=0.5, label="arrival, 1st cluster (95% CI)")
        ax.plot([], [], "s", color="0.5", mec="k", mew=0.5, label="arrival, 2nd cluster (95% CI)")
        ax.set_xlabel("mission time (s)")
        ax.set_ylabel("served share of users (cumulative)")
        ax.set_title(f"Served share over time, 2 DBSs, VD-RL ({s} seeds, 95% band)")
        ax.grid(alpha=0.3)
        legend_beside(ax)
        return fig

    return FigureResult("service-over-time", data, summary, draw)


def value_decomposition(ctx: Context) -> FigureResult:
    """[VDRL1] V(S_0), its parts V_n(s_{n,0}) and the team utility G (with each drone's
    served share) over training iterations, 2 drones, VD-RL."""
    run = training(ctx, "vdrl", 2)
    t = run.metrics
    n = 2
    cols = ["seed", "iteration", "G", "v0", *[f"v0_{i}" for i in range(n)]]
    cols += [f"served_{i}" for i in range(n)]
    data = t[cols].copy()
    v0, g = _curves(t, "v0"), _curves(t, "G")
    parts = [_curves(t, f"v0_{i}") for i in range(n)]
    served = [_curves(t, f"served_{i}") for i in range(n)]
    _, v0_ma, _ = smoothed_curves(v0)
    _, g_ma, _ = smoothed_curves(g)
    corr = [
        np.corrcoef(a, b)[0, 1] if np.std(a) > 0 and np.std(b) > 0 else np.nan
        for a, b in zip(v0_ma, g_ma, strict=True)
    ]
    summary = {
        "paper_figure": "VDRL1",
        "seeds": list(run.seeds),
        "iterations": int(v0.shape[1]),
        "final_V_S0": interval(_tail(v0)),
        "final_V_parts": {_drone(i): interval(_tail(parts[i])) for i in range(n)},
        "final_G": share_interval(_tail(g)),
        "final_served": {_drone(i): share_interval(_tail(served[i])) for i in range(n)},
        "corr_V_S0_G": interval(corr, bounds=(-1.0, 1.0)),
        "max_abs_V_minus_sum_of_parts": float(np.max(np.abs(v0 - sum(parts)))),
        "note": "with the wall-time credit each V_n(s_n0) estimates G, so V(S_0) estimates N G",
    }

    def draw():
        fig, (a1, a2) = new_figure(1, 2, figsize=(11, 3.8))
        x, ma, w = smoothed_curves(v0)

        def smooth(c):
            return smoothed_curves(c)[1]

        _band(a1, x, ma, r"$V(S_0)$", "k", lw=2.6)
        # The parts are nearly equal (each estimates G): wide solid under thin dashed,
        # so that neither hides the other.
        for i in range(n):
            _band(
                a1,
                x,
                smooth(parts[i]),
                rf"$V_{i + 1}(s_{{{i + 1},0}})$ ({_drone(i)})",
                drone_style(i)["color"],
                lw=2.6 if i == 0 else 1.3,
                ls="-" if i == 0 else "--",
            )
        _band(a1, x, n * smooth(g), rf"${n}G$ (what $V(S_0)$ estimates)", "0.5", ls="--", lw=1.3)
        a1.set_ylabel(f"value (moving average {w})")
        a1.set_title("(a) value decomposition")
        # Wide, like V(S_0): DBS 1's solid dark blue is near black in greyscale.
        _band(a2, x, smooth(g), "team utility G", "k", bounds=(0, 1), lw=2.6)
        for i in range(n):
            _drone_band(a2, x, smooth(served[i]), f"{_drone(i)} served share", i, (0, 1))
        a2.set_ylabel(f"share of users (moving average {w})")
        a2.set_title("(b) team utility and each DBS's service")
        for a in (a1, a2):
            a.set_xlabel("training iteration")
            a.grid(alpha=0.3)
            a.legend(fontsize=8, loc="lower right")
        fig.suptitle(f"VD-RL, 2 DBSs, {v0.shape[0]} seeds, 95% bands", y=1.02)
        return fig

    return FigureResult("value-decomposition", data, summary, draw)


def _value_probe(ctx: Context) -> pd.DataFrame:
    """Part ``values-N2``: VD-RL (2 drones) trained ``budget.value_start`` iterations,
    then for `VALUE_WINDOW` consecutive iterations, before each update, every drone's
    value V_n(s_{n,k}) along one fresh episode of the current policy -> tidy table."""
    from uavmeta.algos.networks import net_spec
    from uavmeta.algos.rollout import collect
    from uavmeta.algos.train import make_trainer, seed_env, seed_keys
    from uavmeta.algos.vdrl import drone_values

    b = ctx.budget
    cfg = ctx.config(
        ["world.n_drones=2", f"train.iterations={b.iterations}", *CONVERGENCE_ALGOS["vdrl"]]
    )
    start = min(b.value_start, b.iterations)

    def compute(folder: Path) -> None:
        trainer = make_trainer(cfg, "vdrl")
        algorithm, spec = trainer.algorithm, net_spec(cfg)
        policy = algorithm.policy(spec)

        def probe(st):
            key = jax.random.wrap_key_data(st.key_data)
            _, _, env = seed_env(key, cfg)
            k = jax.random.fold_in(jax.random.fold_in(key, 7_000_003), st.iteration)
            exp, _ = collect(policy, algorithm.policy_params(st.params, env), env, k, 1, spec)
            v = drone_values(st.params["critic"], exp.obs, exp.valid, spec)[0]  # [N, K]
            return v, exp.reward[0], exp.valid[0]

        state = jax.vmap(trainer.init)(seed_keys(ctx.seeds))
        # One compiled iteration serves the warm-up and the recorded window.
        step = jax.jit(jax.vmap(lambda st: trainer.run(st, 1)[0]))
        for _ in ctx.store.bar(range(start), "value probe: warm-up"):
            state = step(state)
        probe_all = jax.jit(jax.vmap(probe))
        rows = []
        for w in range(VALUE_WINDOW):
            v, r, valid = (np.asarray(a) for a in probe_all(state))
            s, n, k = v.shape
            for si in range(s):
                for kk in range(k):
                    row = {
                        "seed": int(ctx.seeds[si]),
                        "iteration": start + w + 1,
                        "step": kk,
                        "V": float(v[si, :, kk].sum()),
                        "reward": float(r[si, kk]),
                    }
                    for i in range(n):
                        row[f"V_{i + 1}"] = float(v[si, i, kk])
                        row[f"valid_{i + 1}"] = bool(valid[si, i, kk])
                    rows.append(row)
            state = step(state)
        pd.DataFrame(rows).to_csv(folder / "values.csv", index=False)

    ident = {
        "kind": "value-probe",
        "seeds": list(ctx.seeds),
        "start": start,
        "window": VALUE_WINDOW,
        "config": {k: v for k, v in cfg.model_dump(mode="json").items() if k != "run"},
    }
    path = ctx.store.compute("values-N2", ident, compute)
    return pd.read_csv(path / "values.csv")


def value_within_iterations(ctx: Context) -> FigureResult:
    """[VDRL2] The value decomposition step by step within 5 consecutive iterations
    (2 drones, VD-RL): V(S_k) = V_1 + V_2 and each V_n(s_{n,k}) along one episode of the
    current policy at the start of each iteration."""
    data = _value_probe(ctx)
    its = sorted(data["iteration"].unique())
    k = int(data["step"].max()) + 1
    seeds = sorted(data["seed"].unique())

    def grid(col):  # [S, W * K]
        t = data.sort_values(["seed", "iteration", "step"])
        return np.stack([g[col].to_numpy(float) for _, g in t.groupby("seed")])

    v, v1, v2 = grid("V"), grid("V_1"), grid("V_2")
    start = v[:, ::k]  # [S, W] V(S_0) at each iteration
    rises = np.mean(np.diff(start, axis=1) > 0, axis=1) if start.shape[1] > 1 else np.nan
    summary = {
        "paper_figure": "VDRL2",
        "seeds": [int(s) for s in seeds],
        "iterations": [int(i) for i in its],
        "V_S0": {str(i): interval(start[:, j]) for j, i in enumerate(its)},
        "V1_s0": interval(v1[:, ::k].mean(1)),
        "V2_s0": interval(v2[:, ::k].mean(1)),
        "V2_minus_V1_s0": interval((v2[:, ::k] - v1[:, ::k]).mean(1)),
        "share_of_iterations_V_S0_rises": share_interval(rises),
    }

    def draw():
        fig, ax = new_figure(figsize=(8, 3.8))
        x = np.arange(v.shape[1])
        # One episode per iteration: no line joins the last step of one to the next's S_0.
        for j in range(len(its)):
            cut = slice(j * k, (j + 1) * k)
            first = j == 0
            _band(ax, x[cut], v[:, cut], r"$V(S_k) = V_1 + V_2$" if first else None, "k")
            _drone_band(ax, x[cut], v1[:, cut], r"$V_1(s_{1,k})$ (DBS 1)" if first else None, 0)
            _drone_band(ax, x[cut], v2[:, cut], r"$V_2(s_{2,k})$ (DBS 2)" if first else None, 1)
        for j in range(1, len(its)):
            ax.axvline(j * k - 0.5, color="0.6", lw=0.8, ls=":")
        ax.set_xticks(x)
        ax.set_xticklabels([str(s) for _ in its for s in range(k)], fontsize=7)
        for j, i in enumerate(its):  # the iteration under its steps
            ax.annotate(
                f"iteration {i}",
                (j * k + (k - 1) / 2, 0),
                xycoords=("data", "axes fraction"),
                xytext=(0, -20),
                textcoords="offset points",
                ha="center",
                va="top",
                fontsize=9,
            )
        ax.set_xlabel("step k within each iteration (one episode each)", labelpad=22)
        ax.set_ylabel("value (0 once a DBS is home)")
        ax.set_title(
            f"Value decomposition within {len(its)} VD-RL iterations "
            f"({len(seeds)} seeds, 95% bands)"
        )
        ax.grid(alpha=0.3)
        legend_beside(ax)
        return fig

    return FigureResult("value-within-iterations", data, summary, draw)


# ------------------------------------------------------------------------ convergence


def convergence_runs(ctx: Context) -> dict:
    """Every `CONVERGENCE_ALGOS` run on the main world -> label -> G curves [S, I]."""
    n = ctx.budget.main_drones
    return {label: _curves(training(ctx, label, n).metrics, "G") for label in CONVERGENCE_ALGOS}


def convergence(ctx: Context) -> FigureResult:
    """[VDRL3] G over training iterations: VD-RL, QMIX, IAC, VD-RL as written, IPPO,
    MAPPO, the heuristics and the oracle line, on the same seeds' worlds."""
    n = ctx.budget.main_drones
    curves = convergence_runs(ctx)
    oracle = np.array([o["G"] for o in oracle_of_seeds(ctx, n)])
    data = _curves_table(curves, "algo", "seed", np.asarray(ctx.seeds))
    finals = {k: _tail(c) for k, c in curves.items()}
    convs = {k: convergence_counted(c) for k, c in curves.items()}
    per_algo = {
        k: {
            "final_G": share_interval(finals[k]),
            "G_over_oracle": ratio_interval(finals[k] / oracle),
            "convergence_iteration": convergence_interval(convs[k][0], curves[k].shape[1]),
            "converged": int(convs[k][1].sum()),
        }
        for k in curves
    }
    summary = {
        "paper_figure": "VDRL3",
        "drones": n,
        "seeds": list(ctx.seeds),
        "iterations": int(next(iter(curves.values())).shape[1]),
        "oracle_G": share_interval(oracle),
        "algorithms": per_algo,
        "vdrl_over_iac": paired_gain(finals["vdrl"], finals["iac"]),
        "as_written_over_iac": paired_gain(finals["as_written"], finals["iac"]),
        "vdrl_faster_than_qmix": _speedup(convs, "vdrl", "qmix"),
        "vdrl_faster_than_iac": _speedup(convs, "vdrl", "iac"),
        "note": "convergence: docs/model.md section 5.12; a run that does not converge counts as I",
    }

    def draw():
        fig, ax = new_figure(figsize=(7.5, 4.4))
        for label, c in curves.items():
            x, ma, w = smoothed_curves(c)
            _band(
                ax,
                x,
                ma,
                LABELS[label],
                COLORS[label],
                bounds=(0, 1),
                ls=STYLES.get(label, "-"),
                marker=None if label in STYLES else MARKERS.get(label),
            )
        ax.axhline(
            oracle.mean(), color="k", ls="--", lw=1, label=f"oracle (mean) {oracle.mean():.3f}"
        )
        ax.set_xlabel("training iteration")
        ax.set_ylabel(f"team utility G (moving average {w})")
        ax.set_title(f"Convergence, {n} DBSs, {len(ctx.seeds)} seeds, 95% bands")
        ax.grid(alpha=0.3)
        legend_beside(ax)
        return fig

    return FigureResult("convergence", data, summary, draw)


# --------------------------------------------------------------------- meta-learning


def _trajectory_data(ctx: Context) -> tuple[dict, dict]:
    """Part ``trajectories-N{n}``: on unseen task 0 of the meta-learning run, VD-RL
    adapted from the meta-trained and the pre-trained initialisation; one episode of each
    policy at ``budget.early_iteration`` and at the end, and the oracle's plan ->
    (arrays, plans and G as JSON)."""
    n = ctx.budget.main_drones
    inits = meta_inits(ctx, n)
    cfg = meta_config(ctx, n)
    total = int(cfg.train.iterations)
    early = min(ctx.budget.early_iteration, total)

    def compute(folder: Path) -> None:
        from uavmeta.algos.networks import net_spec
        from uavmeta.algos.rollout import collect
        from uavmeta.algos.train import configured_algorithm
        from uavmeta.meta.adapt import adaptation_config, make_adapter, pair_keys
        from uavmeta.meta.runs import load_init
        from uavmeta.meta.tasks import (
            run_key,
            sample_run_layout,
            sample_unseen_tasks,
            task_instance,
            unseen_task_keys,
        )
        from uavmeta.oracle import oracle_utility

        cfg_a = adaptation_config(cfg)
        key = run_key(META_SEED)
        layout = sample_run_layout(cfg_a, key)
        tasks = sample_unseen_tasks(cfg_a, key, 1)
        keys = pair_keys(key, 1, 1)
        spec = net_spec(cfg_a)
        algorithm = configured_algorithm(cfg_a)
        policy = algorithm.policy(spec)
        env = jax.tree.map(lambda x: x[0], tasks.env)
        arrays = {
            "clusters": np.asarray(layout.clusters),
            "users": np.asarray(layout.user_xy),
            "user_index": np.asarray(env.user_index),
        }
        doc = {"early": early, "final": total, "G": {}}
        # The adaptation's chunk does not depend on the initialisation: one compiled
        # chunk of `early` iterations (with a limit) serves both and every snapshot.
        chunk = jax.jit(
            lambda st, limit: make_adapter(cfg_a).run(st, layout, tasks, early, limit)[0]
        )

        @jax.jit
        def episode(params):
            p = jax.tree.map(lambda x: x[0], params)
            pp = algorithm.policy_params(p, env)
            return collect(policy, pp, env, jax.random.key(12345), 1, spec)[1]

        for name in ctx.store.bar(("meta", "pre"), "trajectories"):
            _, _, params, _ = load_init(inits[name])
            state = make_adapter(cfg_a, params).init(keys)
            for tag, until in (("early", early), ("final", total)):
                while int(np.asarray(state.iteration).min()) < until:
                    state = chunk(state, np.int32(until))
                ep = episode(state.params)
                arrays[f"{name}_{tag}_action"] = np.asarray(ep.action[0])
                arrays[f"{name}_{tag}_valid"] = np.asarray(ep.valid[0])
                arrays[f"{name}_{tag}_served_by"] = np.asarray(ep.served_by[0])
                doc["G"][f"{name}_{tag}"] = float(ep.utility[0])
        inst = task_instance(unseen_task_keys(key, 1)[0], layout, cfg_a)
        res = oracle_utility(
            inst, time_limit=ctx.budget.oracle_seconds, node_limit=ctx.budget.oracle_nodes
        )
        doc["oracle_plans"] = [list(map(int, p)) for p in res.plans]
        doc["G"]["oracle"] = float(res.utility)
        write_bytes_atomic(npz_bytes(arrays), folder / "trajectories.npz")
        write_json_atomic(doc, folder / "trajectories.json")

    ident = {
        "kind": "trajectories",
        "early": early,
        "oracle_seconds": ctx.budget.oracle_seconds,
        "oracle_nodes": ctx.budget.oracle_nodes,
        "config": {k: v for k, v in cfg.model_dump(mode="json").items() if k != "run"},
    }
    path = ctx.store.compute(f"trajectories-N{n}", ident, compute)
    return read_npz(path / "trajectories.npz"), json.loads((path / "trajectories.json").read_text())


def _routes(action, valid, n_clusters: int) -> list[list[int]]:
    """Each drone's visited clusters in order from an episode's actions [N, K]."""
    out = []
    for a_n, v_n in zip(action, valid, strict=True):
        route = []
        for a, v in zip(a_n, v_n, strict=True):
            if not v or a >= n_clusters:
                break
            route.append(int(a))
        out.append(route)
    return out


def trajectories(ctx: Context) -> FigureResult:
    """[meta1] Trajectories on an unseen task from the meta-trained and the pre-trained
    initialisation, early (the paper: iteration 100) and at the end of adaptation, and
    the oracle's plan, on the map of clusters and users."""
    arrays, doc = _trajectory_data(ctx)
    clusters, users = arrays["clusters"], arrays["users"]
    c = clusters.shape[0]
    panels = {}
    for name in ("meta", "pre"):
        for tag in ("early", "final"):
            panels[(name, tag)] = _routes(
                arrays[f"{name}_{tag}_action"], arrays[f"{name}_{tag}_valid"], c
            )
    panels[("oracle", "plan")] = [list(p) for p in doc["oracle_plans"]]
    rows = []
    for (name, tag), routes in panels.items():
        it = doc[tag] if tag in ("early", "final") else None
        g = doc["G"][f"{name}_{tag}"] if name != "oracle" else doc["G"]["oracle"]
        for dn, route in enumerate(routes):
            for step, cl in enumerate(route):
                rows.append(
                    {
                        "init": name,
                        "snapshot": tag,
                        "iteration": it,
                        "G": g,
                        "drone": dn + 1,
                        "step": step + 1,
                        "cluster": cl,
                        "x_m": float(clusters[cl, 0]),
                        "y_m": float(clusters[cl, 1]),
                    }
                )
    data = pd.DataFrame(rows)
    summary = {
        "paper_figure": "meta1",
        "task": "unseen task 0 of the meta-learning run (seed 0)",
        "early_iteration": doc["early"],
        "final_iteration": doc["final"],
        "G": doc["G"],
        "routes": {f"{k[0]}_{k[1]}": v for k, v in panels.items()},
    }

    def draw():
        from matplotlib.lines import Line2D

        fig, axes = new_figure(2, 3, figsize=(13, 8.6))
        fig.set_layout_engine("constrained")
        titles = {
            ("meta", "early"): f"meta-trained, iteration {doc['early']}",
            ("meta", "final"): f"meta-trained, iteration {doc['final']}",
            ("pre", "early"): f"pre-trained, iteration {doc['early']}",
            ("pre", "final"): f"pre-trained, iteration {doc['final']}",
            ("oracle", "plan"): "oracle's plan",
        }
        where = {
            ("meta", "early"): axes[0, 0],
            ("meta", "final"): axes[0, 1],
            ("oracle", "plan"): axes[0, 2],
            ("pre", "early"): axes[1, 0],
            ("pre", "final"): axes[1, 1],
        }
        n_drones = max(len(r) for r in panels.values())
        offsets = route_offsets(np.concatenate([clusters, users]), n_drones)
        for key, ax in where.items():
            ax.scatter(users[:, 0], users[:, 1], s=2, c="0.75", zorder=1)
            ax.scatter(clusters[:, 0], clusters[:, 1], s=30, marker="s", c="k", zorder=4.5)
            home = []
            for dn, route in enumerate(panels[key]):
                if not route:
                    home.append(_drone(dn))
                    continue
                pts = np.array([(0.0, 0.0), *[tuple(clusters[i]) for i in route], (0.0, 0.0)])
                # Drones flying the same legs would hide each other: each leg shifted
                # across its direction, a different amount per drone; arrows: the order.
                draw_route(ax, pts, drone_style(dn), offsets[dn])
            ax.scatter([0], [0], s=140, marker="*", c=DEPOT_COLOR, edgecolors="w", lw=0.6, zorder=5)
            g = doc["G"]["oracle" if key[0] == "oracle" else f"{key[0]}_{key[1]}"]
            stays = f"\n{', '.join(home)} stay{'s' if len(home) == 1 else ''} at O" if home else ""
            ax.set_title(f"{titles[key]}: G = {g:.3f}{stays}", fontsize=9)
            ax.set_aspect("equal")
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
        axes[1, 2].axis("off")
        handles = [
            Line2D([], [], lw=1.5, ms=4, label=_drone(dn), **drone_style(dn))
            for dn in range(n_drones)
        ]
        handles += [
            Line2D([], [], ls="", marker="o", ms=3, color="0.75", label="users"),
            Line2D([], [], ls="", marker="s", ms=6, color="k", label="clusters"),
            Line2D([], [], ls="", marker="*", ms=11, color=DEPOT_COLOR, label="origin O"),
        ]
        axes[1, 2].legend(
            handles=handles,
            loc="center",
            fontsize=9,
            title="arrows: flight direction",
            handlelength=3.5,
        )
        fig.suptitle("Trajectories on an unseen task")
        return fig

    return FigureResult("trajectories", data, summary, draw)


def _adaptation_curves(ctx: Context, n: int) -> tuple[dict, np.ndarray]:
    """init -> G curves [T, I] of the adaptation parts with N drones, and the oracle's
    G of each unseen task [T]."""
    curves, oracle = {}, None
    for init in META_INITS:
        _, table, orc = adaptation(ctx, n, init)
        curves[init] = _curves(table, "G", by="task")
        oracle = np.array([o["utility"] for o in orc])
    return curves, oracle


def meta_convergence(ctx: Context) -> FigureResult:
    """[meta2] VD-RL from the meta-trained, pre-trained and a random initialisation (and
    IAC) adapting to unseen tasks, with the oracle line: G over iterations."""
    n = ctx.budget.main_drones
    curves, oracle = _adaptation_curves(ctx, n)
    data = _curves_table(curves, "init", "task")
    finals = {k: _tail(c) for k, c in curves.items()}
    convs = {k: convergence_counted(c) for k, c in curves.items()}
    summary = {
        "paper_figure": "meta2",
        "drones": n,
        "unseen_tasks": int(oracle.size),
        "iterations": int(curves["meta"].shape[1]),
        "oracle_G": share_interval(oracle),
        "inits": {
            k: {
                "final_G": share_interval(finals[k]),
                "G_over_oracle": ratio_interval(finals[k] / oracle),
                "convergence_iteration": convergence_interval(convs[k][0], curves[k].shape[1]),
                "converged": int(convs[k][1].sum()),
            }
            for k in curves
        },
        "meta_faster_than_random": _speedup(convs, "meta", "random"),
        "meta_faster_than_pre": _speedup(convs, "meta", "pre"),
        "meta_over_random": paired_gain(finals["meta"], finals["random"]),
        "meta_over_pre": paired_gain(finals["meta"], finals["pre"]),
        "meta_over_iac": paired_gain(finals["meta"], finals["iac"]),
        "note": "one run per unseen task; paired over tasks; non-converged runs count as I",
    }

    def draw():
        fig, ax = new_figure(figsize=(7, 4.2))
        for init, c in curves.items():
            x, ma, w = smoothed_curves(c)
            ls = INIT_STYLES.get(init, "-")
            _band(
                ax,
                x,
                ma,
                INIT_LABELS[init],
                INIT_COLORS[init],
                bounds=(0, 1),
                ls=ls,
                marker=MARKERS.get(init),
            )
        ax.axhline(
            oracle.mean(), color="k", ls="--", lw=1, label=f"oracle (mean) {oracle.mean():.3f}"
        )
        ax.set_xlabel("iteration on the unseen task")
        ax.set_ylabel(f"team utility G (moving average {w})")
        ax.set_title(f"Adaptation to {oracle.size} unseen tasks, {n} DBSs, 95% bands")
        ax.grid(alpha=0.3)
        legend_beside(ax)
        return fig

    return FigureResult("meta-convergence", data, summary, draw)


def drone_sweep(ctx: Context) -> pd.DataFrame:
    """Every adaptation part of the N sweep -> tidy table: algo, n_drones, task,
    convergence_iteration (non-converged: I), converged, final_G."""
    rows = []
    for n in ctx.budget.sweep_drones:
        curves, _ = _adaptation_curves(ctx, n)
        for init, c in curves.items():
            conv, converged = convergence_counted(c)
            finals = _tail(c)
            for t in range(c.shape[0]):
                rows.append(
                    {
                        "algo": init,
                        "n_drones": n,
                        "task": t,
                        "convergence_iteration": float(conv[t]),
                        "converged": bool(converged[t]),
                        "final_G": float(finals[t]),
                    }
                )
    return pd.DataFrame(rows)


def _per_n(data: pd.DataFrame, column: str, bounds=None) -> dict:
    """init -> N -> `interval` of `column` over the tasks (clipped to `bounds`)."""
    return {
        init: {
            str(n): interval(g[column], bounds)
            for n, g in data[data.algo == init].groupby("n_drones")
        }
        for init in META_INITS
    }


def _paired(data: pd.DataFrame, column: str, a: str, b: str) -> tuple[np.ndarray, ...]:
    """Per (N, task) column of algo `a` and of `b`, aligned, with each row's N and task
    -> ([R], [R], [R], [R])."""
    pa = data[data.algo == a].set_index(["n_drones", "task"])[column]
    pb = data[data.algo == b].set_index(["n_drones", "task"])[column]
    pb = pb.reindex(pa.index)
    ns, tasks = (pa.index.get_level_values(k).to_numpy() for k in ("n_drones", "task"))
    return pa.to_numpy(float), pb.to_numpy(float), ns.astype(float), tasks


def _sweep_gain(data: pd.DataFrame, column: str, a: str, b: str) -> dict:
    """Gain of `a` over `b` over every N, the unseen task as the unit (the sweep adapts
    on the same tasks for every N): `clustered_gain`, n = the number of tasks."""
    pa, pb, _, tasks = _paired(data, column, a, b)
    return clustered_gain(pa, pb, tasks)


def _sweep_trend(data: pd.DataFrame, column: str, init: str) -> dict:
    """Slope and quadratic term of `column` on N for `init`, the task as the unit (one
    fit per task, `clustered_slope` / `clustered_quadratic`)."""
    d = data[data.algo == init]
    x, y, t = d.n_drones.to_numpy(float), d[column].to_numpy(float), d.task.to_numpy()
    return {"slope": clustered_slope(x, y, t), "quadratic": clustered_quadratic(x, y, t)}


def _sweep_draw(
    data: pd.DataFrame, column: str, ylabel: str, title: str, bounds=None, horizon=None
):
    def draw():
        fig, ax = new_figure(figsize=(6.4, 4))
        for init in META_INITS:
            d = data[data.algo == init]
            ns = sorted(d["n_drones"].unique())
            stats = [interval(d[d.n_drones == n][column], bounds) for n in ns]
            m = np.array([s["mean"] for s in stats])
            lo = np.array([s["ci95"][0] for s in stats])
            hi = np.array([s["ci95"][1] for s in stats])
            ax.plot(
                ns,
                m,
                marker=MARKERS.get(init, "o"),
                ls=INIT_STYLES.get(init, "-"),
                color=INIT_COLORS[init],
                label=INIT_LABELS[init],
            )
            ax.fill_between(ns, lo, hi, color=INIT_COLORS[init], alpha=0.2, lw=0)
        if horizon is not None:  # a task that never converges counts as I: show where I is
            ax.axhline(
                horizon, color="0.3", ls=":", lw=1, label=f"horizon I = {horizon:g} (not converged)"
            )
        ax.set_xticks(sorted(data["n_drones"].unique()))
        ax.set_xlabel("number of DBSs N")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        legend_beside(ax)
        return fig

    return draw


def _slope_diff(data: pd.DataFrame, column: str, a: str, b: str) -> dict:
    """Slope over N of the per-task difference ``a - b`` (= slope(a) - slope(b), paired),
    the task as the unit (`clustered_slope`)."""
    pa, pb, ns, tasks = _paired(data, column, a, b)
    return clustered_slope(ns, pa - pb, tasks)


def _iterations_summary(data: pd.DataFrame, iterations: int) -> tuple[dict, Callable]:
    """meta3's summary (without the figure's label and drone counts) and drawing from
    `drone_sweep`'s table; iterations: the adaptation's I."""
    col = "convergence_iteration"
    # A convergence iteration lies in 50..I, as in meta-convergence (`convergence_interval`).
    most = convergence_bounds(iterations)
    pa, pb, _, tasks = _paired(data, col, "pre", "random")
    ca, cb, _, _ = _paired(data, "converged", "pre", "random")
    summary = {
        "iterations": int(iterations),
        "convergence_iteration": _per_n(data, col, most),
        "converged": {
            init: {
                str(n): int(g.converged.sum())
                for n, g in data[data.algo == init].groupby("n_drones")
            }
            for init in META_INITS
        },
        "trend": {init: _sweep_trend(data, col, init) for init in META_INITS},
        "iac_minus_vdrl_slope": _slope_diff(data, col, "iac", "random"),
        "original_minus_meta_slope": _slope_diff(data, col, "random", "meta"),
        "pre_faster_than_original": clustered_speedup(pa, pb, tasks, (ca > 0, cb > 0)),
        "note": "non-converged runs count as I (the adaptation's iterations); trends and "
        "pooled comparisons over N have the unseen task as the unit (n = tasks)",
    }
    draw = _sweep_draw(
        data,
        col,
        "iterations to converge",
        "Convergence on unseen tasks vs number of DBSs",
        most,
        horizon=float(iterations),
    )
    return summary, draw


def iterations_vs_drones(ctx: Context) -> FigureResult:
    """[meta3] Iterations to converge on unseen tasks against the number of drones, for
    the meta-trained, pre-trained and original VD-RL and for IAC."""
    data = drone_sweep(ctx)
    summary, draw = _iterations_summary(data, ctx.budget.adapt_iterations)
    summary = {"paper_figure": "meta3", "drones": list(ctx.budget.sweep_drones), **summary}
    return FigureResult("iterations-vs-drones", data, summary, draw)


def _service_summary(data: pd.DataFrame) -> tuple[dict, Callable]:
    """meta4's summary (without the figure's label and drone counts) and drawing from
    `drone_sweep`'s table."""
    col = "final_G"
    summary = {
        "final_G": _per_n(data, col, G_BOUNDS),
        "trend": {init: _sweep_trend(data, col, init) for init in META_INITS},
        "meta_over_random": _sweep_gain(data, col, "meta", "random"),
        "meta_over_pre": _sweep_gain(data, col, "meta", "pre"),
        "meta_over_iac": _sweep_gain(data, col, "meta", "iac"),
        "note": "paired per (N, unseen task); trends and gains over every N have the unseen "
        "task as the unit (the same tasks for every N; n = tasks)",
    }
    draw = _sweep_draw(
        data,
        col,
        "final served share G",
        "Served share on unseen tasks vs number of DBSs",
        G_BOUNDS,
    )
    return summary, draw


def service_vs_drones(ctx: Context) -> FigureResult:
    """[meta4] Final served share (G) on unseen tasks against the number of drones, for
    the same algorithms as iterations-vs-drones."""
    data = drone_sweep(ctx)
    summary, draw = _service_summary(data)
    summary = {"paper_figure": "meta4", "drones": list(ctx.budget.sweep_drones), **summary}
    return FigureResult("service-vs-drones", data, summary, draw)


_FUNCTIONS = {
    "service-over-time": service_over_time,
    "value-decomposition": value_decomposition,
    "value-within-iterations": value_within_iterations,
    "convergence": convergence,
    "trajectories": trajectories,
    "meta-convergence": meta_convergence,
    "iterations-vs-drones": iterations_vs_drones,
    "service-vs-drones": service_vs_drones,
}
FIGURES: dict[str, tuple[str, Callable[[Context], FigureResult]]] = {
    name: (label, _FUNCTIONS[name]) for name, label in FIGURE_LABELS.items()
}
"""Figure name -> (the paper's figure label, the function computing it)."""
