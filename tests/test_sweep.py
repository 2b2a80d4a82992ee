"""Sweeps without a Ray cluster: grid validation (one line naming the key, exit 2), cell
expansion, the merged table, skip-on-rerun. The same sweep on a real Ray head is in
test_ray.py."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from _subproc import another_process_holding
from uavmeta.cli import app
from uavmeta.runner import jobs
from uavmeta.runner.jobs import LOCK_FILE
from uavmeta.runner.ray_sweep import (
    SweepError,
    expand_cells,
    grid_path,
    in_process_executor,
    load_grid,
    run_sweep,
)
from uavmeta.runner.tensorboard import read_scalars

TINY_SET = [
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "world.area_radius=3000.0",
]


def _grid(tmp_path, name="grid.yaml", **entries) -> object:
    path = tmp_path / name
    path.write_text(json.dumps(entries))  # JSON is YAML
    return path


def _sweep(args):
    return CliRunner().invoke(app, ["sweep", *map(str, args)])


@pytest.mark.parametrize(
    ("entries", "expected"),
    [
        ({"algorithms": ["vdrl"], "algoritms": 1}, "algoritms: unknown key"),
        ({"algorithms": ["vdrl", "vdlr"]}, "algorithms[1]='vdlr': unknown algorithm"),
        ({"presets": ["paper"]}, "algorithms: required key missing"),
        ({"algorithms": ["vdrl"], "seeds": 0}, "seeds=0: a seed count must be at least 1"),
        ({"algorithms": ["vdrl"], "seeds": [1, 1]}, "seeds=[1, 1]: seeds must be distinct"),
        (
            {"algorithms": ["vdrl"], "seeds": [2**32]},
            "seeds=[4294967296]: seeds must be distinct integers in 0..2**32-1",
        ),
        ({"algorithms": ["vdrl"], "n_drones": [2, "x"]}, "n_drones[1]='x'"),
        (
            {"algorithms": ["vdrl"], "grid": {"world.n_drones": [1, 2]}},
            "grid.world.n_drones: use the top-level key n_drones: instead",
        ),
        ({"algorithms": ["vdrl"], "grid": {"train.actor_lr": []}}, "grid.train.actor_lr: give"),
        (
            {"algorithms": ["vdrl"], "set": TINY_SET, "grid": {"train.actor_lr": [0.1, -1]}},
            "cell vdrl paper N=5 train.actor_lr=-1: train.actor_lr=-1",
        ),
        ({"algorithms": ["vdrl"], "presets": ["nope"]}, "unknown preset 'nope'"),
        ({"algorithms": ["vdrl"], "set": ["world.n_droness=2"]}, "world.n_droness: unknown"),
        # YAML booleans are not numbers (pydantic alone would read them as 1)
        ({"algorithms": ["vdrl"], "iterations": True}, "iterations=true: expected a number"),
        ({"algorithms": ["vdrl"], "seeds": True}, "seeds=true: expected a number"),
        ({"algorithms": ["vdrl"], "seeds": [0, False]}, "seeds[1]=false: expected a number"),
        ({"algorithms": ["vdrl"], "n_drones": [True]}, "n_drones[0]=true: expected a number"),
        # one cell twice would train twice and count its seeds twice in the table
        ({"algorithms": ["vdrl"], "presets": ["paper", "paper"]}, "lists a preset twice"),
        (
            {"algorithms": ["vdrl"], "grid": {"train.actor_lr": [0.1, 0.1]}},
            "grid.train.actor_lr=[0.1, 0.1]: lists a value twice",
        ),
        (
            {"algorithms": ["vdrl"], "grid": {"run.chunk_iterations": [1, 2]}},
            "grid.run.chunk_iterations: run.* fields do not change what a cell trains",
        ),
        (  # two spellings of one value: only the resolved configs tell
            {"algorithms": ["vdrl"], "set": TINY_SET, "grid": {"world.area_radius": [3e3, 3000]}},
            "resolve to the same config",
        ),
    ],
)
def test_bad_grids_exit_2_with_one_line_naming_the_key(tmp_path, entries, expected):
    res = _sweep([_grid(tmp_path, **entries), "--out", tmp_path / "out"])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert expected in lines[0], lines[0]
    assert lines[0].startswith(f"error: {tmp_path / 'grid.yaml'}: "), lines[0]  # the file
    assert not (tmp_path / "out").exists()


def test_a_preset_file_of_a_grid_is_read_from_the_grid_s_folder(tmp_path, monkeypatch):
    (tmp_path / "presets").mkdir()
    (tmp_path / "grids").mkdir()
    (tmp_path / "presets" / "tiny.yaml").write_text("extends: paper\nworld:\n  n_drones: 2\n")
    grid = load_grid(
        _grid(tmp_path / "grids", algorithms=["vdrl"], presets=["../presets/tiny.yaml", "paper"])
    )
    monkeypatch.chdir(tmp_path / "presets")  # not where the grid is: the path still resolves
    cells = expand_cells(grid)
    assert [c.config["world"]["n_drones"] for c in cells] == [2, 5]
    assert [c.label() for c in cells] == ["vdrl tiny N=2", "vdrl paper N=5"]
    assert [c.preset for c in cells] == ["../presets/tiny.yaml", "paper"]  # as the grid says


def test_unreadable_grid_files(tmp_path):
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    (tmp_path / "broken.yaml").write_text("algorithms: [vdrl\n")
    (tmp_path / "twice.yaml").write_text("algorithms: [vdrl]\nseeds: 2\nseeds: 5\n")
    for name, expected in (
        ("missing.yaml", "does not exist"),
        ("list.yaml", "expected a mapping"),
        ("broken.yaml", "not valid YAML"),
        ("twice.yaml", "duplicate key 'seeds' on line 3 \\(first on line 2\\)"),
    ):
        with pytest.raises(SweepError, match=expected):
            load_grid(tmp_path / name)


def test_cells_are_the_product_of_the_axes_and_ids_are_stable(tmp_path):
    grid = load_grid(
        _grid(
            tmp_path,
            algorithms=["vdrl", "greedy"],
            n_drones=[1, 2],
            seeds=[3, 5],
            iterations=7,
            set=TINY_SET,
            grid={"network.actor_hidden": [[8], [8, 8]]},
        )
    )
    cells = expand_cells(grid)
    assert len(cells) == 2 * 2 * 2
    assert len({c.id for c in cells}) == 8
    assert [c.id for c in expand_cells(grid)] == [c.id for c in cells]
    c = cells[1]
    assert c.config["train"]["iterations"] == 7 and c.seeds == (3, 5)
    assert c.config["network"]["actor_hidden"] == [8, 8]
    assert c.label() == "vdrl paper N=1 network.actor_hidden=[8, 8]"
    # the run section never changes results, so it does not change the cell
    more = load_grid(
        _grid(
            tmp_path,
            "g2.yaml",
            algorithms=["vdrl"],
            n_drones=[1],
            seeds=[3, 5],
            iterations=7,
            set=[*TINY_SET, "run.chunk_iterations=3"],
            grid={"network.actor_hidden": [[8]]},
        )
    )
    assert expand_cells(more)[0].id == cells[0].id


def test_sweep_merges_one_row_per_cell_and_seed_and_skips_finished_cells(tmp_path):
    common = {"algorithms": ["greedy"], "seeds": 2, "iterations": 3, "set": TINY_SET}
    out = tmp_path / "sweep"
    tb = tmp_path / "tb"
    first = load_grid(_grid(tmp_path, "a.yaml", n_drones=[1], **common))
    doc = run_sweep(first, out, executor=in_process_executor, log=lambda _: None, tensorboard=tb)
    assert (doc["ran"], doc["skipped"]) == (1, 0)
    stored = {p.name: (p / "cell.json").read_bytes() for p in (out / "cells").iterdir()}
    logged = {p.name: sorted(f.name for f in p.iterdir()) for p in tb.iterdir()}
    assert sorted(logged) == sorted(stored)  # one TensorBoard run per cell, named by its id

    seen = []

    def counting(cells):
        seen.extend(c.n_drones for c in cells)
        yield from in_process_executor(cells)

    both = load_grid(_grid(tmp_path, "b.yaml", n_drones=[1, 2], **common))
    doc = run_sweep(both, out, executor=counting, log=lambda _: None, tensorboard=tb)
    assert seen == [2] and (doc["ran"], doc["skipped"]) == (1, 1)
    for name, data in stored.items():  # the finished cell was not touched (nor its log)
        assert (out / "cells" / name / "cell.json").read_bytes() == data
        assert sorted(f.name for f in (tb / name).iterdir()) == logged[name]
    for cell in (out / "cells").iterdir():  # each cell's log is its table, seed-averaged
        metrics = pd.read_parquet(cell / "metrics.parquet").groupby("iteration").mean()
        scalars = read_scalars(tb / cell.name)
        # train's tags: per-drone columns served_n / v0_n are served/n / v0_parts/n;
        # what greedy does not learn (losses: NaN) is not logged
        tags = [
            c.replace("served_", "served/").replace("v0_", "v0_parts/")
            for c in metrics.columns
            if c not in ("seed", "nonfinite") and metrics[c].notna().any()
        ]
        assert sorted(scalars) == sorted(tags) and "served/0" in tags
        assert [s for s, _ in scalars["G"]] == [1, 2, 3]
        assert [v for _, v in scalars["G"]] == pytest.approx(metrics["G"].to_list(), rel=1e-6)
        assert [v for _, v in scalars["served/0"]] == pytest.approx(
            metrics["served_0"].to_list(), rel=1e-6
        )

    def refuse(cells):
        raise AssertionError(f"nothing should run, got {cells}")

    doc = run_sweep(both, out, executor=refuse, log=lambda _: None)
    assert (doc["ran"], doc["skipped"]) == (0, 2)
    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == 4 and sorted(table["n_drones"].unique()) == [1, 2]
    for col in ("cell", "algo", "seed", "final_G", "convergence_iteration", "wall_s"):
        assert col in table.columns
    assert table["final_G"].between(0, 1).all()
    # greedy on a fixed world: every iteration gives the same G, so first = final
    assert (table["final_G"] - table["first_G"]).abs().max() < 1e-6
    pd.testing.assert_frame_equal(
        pd.read_csv(out / "results.csv")[["seed", "final_G"]],
        table[["seed", "final_G"]],
        check_dtype=False,
    )
    assert (out / "summary.png").stat().st_size > 1000
    assert not [p for p in out.rglob(".*") if p.name != LOCK_FILE]  # no temporary files left
    for cell in (out / "cells").iterdir():  # written whole: no lock is held on a cell
        with open(cell / LOCK_FILE) as f:
            assert jobs._lock_key(f.fileno()) not in jobs._HELD_LOCKS
    # A cell whose table was lost (or cut short) is not finished: it runs again.
    cell = sorted((out / "cells").iterdir())[0]
    (cell / "metrics.parquet").write_bytes((cell / "metrics.parquet").read_bytes()[:100])
    doc = run_sweep(both, out, executor=in_process_executor, log=lambda _: None)
    assert (doc["ran"], doc["skipped"]) == (1, 1)
    assert len(pd.read_parquet(cell / "metrics.parquet")) == 2 * 3  # seeds x iterations


def test_a_tensorboard_path_that_is_a_file_is_refused_before_ray_starts(tmp_path):
    grid = _grid(tmp_path, algorithms=["greedy"], seeds=1, iterations=2, set=TINY_SET)
    (tmp_path / "tb").write_text("not a folder")
    res = _sweep([grid, "--out", tmp_path / "out", "--tensorboard", tmp_path / "tb"])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "--tensorboard" in lines[0] and "is a file" in lines[0], lines
    assert not (tmp_path / "out").exists()


def test_an_out_that_is_a_run_directory_is_refused(tmp_path):
    grid = _grid(tmp_path, algorithms=["greedy"], seeds=1, iterations=2, set=TINY_SET)
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text('{"kind": "train", "status": "complete"}')
    res = _sweep([grid, "--out", run])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --out "), lines
    assert "is a run directory" in lines[0] and str(run) in lines[0], lines
    assert sorted(p.name for p in run.iterdir()) == ["run.json"]


def _unused_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_address_where_nothing_listens_is_refused_at_once(tmp_path):
    grid = _grid(tmp_path, algorithms=["greedy"], seeds=1, iterations=2, set=TINY_SET)
    address = f"127.0.0.1:{_unused_port()}"
    res = _sweep([grid, "--address", address, "--out", tmp_path / "runs" / "out"])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: --address '{address}': "), lines
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("address", ["garbage", "127.0.0.1", "127.0.0.1:abc", ""])
def test_an_address_that_is_not_host_port_is_refused_before_anything_is_written(tmp_path, address):
    grid = _grid(tmp_path, algorithms=["greedy"], seeds=1, iterations=2, set=TINY_SET)
    res = _sweep([grid, "--address", address, "--out", tmp_path / "runs" / "out"])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert lines == [
        f"error: --address {address!r}: expected HOST:PORT of a Ray head "
        "(or ray://HOST:PORT, auto or local)"
    ], lines
    assert not (tmp_path / "runs").exists()


def test_the_cluster_is_named_by_where_it_came_from(monkeypatch):
    from uavmeta.runner.ray_session import resolve_address

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    assert resolve_address(None) == (None, "--address")  # a local instance
    assert resolve_address("h:1") == ("h:1", "--address")
    monkeypatch.setenv("RAY_ADDRESS", "")  # empty: not set
    assert resolve_address(None) == (None, "--address")
    monkeypatch.setenv("RAY_ADDRESS", "h:2")
    assert resolve_address(None) == ("h:2", "RAY_ADDRESS")
    assert resolve_address("h:1") == ("h:1", "--address")  # --address wins


def test_ray_address_names_the_cluster_when_no_address_is_given(tmp_path, monkeypatch):
    # Ray's own variable (set in a Ray Job's entrypoint): joined, not fought with a
    # local instance's num_cpus, and named in the refusal
    grid = _grid(tmp_path, algorithms=["greedy"], seeds=1, iterations=2, set=TINY_SET)
    address = f"127.0.0.1:{_unused_port()}"
    monkeypatch.setenv("RAY_ADDRESS", address)
    res = _sweep([grid, "--out", tmp_path / "runs" / "out"])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: RAY_ADDRESS '{address}': "), lines
    assert not (tmp_path / "runs").exists()


def test_a_stopped_sweep_shuts_its_executor_and_prints_the_command_that_continues(
    tmp_path, monkeypatch
):
    import itertools
    import os
    import signal
    import sys
    import time

    from uavmeta.runner import ray_sweep

    closed = []

    def stopping_executor(address):
        def run(cells):
            try:
                yield from itertools.islice(in_process_executor(cells), 1)
                os.kill(os.getpid(), signal.SIGINT)  # as Ctrl-C while the second runs
                time.sleep(10)
                raise AssertionError("the signal did not stop the sweep")
            finally:
                closed.append(address)  # where ray_session shuts Ray down

        return run

    grid = _grid(
        tmp_path, algorithms=["greedy"], n_drones=[1, 2], seeds=1, iterations=2, set=TINY_SET
    )
    out = tmp_path / "out"
    monkeypatch.setattr(ray_sweep, "ray_executor", stopping_executor)
    # given relative, the grid and --out are named absolute in the hint (trial 29)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", ["uavmeta", "sweep", grid.name, "--out", "out"])
    before = signal.getsignal(signal.SIGINT)
    res = _sweep([grid.name, "--out", "out"])
    assert res.exit_code == 130, res.output
    assert closed == [None]
    last = res.stderr.strip().splitlines()[-1]
    assert last == (
        f"SIGINT: stopped, 1/2 cells finished in {Path('out') / 'cells'}; "
        f"continue with: uavmeta sweep {grid} --out {out}"
    ), last
    assert len(list((out / "cells").iterdir())) == 1
    assert signal.getsignal(signal.SIGINT) is before  # the handler was put back


def test_a_second_sweep_on_the_same_out_is_refused_while_the_first_runs(tmp_path):
    from uavmeta.runner.jobs import RunError

    out = tmp_path / "sweep"
    out.mkdir()
    with another_process_holding(out):
        spec = _grid(tmp_path, algorithms=["greedy"], seeds=1, iterations=2, set=TINY_SET)
        with pytest.raises(RunError, match="in use by another uavmeta process"):
            run_sweep(load_grid(spec), out, executor=in_process_executor, log=lambda _: None)
        assert not (out / "cells").exists()


def test_a_results_row_is_labelled_like_its_cell(tmp_path):
    from uavmeta.runner.ray_sweep import plot_sweep, row_label

    rows = [
        {"cell": f"vdrl-tiny-N2-{lr}", "algo": "vdrl", "preset": "dir/tiny.yaml",
         "n_drones": 2, "train.actor_lr": lr, "seed": s, "iterations": 5, "final_G": 0.5,
         "first_G": 0.1, "convergence_iteration": None, "wall_s": 1.0, "compile_s": 0.5,
         "run_s": 0.5, "seeds_in_task": 2}
        for lr in (0.01, 0.003) for s in (0, 1)
    ]  # fmt: skip
    table = pd.DataFrame(rows)
    labels = {row_label(r, table.columns) for _, r in table.iterrows()}
    assert labels == {"vdrl tiny N=2 train.actor_lr=0.01", "vdrl tiny N=2 train.actor_lr=0.003"}
    plot_sweep(table, tmp_path / "summary.png")  # one drone count: ticks at N only
    assert (tmp_path / "summary.png").stat().st_size > 0


def test_a_diverged_cell_is_kept_marked_and_not_counted_as_converged(tmp_path, monkeypatch):
    # What `uavmeta train` stops as diverged must not enter a sweep's table as a finished
    # cell with a final G and converged seeds.
    from uavmeta.runner import ray_sweep

    monkeypatch.setattr(ray_sweep, "ray_executor", lambda address: in_process_executor)
    grid = _grid(
        tmp_path,
        algorithms=["vdrl", "greedy"],
        n_drones=[2],
        seeds=2,
        iterations=30,
        set=[
            *TINY_SET,
            "train.lr_schedule=constant",
            "train.actor_lr=1e30",
            "train.critic_lr=1e30",
        ],
    )
    out = tmp_path / "sweep"
    res = _sweep([grid, "--out", out])
    assert res.exit_code == 1, res.output
    assert "error: 1 cell(s) diverged (non-finite values" in res.stderr
    assert "diverged: vdrl paper N=2: non-finite values at iteration" in res.stderr
    assert "(2 diverged)" in res.stdout and "n/a (diverged)" in res.stdout
    table = pd.read_parquet(out / "results.parquet")
    bad, good = table[table["algo"] == "vdrl"], table[table["algo"] == "greedy"]
    assert bad["diverged_at"].notna().all() and bad["final_G"].isna().all()
    assert bad["convergence_iteration"].isna().all()
    assert good["diverged_at"].isna().all() and good["final_G"].between(0, 1).all()
    doc = json.loads((out / "sweep.json").read_text())
    assert list(doc["diverged"]) == list(bad["cell"].unique())
    from uavmeta.runner.ray_sweep import sweep_figure

    legend = [t.get_text() for t in sweep_figure(table).axes[0].get_legend().get_texts()]
    assert sorted(legend) == ["greedy", "vdrl (2 of 2 seeds diverged)"]
    # kept: the same command skips it (it would diverge again) and says so again
    again = _sweep([grid, "--out", out])
    assert again.exit_code == 1 and "2 skipped" in again.stdout, again.output
    # a cell written before sweeps marked divergence is marked from its metrics table
    (cell,) = [p for p in (out / "cells").iterdir() if p.name.startswith("vdrl")]
    stored = json.loads((cell / "cell.json").read_text())
    stored["rows"] = [
        {k: v for k, v in r.items() if k != "diverged_at"} | {"final_G": 0.0}
        for r in stored["rows"]
    ]
    (cell / "cell.json").write_text(json.dumps(stored))
    old = _sweep([grid, "--out", out])
    assert old.exit_code == 1 and "error: 1 cell(s) diverged" in old.stderr, old.output
    assert pd.read_parquet(out / "results.parquet").query("algo == 'vdrl'")["final_G"].isna().all()


def test_cells_written_when_yaml_read_1e_3_as_text_join_a_table_of_floats(tmp_path):
    # Before the YAML loader read `1e-3` as a float, a cell's rows held the axis as the
    # string '1e-3'; such a cell (same identity: the resolved config was a float) must
    # not break the results table of a grid that adds cells.
    common = {"algorithms": ["greedy"], "seeds": 1, "iterations": 2, "set": TINY_SET}
    out = tmp_path / "sweep"
    first = load_grid(_grid(tmp_path, "a.yaml", grid={"train.actor_lr": [1e-3]}, **common))
    run_sweep(first, out, executor=in_process_executor, log=lambda _: None)
    (cell,) = (out / "cells").iterdir()
    doc = json.loads((cell / "cell.json").read_text())
    doc["rows"] = [{**r, "train.actor_lr": "1e-3"} for r in doc["rows"]]  # as written then
    (cell / "cell.json").write_text(json.dumps(doc))
    (tmp_path / "b.yaml").write_text(
        "algorithms: [greedy]\nseeds: 1\niterations: 2\n"
        f"set: {json.dumps(TINY_SET)}\ngrid:\n  train.actor_lr: [1e-3, 1e-2]\n"
    )
    doc = run_sweep(load_grid(tmp_path / "b.yaml"), out, executor=in_process_executor, log=print)
    assert (doc["ran"], doc["skipped"]) == (1, 1)
    table = pd.read_parquet(out / "results.parquet")
    assert sorted(table["train.actor_lr"]) == [1e-3, 1e-2]


def test_a_cell_folder_without_cell_json_trains_again_and_a_held_one_fails_alone(tmp_path):
    out = tmp_path / "sweep"
    spec = _grid(
        tmp_path, algorithms=["greedy"], n_drones=[1, 2], seeds=1, iterations=2, set=TINY_SET
    )
    grid = load_grid(spec)
    run_sweep(grid, out, executor=in_process_executor, log=lambda _: None)
    one, two = sorted((out / "cells").iterdir())
    finished = (one / "metrics.parquet").read_bytes()
    (one / "cell.json").unlink()  # an unfinished cell folder of this sweep
    doc = run_sweep(grid, out, executor=in_process_executor, log=lambda _: None)
    assert (doc["ran"], doc["skipped"], doc["failed"]) == (1, 1, {})
    assert (one / "cell.json").is_file() and (one / "metrics.parquet").read_bytes() == finished

    (one / "cell.json").unlink()
    (two / "cell.json").unlink()
    lines = []
    with another_process_holding(one):  # not this sweep's to replace: that cell fails
        doc = run_sweep(grid, out, executor=in_process_executor, log=lines.append)
    assert doc["ran"] == 1 and list(doc["failed"]) == [one.name], doc
    assert any("failed" in line and "in use by another uavmeta process" in line for line in lines)
    assert (two / "cell.json").is_file() and not (one / "cell.json").exists()
    assert len(pd.read_parquet(out / "results.parquet")) == 1


def test_the_command_validates_the_grid_s_cells_once(tmp_path, monkeypatch):
    # a grid of thousands of cells takes tens of seconds to expand: not twice
    from uavmeta.runner import ray_sweep

    spec = _grid(tmp_path, algorithms=["greedy"], seeds=1, iterations=2, set=TINY_SET)
    out = tmp_path / "sweep"
    run_sweep(load_grid(spec), out, executor=in_process_executor, log=lambda _: None)
    calls = []
    real = ray_sweep.expand_cells
    monkeypatch.setattr(ray_sweep, "expand_cells", lambda g: calls.append(1) or real(g))
    res = _sweep([spec, "--out", out])  # every cell done: Ray is not started
    assert res.exit_code == 0, res.output
    assert len(calls) == 1


def test_a_yaml_date_on_an_axis_is_refused_in_one_line(tmp_path):
    # YAML reads 2020-01-01 as a date, which JSON cannot write: a traceback once
    grid = tmp_path / "grid.yaml"
    grid.write_text("algorithms: [greedy]\ngrid:\n  world.speed: [2020-01-01, 3]\n")
    res = _sweep([grid, "--out", tmp_path / "out"])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert (
        len(lines) == 1 and "world.speed='2020-01-01': Input should be a valid number" in lines[0]
    )
    assert not (tmp_path / "out").exists()


def test_a_bundled_grid_is_found_by_name_and_a_wrong_name_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # not the checkout: the name must not be a relative path
    grid = load_grid("tiny")
    assert grid == load_grid(grid_path("tiny")) and grid_path("tiny").name == "tiny.yaml"
    with pytest.raises(
        SweepError, match=r"'tny' is neither a file nor a bundled grid \(bundled: tiny"
    ):
        load_grid("tny")
    # A file of that name, or a path, is read as a file.
    (tmp_path / "tiny").write_text(json.dumps({"algorithms": ["greedy"]}))
    assert load_grid("tiny").algorithms == ["greedy"]
    with pytest.raises(SweepError, match="does not exist"):
        load_grid("sub/tiny")
    res = _sweep(["tny", "--out", tmp_path / "sw"])
    assert res.exit_code == 2 and "bundled grid" in res.stderr and not (tmp_path / "sw").exists()
    # An empty --out would be the working directory, which the sweep would fill.
    res = _sweep(["tiny", "--out", ""])
    assert res.exit_code == 2 and "error: --out: '' is empty" in res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny"]
