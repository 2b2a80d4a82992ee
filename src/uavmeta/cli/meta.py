"""``uavmeta meta-train``, ``uavmeta pretrain``, ``uavmeta adapt``, ``uavmeta adapt-compare``
and ``uavmeta bench meta`` (docs/meta.md)."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated

import typer

from uavmeta._io import read_parquet, to_json
from uavmeta.cli._app import (
    PRESET_METAVAR,
    PresetOpt,
    SetOpt,
    TensorBoardOpt,
    added_folder,
    app,
    bench_app,
    check_fits,
    check_run_out,
    check_seed,
    fail,
    load_cfg,
    output_path,
    plural,
    preset_help,
    recorded_command,
    tensorboard_log,
)
from uavmeta.config import override_section
from uavmeta.stats import estimate_text

OutOpt = Annotated[Path, typer.Option("--out", help="Run directory to create (runs/NAME).")]
SeedOpt = Annotated[
    int | None,
    typer.Option(
        "--seed", help="The run's seed: it names the layout and the task streams (default: 0)."
    ),
]
TasksOpt = Annotated[
    int | None, typer.Option("--tasks", help="J, tasks per meta-iteration (meta.tasks).")
]
MetaItOpt = Annotated[
    int | None,
    typer.Option("--meta-iterations", help="M, meta-iterations (meta.meta_iterations)."),
]
ForceOpt = Annotated[bool, typer.Option("--force", help="Replace an existing run.")]
ResumeOpt = Annotated[
    bool, typer.Option("--resume", help="Continue the run in --out from its last checkpoint.")
]
QuietOpt = Annotated[bool, typer.Option("--quiet", help="No progress bar.")]
# None, not "paper", so that a --preset given beside a run directory is refused even when
# it names the default: the run's own config is used.
FromRunPresetOpt = Annotated[
    str | None,
    typer.Option(
        "--preset",
        help=preset_help(" [default: paper; not with a run directory, whose config is used]"),
        metavar=PRESET_METAVAR,
    ),
]

# Sections an adaptation from a trained initialisation may not change: they fix the
# networks' shapes and the tasks.
ADAPT_MAY_SET = ("train", "run")
"""The sections `adapt --init RUN` (or `--like RUN`) may change: the run fixes the rest."""


def _check_out_writable(out: Path, force: bool, resume: bool) -> None:
    """After the other arguments are checked: the --out folder can be created."""
    if not resume:
        output_path(out, "dir", "--out", force)


def _meta_cfg(preset, overrides, tasks, meta_iterations):
    if tasks is not None and tasks < 1:
        fail(f"--tasks: must be at least 1, got {tasks}")
    if meta_iterations is not None and meta_iterations < 1:
        fail(f"--meta-iterations: must be at least 1, got {meta_iterations}")
    ov = list(overrides or [])
    if tasks is not None:
        ov.append(f"meta.tasks={tasks}")
    if meta_iterations is not None:
        ov.append(f"meta.meta_iterations={meta_iterations}")
    cfg = load_cfg(preset, ov)
    from uavmeta.meta.maml import META_ALGORITHMS

    if cfg.algo.name not in META_ALGORITHMS:
        fail(f"algo.name: meta-training learns {', '.join(META_ALGORITHMS)}, got {cfg.algo.name!r}")
    return cfg, ov


def _seed(seed: int | None) -> int:
    return check_seed("--seed", 0 if seed is None else seed)


def _run(fn, cfg, seed: int, out: Path, *, tensorboard: Path | None, resume: bool, **kwargs):
    """`fn(cfg, seed, out, resume=resume, on_rows=..., **kwargs)` with the --tensorboard
    log (each chunk's rows of the metrics table) and the error convention."""
    from uavmeta.runner.jobs import NonFiniteError, RunError

    with tensorboard_log(tensorboard, resume, out=out) as tb:
        try:
            return fn(
                cfg,
                seed,
                out,
                resume=resume,
                on_rows=tb.log_table if tb is not None else None,
                **kwargs,
            )
        except RunError as err:
            fail(str(err))
        except NonFiniteError as err:
            print(f"error: {err}", file=sys.stderr)
            raise typer.Exit(code=1) from None


def _launch(
    fn, cfg, seed: int, out: Path, preset, ov, force, resume, tensorboard, quiet, info=None, **kw
):
    """Run `meta_train_run`, `pretrain_run` or `adapt_run` as the command line does: the
    run.json info (preset, overrides, command, then the entries of `info`), the progress
    bar and the resume command; `kw` go to `fn` as they are."""
    command = recorded_command()
    return _run(
        fn,
        cfg,
        seed,
        out,
        info={"preset": preset, "overrides": ov, "command": command, **(info or {})},
        force=force,
        resume=resume,
        tensorboard=tensorboard,
        progress=not quiet,
        resume_command=command + " --resume",
        **kw,
    )


def _print_meta_table(out: Path, title: str, columns: dict[str, str]) -> None:
    """Ten rows of a run's metrics.parquet: block means of the given columns."""
    import numpy as np
    from rich.table import Table

    from uavmeta._terminal import table_console

    table = read_parquet(out / "metrics.parquet")
    n = len(table)
    edges = np.unique(np.linspace(0, n, min(10, n) + 1).astype(int))
    t = Table(title=title)
    t.add_column("iterations", justify="right")
    for label in columns.values():
        t.add_column(label, justify="right")
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        block = table.iloc[a:b]
        t.add_row(f"{a + 1}-{b}", *(f"{block[c].mean():.4f}" for c in columns))
    table_console().print(t)


@app.command("meta-train")
def meta_train_cmd(
    out: OutOpt,
    preset: PresetOpt = "paper",
    overrides: SetOpt = None,
    tasks: TasksOpt = None,
    meta_iterations: MetaItOpt = None,
    seed: SeedOpt = None,
    force: ForceOpt = False,
    resume: ResumeOpt = False,
    quiet: QuietOpt = False,
    tensorboard: TensorBoardOpt = None,
) -> None:
    """Meta-train the VD-RL initialisation by MAML (the paper's Algorithm 2).

    One layout (the --seed's world), J tasks from p(Z) per meta-iteration, one inner
    VD-RL step per task, outer step on the sum of the adapted losses. Writes init.npz,
    tasks.npz, metrics.parquet and curves.png; Ctrl-C checkpoints and prints the resume
    command. Settings: the meta section (uavmeta config fields; docs/meta.md).
    """
    check_run_out(out, force, resume)
    cfg, ov = _meta_cfg(preset, overrides, tasks, meta_iterations)
    from uavmeta.meta.runs import new_meta_run_refusal

    refusal = None if resume else new_meta_run_refusal(cfg)
    if refusal is not None:  # before --tensorboard's folder is made
        fail(refusal)
    seed = _seed(seed)
    _check_out_writable(out, force, resume)
    from uavmeta.meta.runs import meta_train_run

    doc = _launch(meta_train_run, cfg, seed, out, preset, ov, force, resume, tensorboard, quiet)
    _print_meta_table(
        out,
        f"meta-training, J = {cfg.meta.tasks}, {cfg.tasks.mode} mode (block means)",
        {"meta_loss": "meta-loss", "G_inner": "G before", "G_outer": "G after"},
    )
    s = doc["summary"]
    print(
        f"meta-train: G after adaptation {s['G_outer_final']:.4f} over the last 10% of the "
        f"meta-iterations (first 10%: {s['G_outer_first']:.4f}), meta-loss "
        f"{s['meta_loss_final']:.4f}; "
        f"{doc['wall_s']:.1f} s; wrote {out / 'init.npz'}"
    )


@app.command("pretrain")
def pretrain_cmd(
    out: OutOpt,
    meta: Annotated[
        Path | None,
        typer.Option(
            "--meta", help="Take config, seed, J and M from this meta-train run directory."
        ),
    ] = None,
    preset: FromRunPresetOpt = None,
    overrides: SetOpt = None,
    tasks: TasksOpt = None,
    meta_iterations: MetaItOpt = None,
    seed: SeedOpt = None,
    force: ForceOpt = False,
    resume: ResumeOpt = False,
    quiet: QuietOpt = False,
    tensorboard: TensorBoardOpt = None,
) -> None:
    """Pre-train VD-RL on exactly the tasks meta-training samples (the baseline).

    The same tasks in the same order and the same number of experiences: J (inner
    steps + 1) ordinary VD-RL updates per meta-iteration. Give the meta-train run with
    --meta, or the same --preset/--set/--tasks/--meta-iterations/--seed as it had.
    """
    check_run_out(out, force, resume)
    if meta is not None:
        # The run section never changes a result: it may be set; nothing else may.
        run_ov = [o for o in overrides or () if override_section(o) == "run"]
        given = [
            name
            for name, v in (
                ("--set", [o for o in overrides or () if o not in run_ov]),
                ("--tasks", tasks),
                ("--meta-iterations", meta_iterations),
                ("--seed", seed),
            )
            if v
        ]
        if preset is not None:
            given.insert(0, "--preset")
        if given:
            fail(
                f"{given[0]}: not with --meta (the config comes from the meta-train run; "
                "only run.* may be set)"
            )
        from uavmeta.config import ConfigError, apply_overrides, config_from_dict
        from uavmeta.meta.runs import load_init
        from uavmeta.runner.jobs import RunError

        try:  # complete and whole, as --init wants it: pre-training is its twin
            mdoc, cfg, _, _ = load_init(meta, kinds=("meta-train",))
            cfg = config_from_dict(apply_overrides(cfg.model_dump(mode="json"), run_ov))
        except (RunError, ConfigError) as err:
            fail(f"--meta: {err}")
        seed_v = int(mdoc["seed"])
        ov = [*mdoc.get("overrides", []), *run_ov]
        preset = mdoc.get("preset", "paper")
    else:
        preset = "paper" if preset is None else preset
        cfg, ov = _meta_cfg(preset, overrides, tasks, meta_iterations)
        seed_v = _seed(seed)
    _check_out_writable(out, force, resume)
    from uavmeta.meta.runs import pretrain_run

    doc = _launch(pretrain_run, cfg, seed_v, out, preset, ov, force, resume, tensorboard, quiet)
    _print_meta_table(out, "pre-training (block means)", {"G": "G"})
    s = doc["summary"]
    print(
        f"pretrain: {s['updates']} VD-RL updates on the meta-training tasks; G {s['G_final']:.4f}"
        f" over the last 10% (first 10%: {s['G_first']:.4f}); {doc['wall_s']:.1f} s; wrote "
        f"{out / 'init.npz'}"
    )


def _adapted_learner(cfg):
    """`cfg` when its learner is one an initialisation is meta-trained for (VD-RL);
    `fail` otherwise: `adapt --init random` is the original VD-RL, not another learner."""
    from uavmeta.meta.maml import META_ALGORITHMS

    if cfg.algo.name not in META_ALGORITHMS:
        fail(
            f"algo.name: adaptation runs {', '.join(META_ALGORITHMS)} (the learner the "
            f"initialisations are for), got {cfg.algo.name!r}"
        )
    return cfg


def _adapt_config(init: str, like: Path | None, preset: str | None, overrides, seed):
    """(cfg, seed, init name, params or None, trained tasks or None, preset) of `adapt`'s
    flags; the preset is the one run.json records: the flag's, or the run's own."""
    from uavmeta.config import ConfigError, apply_overrides, config_from_dict
    from uavmeta.meta.runs import load_init, read_complete_run_json
    from uavmeta.runner.jobs import RunError, run_config_tree

    if init == "random":
        if like is None:
            preset = "paper" if preset is None else preset
            cfg = _adapted_learner(load_cfg(preset, overrides))
            return cfg, _seed(seed), "random", None, None, preset
        source = like
        what = "--like"
    else:
        source = Path(init)
        what = "--init"
        if not source.is_dir():  # before --like, which a mistyped 'random' comes with
            hint = " (did you mean 'random'?)" if init.strip().lower() == "random" else ""
            fail(f"--init: {init!r} is neither 'random' nor a run directory{hint}")
        if like is not None:
            fail("--like: only with --init random (a run directory brings its own config)")
    if preset is not None:
        fail(f"--preset: not with {what} RUN (the config comes from the run)")
    if seed is not None:
        fail(f"--seed: not with {what} RUN (the seed comes from the run)")
    try:
        if init == "random":
            # complete, as --init wants it (the same refusal for both)
            doc = read_complete_run_json(source, kinds=("meta-train", "pretrain"))
            base = config_from_dict(run_config_tree(source, doc))
            params, trained = None, None
        else:
            doc, base, params, trained = load_init(source)
    except (RunError, ConfigError) as err:
        fail(f"{what}: {err}")
    for item in overrides or ():
        if override_section(item) not in ADAPT_MAY_SET:
            fail(
                f"--set {item}: not with {what} RUN, which fixes every section but "
                f"{' and '.join(ADAPT_MAY_SET)} (the learner, its networks and the tasks)"
            )
    tree = base.model_dump(mode="json")
    try:
        cfg = config_from_dict(apply_overrides(tree, tuple(overrides or ())))
    except ConfigError as err:
        fail(str(err))
    kind = doc["kind"]
    name = "random" if init == "random" else ("meta" if kind == "meta-train" else "pre")
    return cfg, int(doc["seed"]), name, params, trained, doc.get("preset", "paper")


@app.command("adapt")
def adapt_cmd(
    init: Annotated[
        str,
        typer.Option(
            "--init", help="A meta-train or pretrain run directory, or 'random' (original VD-RL)."
        ),
    ],
    out: OutOpt,
    unseen_tasks: Annotated[
        int, typer.Option("--unseen-tasks", help="Unseen tasks (realizations) to adapt to.")
    ] = 20,
    seeds: Annotated[int, typer.Option("--seeds", help="VD-RL seeds per unseen task.")] = 10,
    iterations: Annotated[
        int | None,
        typer.Option("--iterations", help="I, VD-RL iterations per run (train.iterations)."),
    ] = None,
    like: Annotated[
        Path | None,
        typer.Option(
            "--like", help="With --init random: take config and seed from this run directory."
        ),
    ] = None,
    preset: FromRunPresetOpt = None,
    overrides: SetOpt = None,
    seed: SeedOpt = None,
    oracle_seconds: Annotated[
        float, typer.Option("--oracle-seconds", help="Oracle search time per task, seconds.")
    ] = 30.0,
    oracle_nodes: Annotated[
        int | None,
        typer.Option(
            "--oracle-nodes",
            help="Also stop each oracle search after this many nodes: with a time limit "
            "that this limit reaches first, the oracle lines (G/oracle, iterations to 95%) "
            "do not depend on the machine's load (docs/oracle.md). Default: the time limit alone.",
        ),
    ] = None,
    oracle_cache: Annotated[
        Path | None,
        typer.Option("--oracle-cache", help="Cached oracle results [OUT/../oracle-cache]."),
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="End with one JSON line of the summary.")
    ] = False,
    force: ForceOpt = False,
    resume: ResumeOpt = False,
    quiet: QuietOpt = False,
    tensorboard: TensorBoardOpt = None,
) -> None:
    """Adapt VD-RL from an initialisation to unseen tasks and measure how fast it learns.

    VD-RL runs for I iterations on each unseen task (fixed mode, one realization each)
    with --seeds seeds. Reports the convergence iteration, iterations to 95% of the
    oracle's G, final G and G/oracle as means over the tasks x seeds curves, with 95%
    intervals over the unseen tasks (each task's mean over its seeds: the seeds of one
    task share it, so they are not independent; docs/meta.md).
    """
    check_run_out(out, force, resume)
    if unseen_tasks < 1:
        fail(f"--unseen-tasks: must be at least 1, got {unseen_tasks}")
    if seeds < 1:
        fail(f"--seeds: must be at least 1, got {seeds}")
    if iterations is not None and iterations < 1:
        fail(f"--iterations: must be at least 1, got {iterations}")
    if not (math.isfinite(oracle_seconds) and oracle_seconds > 0):
        fail(f"--oracle-seconds: must be a positive number of seconds, got {oracle_seconds!r}")
    if oracle_nodes is not None and oracle_nodes < 1:
        fail(f"--oracle-nodes: must be a positive number of nodes, got {oracle_nodes}")
    ov = list(overrides or [])
    if iterations is not None:
        ov.append(f"train.iterations={iterations}")
    cfg, seed_v, name, params, trained, preset = _adapt_config(init, like, preset, ov, seed)
    cache = oracle_cache if oracle_cache is not None else out.parent / "oracle-cache"
    # every (task, seed) pair trains at once, as `train` trains its seeds
    check_fits(cfg, unseen_tasks * seeds, seeds_name="--unseen-tasks x --seeds")
    _check_out_writable(out, force, resume)
    added_folder(cache, "--oracle-cache", out)
    from uavmeta.meta.runs import adapt_run

    doc = _launch(
        adapt_run,
        cfg,
        seed_v,
        out,
        preset,
        ov,
        force,
        resume,
        tensorboard,
        quiet,
        info={"init_source": init},
        init=name,
        init_params=params,
        trained_tasks=trained,
        n_tasks=unseen_tasks,
        n_seeds=seeds,
        oracle_seconds=oracle_seconds,
        oracle_nodes=oracle_nodes,
        oracle_cache=cache,
    )
    s = doc["summary"]
    from rich.table import Table

    from uavmeta._terminal import table_console

    t = Table(title=f"adaptation from {name}: {unseen_tasks} unseen tasks x {seeds} seeds")
    t.add_column("quantity")
    t.add_column("mean", justify="right")
    t.add_column(f"95% CI over {s['interval_unit']}s", justify="right")
    for key, label in (
        ("convergence_iteration", f"convergence iteration ({s['converged']} converged)"),
        (
            "iterations_to_95pct_oracle",
            f"iterations to 95% of oracle ({s['reached_95pct_oracle']} of "
            f"{s['oracle_curves']} reached)",
        ),
        ("final_G", "final G"),
        ("G_over_oracle", "final G / oracle G"),
    ):
        lo, hi = s[f"{key}_ci95"]
        t.add_row(label, _four(s[f"{key}_mean"]), f"[{_four(lo)}, {_four(hi)}]")
    table_console().print(t)
    zero = s["oracle_zero_tasks"]
    if zero:
        print(
            f"note: {plural(len(zero), 'unseen task')} of {unseen_tasks} (index "
            f"{', '.join(map(str, zero))}) {'has' if len(zero) == 1 else 'have'} oracle G 0 (no "
            "plan serves a request): G/oracle and the iterations to 95% of the oracle are over "
            f"the other {plural(s['oracle_curves'], 'curve')}",
            file=sys.stderr,
        )
    print(
        f"adapt: {doc['wall_s']:.1f} s training, {doc.get('oracle_wall_s', 0.0):.1f} s oracle; "
        f"oracle G (mean) {s['oracle_G_mean']:.4f}; wrote {out}"
    )
    if as_json:
        keys = (
            "init",
            "convergence_iteration_mean",
            "convergence_iteration_ci95",
            "converged",
            "iterations_to_95pct_oracle_mean",
            "iterations_to_95pct_oracle_ci95",
            "reached_95pct_oracle",
            "final_G_mean",
            "final_G_ci95",
            "G_over_oracle_mean",
            "G_over_oracle_ci95",
            "oracle_G_mean",
            "oracle_curves",
            "interval_unit",
            "iterations",
            "tasks",
            "seeds",
        )
        print(to_json({k: s[k] for k in keys}))


def _four(x) -> str:
    """A summary number in a table: four decimals, ``n/a`` for one there is not (NaN, as
    G/oracle when every unseen task has oracle G 0)."""
    return f"{x:.4f}" if x is not None and math.isfinite(x) else "n/a"


def _paired_study(path: Path) -> tuple[dict, dict, list]:
    """(run.json, the sections that name the unseen tasks, the oracle's G of each task
    from oracle.json) of a complete adapt run."""
    import json

    from uavmeta.meta.runs import read_run_json
    from uavmeta.runner.jobs import RunError, incomplete_refusal, run_config_tree

    try:
        doc = read_run_json(path, kinds=("adapt",))
        tree = run_config_tree(path, doc)
    except RunError as err:
        fail(f"RUN: {err}")
    if doc.get("status") != "complete":
        fail(f"RUN: {incomplete_refusal(doc, path)}")
    if "summary" not in doc or "per_curve" not in doc["summary"]:
        fail(
            f"RUN: {str(path / 'run.json')!r} says complete but holds no summary of the "
            "curves (the file was edited or cut short); run the study again with --force"
        )
    from uavmeta.meta.adapt import COMPARED

    summary = doc["summary"]
    try:
        curves = int(summary["tasks"]) * int(summary["seeds"])
    except (KeyError, TypeError, ValueError):
        curves = None
    for name in COMPARED:  # one value per (task, seed) curve, or nothing pairs up
        values = summary["per_curve"].get(name)
        if curves is None or not isinstance(values, list) or len(values) != curves:
            got = plural(len(values), "value") if isinstance(values, list) else repr(values)[:40]
            fail(
                f"RUN: {str(path / 'run.json')!r}: summary.per_curve.{name} must hold one value "
                f"per curve (tasks x seeds = {curves}), got {got} (the file was edited or cut "
                "short); run the study again with --force"
            )
    tasks = {k: tree.get(k) for k in ("world", "channel", "tasks")}
    tasks.update({k: doc.get(k) for k in ("seed", "unseen_tasks", "seeds_per_task")})
    oracle_file = path / "oracle.json"
    try:
        oracle_g = [float(o["utility"]) for o in json.loads(oracle_file.read_text())]
    except (OSError, ValueError, TypeError, KeyError) as err:
        fail(
            f"RUN: {str(oracle_file)!r}: unreadable or without each task's utility "
            f"({type(err).__name__}: {err}); run the study again with --force"
        )
    return doc, tasks, oracle_g


def _at(values: list, i: int) -> str:
    return f"{values[i]:.6g}" if i < len(values) else "none"


def _oracle_limits(doc: dict) -> str:
    """An adapt run's oracle limits as a message says them: ``5.0 s, 1000 nodes``."""
    nodes = doc.get("oracle_nodes")
    node_text = "no node limit" if nodes is None else f"{nodes} nodes"
    return f"{doc.get('oracle_seconds')} s, {node_text}"


@app.command("adapt-compare")
def adapt_compare_cmd(
    runs: Annotated[
        list[Path],
        typer.Argument(
            metavar="RUN",
            help="Adapt run directories in pairs, RUN_A RUN_B: A, then B of the same "
            "unseen tasks; more pairs (RUN_A RUN_B RUN_A RUN_B ...), one per "
            "meta-training run, are pooled.",
            show_default=False,
        ),
    ],
    as_json: Annotated[
        bool, typer.Option("--json", help="End with one JSON line of the comparison.")
    ] = False,
) -> None:
    """Compare two adaptation studies of the same unseen tasks and seeds, curve by curve.

    For each quantity of `uavmeta adapt`: both means, the mean paired difference A - B
    with its 95% t-interval, the ratio of the means A / B with Fieller's 95% interval,
    both over the unseen tasks (each task's mean over its seeds), and on how many
    curves A is below B (docs/meta.md). With several pairs (e.g. meta against random
    for each of three meta-training seeds: runs/L{0,1,2}/adapt-{meta,random}), the unit
    is the pair, one meta-training run: the intervals are over the pairs' means, wide
    with few pairs, as few meta-training runs are; each pair is shown too.
    """
    from uavmeta.meta.adapt import COMPARED, compare_adaptation_groups, compare_adaptations
    from uavmeta.runner.checkpoints import config_differences, differ_phrase

    if len(runs) % 2:
        fail(
            f"RUN_B: {plural(len(runs), 'run directory', 'run directories')} given; they come "
            "in pairs (RUN_A RUN_B, "
            "then RUN_A RUN_B of another meta-training run)"
        )
    pairs, studies = [], []
    for k in range(0, len(runs), 2):
        run_a, run_b = runs[k], runs[k + 1]
        which = f" (pair {k // 2 + 1})" if len(runs) > 2 else ""
        doc_a, tasks_a, oracle_a = _paired_study(run_a)
        doc_b, tasks_b, oracle_b = _paired_study(run_b)
        if run_a.resolve() == run_b.resolve():
            fail(f"RUN_B{which}: {str(run_b)!r} is RUN_A itself; compare two studies")
        differ = config_differences(tasks_a, tasks_b)
        if differ:
            fail(
                f"RUN_B{which}: {str(run_b)!r} adapted to other unseen tasks than "
                f"{str(run_a)!r} ({differ_phrase(differ, trees=(tasks_a, tasks_b))}); compare "
                "runs of one meta-training run's tasks"
            )
        if oracle_a != oracle_b:  # G/oracle and the 95% count would divide by other lines
            pairs_g = enumerate(zip(oracle_a, oracle_b, strict=False))
            t = next((t for t, (x, y) in pairs_g if x != y), min(len(oracle_a), len(oracle_b)))
            limits_a, limits_b = _oracle_limits(doc_a), _oracle_limits(doc_b)
            if limits_a != limits_b:
                advice = "run both studies with the same --oracle-seconds and --oracle-nodes"
            else:  # a search cut by its time limit depends on the machine's load
                advice = (
                    "the same limits gave other answers, as a time limit can (docs/oracle.md): "
                    "give both studies an --oracle-nodes limit that is reached first, or one "
                    "--oracle-cache"
                )
            fail(
                f"RUN_B{which}: {str(run_b)!r} has another oracle G than {str(run_a)!r} on "
                f"task {t} ({_at(oracle_b, t)} against {_at(oracle_a, t)}; oracle limits "
                f"{limits_b} against {limits_a}): its G/oracle is not paired; {advice}"
            )
        for j, (seen, seen_a) in enumerate(studies):
            if not config_differences(seen, tasks_a):
                fail(
                    f"RUN_A{which}: {str(run_a)!r} adapted to the same unseen tasks as "
                    f"{str(seen_a)!r} (pair {j + 1}); pool pairs of different "
                    "meta-training runs (another --seed)"
                )
        studies.append((tasks_a, run_a))
        pairs.append((doc_a["summary"], doc_b["summary"]))
    try:
        if len(pairs) == 1:
            cmp = compare_adaptations(*pairs[0])
        else:
            cmp = compare_adaptation_groups(pairs)
    except ValueError as err:
        fail(f"RUN_B: {err}")
    from rich.table import Table

    from uavmeta._terminal import table_console

    a, b = cmp["a_init"], cmp["b_init"]
    if len(pairs) > 1:
        unit = f"{cmp['pairs']} pairs of studies pooled, intervals over the pairs"
    else:
        n_units = pairs[0][0]["tasks"] if cmp["interval_unit"] == "task" else pairs[0][0]["seeds"]
        unit = f"intervals over {plural(n_units, cmp['interval_unit'])}"
    t = Table(title=f"{a} (A) against {b} (B): {cmp['curves']} paired curves, {unit}")
    for col in ("quantity", "A", "B", "A - B [95% CI]", "A / B [95% CI]", "A lower"):
        # names wrap rather than end in "..." on a narrow terminal or in a log (80 columns)
        t.add_column(col, justify="left" if col == "quantity" else "right", overflow="fold")
    for name in COMPARED:
        q = cmp[name]
        t.add_row(
            name,
            f"{q['a_mean']:.4f}",
            f"{q['b_mean']:.4f}",
            estimate_text(q["difference_mean"], q["difference_ci95"], "{:.4f}"),
            estimate_text(q["ratio_of_means"], q["ratio_ci95"]),
            f"{q['a_lower']}/{cmp['curves']}",
        )
    console = table_console()
    console.print(t)
    if len(pairs) > 1:
        console.print(f"intervals: {cmp['interval']}")
        per = Table(title="each pair alone (paired intervals over its tasks)")
        per.add_column("pair", justify="right")
        per.add_column("RUN_A", overflow="fold")
        # G is never near zero, so it compares by difference; iteration counts by ratio.
        by_difference = ("final_G", "G_over_oracle")
        for name in COMPARED:
            how = "A - B" if name in by_difference else "A / B"
            per.add_column(f"{name}, {how}", justify="right")
        for k, c in enumerate(cmp["per_pair"]):
            cells = []
            for name in COMPARED:
                q = c[name]
                if name in by_difference:
                    cells.append(estimate_text(q["difference_mean"], q["difference_ci95"]))
                else:
                    cells.append(estimate_text(q["ratio_of_means"], q["ratio_ci95"]))
            per.add_row(str(k + 1), str(runs[2 * k]), *cells)
        console.print(per)
    if as_json:
        print(to_json(cmp))


@bench_app.command("meta")
def bench_meta_cmd(
    quick: Annotated[bool, typer.Option("--quick", help="Fewer meta-iterations.")] = False,
    preset: PresetOpt = "paper",
    overrides: SetOpt = None,
) -> None:
    """Meta-iterations/s at J = 8 (one run), against VD-RL iterations/s of one seed
    measured in the same process; a table, then one JSON line."""
    cfg = load_cfg(preset, [*(overrides or []), "meta.tasks=8"])
    from uavmeta.meta.bench import bench_meta

    bench_meta(cfg, quick=quick)
