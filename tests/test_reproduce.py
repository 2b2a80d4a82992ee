"""`uavmeta reproduce`: figure names, a figure end to end in a tiny world, parts skipped
on a rerun and refused when they do not match, resume, the report's rows and rule."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import scipy.stats
from typer.testing import CliRunner

from uavmeta.cli import app
from uavmeta.reproduce import QUICK, PartError, reproduce
from uavmeta.reproduce.names import FIGURE_LABELS
from uavmeta.reproduce.report import Claim, claims, render
from uavmeta.reproduce.stats import (
    clustered_gain,
    clustered_quadratic,
    clustered_slope,
    clustered_speedup,
    convergence_interval,
    interval,
    paired_gain,
    paired_speedup,
    share_interval,
)
from uavmeta.stats import ratio_of_means_ci95

TINY = dataclasses.replace(
    QUICK,
    name="tiny",
    world=(
        "world.n_drones=2",
        "world.n_clusters=3",
        "world.users_per_cluster=4",
        "world.max_steps=3",
    ),
    iterations=20,
    chunk=10,
)
"""A budget smaller than --quick: one 2-drone VD-RL run of 20 iterations."""


def test_figure_names_match_the_figure_functions():
    from uavmeta.reproduce import FIGURES

    assert list(FIGURES) == list(FIGURE_LABELS)
    assert len(FIGURES) == 8


def test_unknown_figure_is_one_line_exit_2_listing_the_names(tmp_path):
    res = CliRunner().invoke(app, ["reproduce", "fig9", "--out", str(tmp_path / "r")])
    assert res.exit_code == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1
    assert lines[0].startswith("error: FIGURE: unknown figure 'fig9'")
    for name in [*FIGURE_LABELS, "all"]:
        assert name in lines[0]
    assert not (tmp_path / "r").exists()


def test_bad_seeds_and_out_file_are_refused(tmp_path):
    res = CliRunner().invoke(app, ["reproduce", "convergence", "--seeds", "0"])
    assert res.exit_code == 2 and "--seeds" in res.stderr
    f = tmp_path / "file"
    f.write_text("x")
    res = CliRunner().invoke(app, ["reproduce", "convergence", "--out", str(f)])
    assert res.exit_code == 2 and "--out" in res.stderr
    res = CliRunner().invoke(app, ["reproduce", "all", "--jobs", "3", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--jobs: must be 1 or 2, got 3" in res.stderr


def test_an_out_that_cannot_be_a_folder_is_one_line_exit_2(tmp_path, monkeypatch):
    # Under a file, where nothing can be created, or empty (which as a path is ".", the
    # working directory): one `error: --out ...` line, no traceback, nothing written.
    f = tmp_path / "file"
    f.write_text("x")
    monkeypatch.chdir(tmp_path)
    for value, says in [
        (str(f / "sub"), f"--out {str(f / 'sub')!r}: {str(f)!r} is a file, not a directory"),
        ("/proc/nope", "--out '/proc/nope': cannot write in directory '/proc'"),
        ("", "--out: '' is empty; name a folder"),
    ]:
        res = CliRunner().invoke(app, ["reproduce", "convergence", "--quick", "--out", value])
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert res.exit_code == 2 and len(lines) == 1, res.stderr
        assert lines[0].startswith(f"error: {says}"), lines
    # More seeds than memory holds: refused up front, as train refuses them (trial 22).
    res = CliRunner().invoke(
        app, ["reproduce", "convergence", "--out", "big", "--seeds", "10000000000000"]
    )
    assert res.exit_code == 2 and res.stderr.startswith(
        "error: memory: vdrl on 10000000000000 seed(s)"
    )
    # --resume of a folder that is not there (a typo) would start the whole budget.
    res = CliRunner().invoke(app, ["reproduce", "convergence", "--out", "nope", "--resume"])
    assert (
        res.exit_code == 2
        and "error: --out: 'nope' does not exist; nothing to resume" in res.stderr
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """value-decomposition and service-over-time in a tiny world (they share one part)."""
    out = tmp_path_factory.mktemp("repro")
    doc = reproduce(["value-decomposition", "service-over-time"], out, budget=TINY, progress=False)
    return out, doc


def test_figure_end_to_end_writes_png_csv_json(tiny_run):
    out, doc = tiny_run
    assert doc["ran"] == ["vdrl-N2"]  # one part, shared by both figures
    for name in ("value-decomposition", "service-over-time"):
        png = (out / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / f"{name}.pdf").read_bytes()[:5] == b"%PDF-"  # vector, for a paper
        summary = json.loads((out / f"{name}.json").read_text())
        assert summary["figure"] == name and summary["parts"] == ["vdrl-N2"]
        assert summary["budget"] == "tiny"
    vd = pd.read_csv(out / "value-decomposition.csv")
    assert list(vd.columns) == [
        "seed",
        "iteration",
        "G",
        "v0",
        "v0_0",
        "v0_1",
        "served_0",
        "served_1",
    ]
    assert len(vd) == 2 * 20 and sorted(vd.seed.unique()) == [0, 1]
    # V(S_0) is the sum of the drones' values, and the drones' shares sum to G
    assert np.allclose(vd.v0, vd.v0_0 + vd.v0_1, atol=1e-5)
    assert np.allclose(vd.G, vd.served_0 + vd.served_1, atol=1e-5)
    st = pd.read_csv(out / "service-over-time.csv")
    assert list(st.columns) == ["seed", "drone", "time_s", "served_share"]
    # cumulative shares never decrease over time and start at 0
    for _, g in st.groupby(["seed", "drone"]):
        share = g.sort_values("time_s").served_share.to_numpy()
        assert share[0] == 0 and np.all(np.diff(share) >= -1e-7)
    summary = json.loads((out / "service-over-time.json").read_text())
    team = st[st.time_s == st.time_s.max()].groupby("seed").served_share.sum()
    assert math.isclose(summary["team_G"]["mean"], float(team.mean()), rel_tol=1e-6)
    # Shares of users lie in [0, 1], and so do their intervals (2 seeds: t = 12.7).
    vds = json.loads((out / "value-decomposition.json").read_text())
    shares = [summary["team_G"], *summary["final_share"].values(), vds["final_G"]]
    for iv in [*shares, *vds["final_served"].values()]:
        assert 0.0 <= iv["ci95"][0] <= iv["mean"] <= iv["ci95"][1] <= 1.0, iv


def test_the_oracle_part_stops_at_its_node_limit_not_at_the_clock(tmp_path):
    """The budget's oracle ends by proof or by its node limit, so the oracle line of a
    figure is the same on any machine; the part records both limits."""
    from uavmeta.reproduce import FULL
    from uavmeta.reproduce.parts import Store
    from uavmeta.reproduce.recipes import Context, oracle_of_seeds

    for b in (QUICK, FULL):  # the node limit is what binds, with room to spare
        assert b.oracle_nodes > 0 and b.sweep_oracle_nodes > 0
        assert b.oracle_seconds >= 10 * b.oracle_nodes / 100_000  # >= 10x at 100k plans/s
    # The paper's world with 3 drones: no search proves its optimum within 300 nodes (the
    # anytime search scores its first 2048 plans whatever the limit).
    budget = dataclasses.replace(TINY, world=(), oracle_nodes=300)
    ctx = Context(Store(tmp_path, progress=False), budget, (0,))
    rows = oracle_of_seeds(ctx, 3)
    assert [r["stopped_by"] for r in rows] == ["nodes"]
    ident = json.loads((tmp_path / "parts" / "oracle-N3" / "part.json").read_text())
    assert ident["identity"]["node_limit"] == 300
    assert ident["identity"]["time_limit"] == budget.oracle_seconds


def test_rerun_trains_nothing_and_leaves_parts_unchanged(tiny_run):
    out, _ = tiny_run
    part = out / "parts" / "vdrl-N2"
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in part.iterdir()}
    pdf = (out / "value-decomposition.pdf").read_bytes()
    doc = reproduce(["value-decomposition"], out, budget=TINY, progress=False)
    assert doc["ran"] == [] and doc["loaded"] == ["vdrl-N2"]
    after = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in part.iterdir()}
    assert after == before
    # drawn again from the same part: the same PDF, byte for byte (no creation date)
    assert (out / "value-decomposition.pdf").read_bytes() == pdf


def _files(folder: Path) -> dict:
    """Every file under `folder` -> (mtime, bytes): to see that nothing was written."""
    return {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in folder.rglob("*") if p.is_file()}


def test_part_of_another_budget_is_refused_before_any_work(tiny_run):
    out, _ = tiny_run
    before = _files(out)
    other = dataclasses.replace(TINY, iterations=30)
    with pytest.raises(PartError, match=r"made with another configuration") as err:
        reproduce(["value-decomposition"], out, budget=other, progress=False)
    # the folder's record names the budget field, with both values
    assert "(budget 'tiny' differs in iterations: 20 then, 30 now)" in str(err.value)
    assert _files(out) == before


def test_the_part_check_still_names_a_config_field(tmp_path, tiny_run):
    # A part that matches the folder's record but not the recipe (copied in by hand, say)
    # is still refused by the part's own check, naming the config field.
    import shutil

    out = tmp_path / "r"
    shutil.copytree(tiny_run[0] / "parts", out / "parts")
    other = dataclasses.replace(TINY, iterations=30)
    (out / "parts" / "reproduce.json").write_text(
        json.dumps({"budget": dataclasses.asdict(other), "seeds": [0, 1]})
    )
    with pytest.raises(PartError, match=r"vdrl-N2: made with another configuration") as err:
        reproduce(["value-decomposition"], out, budget=other, progress=False)
    assert "(train.iterations differs: 20 then, 30 now)" in str(err.value)  # both values


def test_a_part_whose_config_was_edited_is_refused_naming_the_edit(tmp_path, tiny_run):
    # The figure would otherwise be drawn from a run that config.yaml misdescribes.
    import shutil

    out = tmp_path / "r"
    shutil.copytree(tiny_run[0], out)
    config = out / "parts" / "vdrl-N2" / "config.yaml"
    text = config.read_text()
    config.write_text(text.replace("speed: 30.0\n", "speed: 20.0\n", 1))
    assert config.read_text() != text
    before = _files(out)
    with pytest.raises(PartError, match=r"part vdrl-N2 cannot be used: .*has changed since") as err:
        reproduce(["value-decomposition"], out, budget=TINY, progress=False)
    assert "unreadable" not in str(err.value)  # the part is readable: it was edited
    assert _files(out) == before


def test_another_budget_or_seeds_in_the_same_out_is_refused_up_front(tmp_path):
    """Part names carry only the drone count (N2 quick, N5 full): the folder's record is
    what refuses the full budget in a --quick folder, and another --seeds, before any
    work, with one line in the command line's words."""
    from uavmeta.reproduce.parts import check_folder

    out = tmp_path / "r"
    check_folder(out, QUICK, range(2))  # what `reproduce ... --quick` writes first
    record = out / "parts" / "reproduce.json"
    assert json.loads(record.read_text())["budget"]["name"] == "quick"
    # stopped before any part began: nothing to keep apart, the new choice is taken
    check_folder(out, QUICK, range(3))
    assert json.loads(record.read_text())["seeds"] == [0, 1, 2]
    check_folder(out, QUICK, range(2))
    (out / "parts" / "vdrl-N2").mkdir()  # a part begun: from now on the record holds
    (out / "parts" / "vdrl-N2" / "run.json").write_text("{}")
    before = _files(out)
    for args, says in [
        ([], "budget differs: --quick then, the full budget now"),
        (["--quick", "--seeds", "3"], "--seeds differs: 2 then, 3 now"),
        (["--seeds", "3"], "budget differs: --quick then, the full budget now; --seeds"),
    ]:
        res = CliRunner().invoke(app, ["reproduce", "convergence", *args, "--out", str(out)])
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert res.exit_code == 2 and len(lines) == 1, res.stderr
        assert lines[0].startswith(f"error: --out {str(out)!r}: made with another configuration")
        assert says in lines[0] and "unseen_tasks" not in lines[0]
        assert _files(out) == before  # nothing written, the record included


def test_a_folder_of_the_previous_version_is_judged_by_its_parts(tmp_path, tiny_run):
    # No record (written by an older uavmeta): its parts' world and seeds and its figures'
    # budget decide; a folder that agrees is used and gets the record.
    import shutil

    from uavmeta.reproduce.parts import check_folder

    src, _ = tiny_run
    out = tmp_path / "r"
    shutil.copytree(src, out)
    (out / "parts" / "reproduce.json").unlink()
    before = _files(out)
    with pytest.raises(PartError, match=r"--seeds differs: 2 then, 3 now"):
        check_folder(out, TINY, range(3))
    with pytest.raises(PartError, match=r"budget differs: budget 'tiny' then, --quick now"):
        check_folder(out, QUICK, range(2))  # the figures' JSON say which budget
    for f in out.glob("*.json"):
        f.unlink()
    before = _files(out)
    with pytest.raises(PartError, match=r"budget differs: another world then, --quick now"):
        check_folder(out, QUICK, range(2))  # the parts' world is neither budget's
    assert _files(out) == before
    doc = reproduce(["value-decomposition"], out, budget=TINY, progress=False)
    assert doc["ran"] == [] and doc["loaded"] == ["vdrl-N2"]
    assert json.loads((out / "parts" / "reproduce.json").read_text())["seeds"] == [0, 1]


def test_interrupted_part_needs_resume_and_resume_finishes_it(tmp_path, tiny_run):
    import shutil

    src, _ = tiny_run
    out = tmp_path / "r"
    shutil.copytree(src / "parts", out / "parts")
    run_json = out / "parts" / "vdrl-N2" / "run.json"
    doc = json.loads(run_json.read_text())
    run_json.write_text(json.dumps({**doc, "status": "interrupted"}))
    with pytest.raises(PartError, match="interrupted.*--resume"):
        reproduce(["value-decomposition"], out, budget=TINY, progress=False)
    res = reproduce(["value-decomposition"], out, budget=TINY, resume=True, progress=False)
    assert res["ran"] == ["vdrl-N2"]
    assert json.loads(run_json.read_text())["status"] == "complete"
    a = pd.read_csv(out / "value-decomposition.csv")
    b = pd.read_csv(src / "value-decomposition.csv")
    pd.testing.assert_frame_equal(a, b)


def _dying_worker(monkeypatch, script: str, *args: str) -> None:
    """Make `reproduce._Worker` start ``python -c script args`` instead of the worker."""
    real = subprocess.Popen

    def popen(argv, **kw):
        return real([sys.executable, "-c", script, *args], **kw)

    monkeypatch.setattr(subprocess, "Popen", popen)


_KILLED_ON = (
    "import json, os, shutil, signal, sys\n"
    "src, dst = sys.argv[1:3]\n"
    "if src != '-':\n"  # leave the part as SIGKILL does: run.json says running
    "    shutil.copytree(src, dst)\n"
    "    doc = json.load(open(dst + '/run.json'))\n"
    "    json.dump({**doc, 'status': 'running'}, open(dst + '/run.json', 'w'))\n"
    "os.kill(os.getpid(), signal.SIGKILL)\n"
)


def test_a_killed_second_process_leaves_its_running_part_to_be_resumed(
    tmp_path, tiny_run, monkeypatch, capsys
):
    """The second process (jobs=2) dies by SIGKILL in the middle of vdrl-N2: the first
    says it computes the parts here, and does, resuming vdrl-N2 as --resume would."""
    from uavmeta.reproduce import _Worker
    from uavmeta.reproduce.figures import FIGURES, write_figure
    from uavmeta.reproduce.parts import Store
    from uavmeta.reproduce.recipes import Context

    src, _ = tiny_run
    out = tmp_path / "r"
    (out / "parts").mkdir(parents=True)
    part = out / "parts" / "vdrl-N2"
    _dying_worker(monkeypatch, _KILLED_ON, str(src / "parts" / "vdrl-N2"), str(part))
    worker = _Worker(["value-decomposition"], out, TINY, (0, 1), False, False, "uavmeta")
    store = Store(out, progress=False)
    worker.join(store)
    err = capsys.readouterr().err
    assert "exit code -9" in err and "computed here (resuming vdrl-N2 from" in err
    result = FIGURES["value-decomposition"][1](Context(store, TINY, (0, 1)))
    assert store.ran == ["vdrl-N2"]
    assert json.loads((part / "run.json").read_text())["status"] == "complete"
    write_figure(out, result)
    a = pd.read_csv(out / "value-decomposition.csv")
    pd.testing.assert_frame_equal(a, pd.read_csv(src / "value-decomposition.csv"))


def test_a_part_unfinished_before_the_second_process_started_still_needs_resume(
    tmp_path, tiny_run, monkeypatch
):
    import shutil

    from uavmeta.reproduce import _Worker
    from uavmeta.reproduce.figures import FIGURES
    from uavmeta.reproduce.parts import Store
    from uavmeta.reproduce.recipes import Context

    src, _ = tiny_run
    out = tmp_path / "r"
    part = out / "parts" / "vdrl-N2"
    shutil.copytree(src / "parts" / "vdrl-N2", part)
    doc = json.loads((part / "run.json").read_text())
    (part / "run.json").write_text(json.dumps({**doc, "status": "running"}))
    _dying_worker(monkeypatch, _KILLED_ON, "-", "-")
    worker = _Worker(["value-decomposition"], out, TINY, (0, 1), False, False, "uavmeta")
    store = Store(out, progress=False)
    worker.join(store)
    with pytest.raises(PartError, match="interrupted.*--resume"):
        FIGURES["value-decomposition"][1](Context(store, TINY, (0, 1)))


def test_a_part_another_process_is_computing_is_neither_deleted_nor_computed_twice(tmp_path):
    """A second reproduce into the same --out deleted the first one's temporary folder
    as a stopped process's, so the first died with a traceback (trial 32). Now the
    second is refused while the first holds its part, and a part that another process
    put in place meanwhile is used, not a traceback."""
    import shutil
    import subprocess
    import sys

    from uavmeta.reproduce.parts import PartError, Store

    out = tmp_path / "r"
    go = tmp_path / "go"
    code = (
        "import os, pathlib, time\n"
        "from uavmeta.reproduce.parts import Store\n"
        "def fn(folder):\n"
        "    print('computing', flush=True)\n"
        f"    while not os.path.exists({str(go)!r}): time.sleep(0.01)\n"
        "    (folder / 'data.csv').write_text('a\\n1\\n')\n"
        f"Store(pathlib.Path({str(out)!r}), progress=False).compute('x-N2', {{'k': 1}}, fn)\n"
        "print('done', flush=True)\n"
    )
    first = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert first.stdout.readline().strip() == "computing"
        store = Store(out, progress=False)
        with pytest.raises(PartError, match="x-N2: being computed by another process"):
            store.compute("x-N2", {"k": 1}, lambda folder: None)
    finally:
        go.touch()
        rest, _ = first.communicate(timeout=60)
    assert first.returncode == 0 and rest.strip() == "done"
    part = out / "parts" / "x-N2"
    assert sorted(p.name for p in part.iterdir()) == ["data.csv", "part.json"]
    assert sorted(p.name for p in (out / "parts").iterdir()) == ["x-N2"]

    def made_meanwhile(folder):  # as if another process finished the same part first
        (folder / "data.csv").write_text("mine")
        shutil.copytree(part, out / "parts" / "y-N2")
        (out / "parts" / "y-N2" / "data.csv").write_text("theirs")

    assert store.compute("y-N2", {"k": 1}, made_meanwhile) == out / "parts" / "y-N2"
    assert (out / "parts" / "y-N2" / "data.csv").read_text() == "theirs"
    assert sorted(p.name for p in (out / "parts").iterdir()) == ["x-N2", "y-N2"]


# ------------------------------------------------------------------------- statistics


def test_interval_and_paired_comparisons():
    iv = interval([1.0, 2.0, 3.0, float("nan")])
    # mean 2, sd 1, t_{0.975, 2} = 4.303: half-width 4.303 / sqrt(3) = 2.484
    assert iv["n"] == 3 and iv["mean"] == 2.0
    assert math.isclose(iv["ci95"][1] - 2.0, 4.302653 / math.sqrt(3), rel_tol=1e-5)
    # A share's interval is clipped to [0, 1]; the mean is not moved.
    # A convergence iteration is at least the rule's window, 50: two runs at 50 and 130
    # of 200 give [50, 200], not an interval reaching to 0 (trial 35).
    assert convergence_interval([50, 130], 200)["ci95"] == [50.0, 200.0]
    assert convergence_interval([20, 30], 30)["ci95"][0] == 30.0  # min(window, I)
    sh = share_interval([0.0, 0.05, 0.9])
    assert sh["ci95"] == [0.0, 1.0] and math.isclose(sh["mean"], 0.95 / 3)
    assert interval([0.0, 0.05, 0.9])["ci95"][0] < 0
    g = paired_gain([1.5, 2.0], [1.0, 1.0])  # 3.5 / 2 - 1
    assert math.isclose(g["mean"], 0.75)
    # Gains too are ratios of the means, not the per-unit ratios' mean (here 1.0, led by
    # the unit where b is small), and a unit with b = 0 is not dropped (trial 35).
    assert math.isclose(paired_gain([0.3, 0.8], [0.1, 0.8])["mean"], 1.1 / 0.9 - 1)
    assert paired_gain([0.5, 0.5], [0.0, 0.25])["n"] == 2
    sp = paired_speedup([50, 100], [100, 100])  # 1 - 150 / 200
    assert math.isclose(sp["mean"], 0.25) and sp["n"] == 2
    # The ratio of the means, as "x% fewer iterations" states, not the per-unit ratios'
    # mean (here -1.3, led by the unit where b converged within 2 iterations).
    sp = paired_speedup([10, 400, 300, 350, 450, 500], [2, 420, 320, 380, 430, 480])
    assert math.isclose(sp["mean"], 1 - 2010 / 2032)
    assert sp["ci95"][0] < sp["mean"] < sp["ci95"][1]
    # Two units that vary this much give no interval (Fieller's set is unbounded), where
    # a bootstrap claimed one from the 3 resamples two units have.
    sp = paired_speedup([100, 200], [300, 250])
    assert all(math.isnan(v) for v in sp["ci95"]) and math.isclose(sp["mean"], 1 - 300 / 550)


def test_the_per_task_trends_recover_known_trends():
    x = np.tile(np.arange(1, 7), 4).astype(float)  # 4 tasks, N = 1..6 each
    tasks = np.repeat(np.arange(4), 6)
    rng = np.random.default_rng(0)
    s = clustered_slope(x, 100 + 30 * x + rng.normal(0, 1, x.size), tasks)
    assert s["n"] == 4 and 29 < s["mean"] < 31 and s["ci95"][0] < s["mean"] < s["ci95"][1]
    q = clustered_quadratic(x, 1 - np.exp(-x / 2) + rng.normal(0, 0.001, x.size), tasks)
    assert q["ci95"][1] < 0  # concave: growth slows down
    assert clustered_slope([1.0, 1.0, 1.0], [1.0, 2.0, 3.0], [0, 0, 0])["n"] == 0  # one x


# ------------------------------------------------------------------------------ report


def _iv(mean, lo, hi, n=10):
    return {"mean": mean, "ci95": [lo, hi], "n": n}


def _fake_summaries():
    """Summaries with the keys the report reads; every interval 0.1 [0.05, 0.15]."""
    x = _iv(0.1, 0.05, 0.15)
    algo = {"final_G": x, "G_over_oracle": x, "convergence_iteration": x, "converged": 10}
    trend = {"slope": x, "quadratic": x}
    inits = ("meta", "pre", "random", "iac")
    return {
        "convergence": {
            "seeds": list(range(10)),
            "drones": 5,
            "iterations": 1500,
            "oracle_G": x,
            "algorithms": {"vdrl": algo, "iac": algo},
            "vdrl_over_iac": _iv(0.5, 0.4, 0.6),  # the paper's 53.2% inside
            "as_written_over_iac": _iv(-0.5, -0.6, -0.4),
            "vdrl_faster_than_qmix": x,
            "vdrl_faster_than_iac": x,
        },
        "meta-convergence": {
            "iterations": 600,
            "inits": {k: algo for k in inits},
            "meta_faster_than_random": x,
            "meta_faster_than_pre": x,
            "meta_over_random": x,
            "meta_over_pre": x,
            "meta_over_iac": x,
        },
        "iterations-vs-drones": {
            "trend": {k: trend for k in inits},
            "iac_minus_vdrl_slope": x,
            "original_minus_meta_slope": x,
            "pre_faster_than_original": x,
        },
        "service-vs-drones": {
            "trend": {k: trend for k in inits},
            "meta_over_random": x,
            "meta_over_pre": x,
            "meta_over_iac": {"mean": None, "ci95": [None, None], "n": 0},  # NaN in JSON
        },
        "value-within-iterations": {"V2_minus_V1_s0": x},
    }


def test_report_has_one_row_per_claim_with_the_agreement_rule():
    s = _fake_summaries()
    abl = {
        "rows": {"A": {"description": "IAC", "final_G": _iv(0.6, 0.5, 0.7)}},
        "steps": [{"change": "total", "after": "D", "before": "A", **_iv(0.1, 0.0, 0.2)}],
    }
    text = render(s, abl, command="uavmeta reproduce all", budget=QUICK, wall_s=60, parts_s=50)
    cl = claims(s)
    for needle in ("53.2%", "30.6%", "1300", "700", "53.8%", "36.4%", "5.6%", "9.2%"):
        assert any(needle in c.text for c in cl), needle
    assert any("meta3" in c.text for c in cl) and any("meta4" in c.text for c in cl)
    assert any("as the paper writes it" in c.text for c in cl)
    table = [ln for ln in text.splitlines() if ln.startswith("| ") and "](./" in ln]
    assert len(table) == len(cl)
    for c in cl:
        assert any(ln.startswith(f"| {c.text} |") for ln in table), c.text
    rows = {c.text: c for c in cl}
    assert "10/10 converged, the others count as 1500" in text
    gain = rows["VD-RL: +53.2% service over IAC"]
    assert gain.value_agrees() == "yes" and gain.direction_agrees() == "yes"
    written = rows[next(t for t in rows if "as the paper writes it" in t)]
    assert written.value_agrees() == "no" and written.direction_agrees() == "no"
    assert rows["meta4 (all N): meta-trained +53.2% service over IAC"].value_agrees() == (
        "no (no interval)"
    )
    # a number JSON wrote as null reads n/a in the table, as everywhere else, not "nan"
    no_number = next(ln for ln in table if ln.startswith("| meta4 (all N): meta-trained +53.2%"))
    assert "n/a (no interval) (n=0)" in no_number and "nan" not in text
    equal = next(c for c in cl if c.text.startswith("meta2: the meta-trained VD-RL's service"))
    assert equal.value_agrees() == "no"
    assert "value agrees" in text and "inside our 95% confidence interval" in text
    assert "G / oracle" in text and "split into its causes" in text
    for name in FIGURE_LABELS:
        assert f"![{name}](./{name}.png)" in text


def test_a_value_inside_an_interval_that_also_holds_zero_is_inconclusive():
    # "53.8% faster" against +4.6% [-87.1%, +53.9%]: the interval cannot tell the
    # paper's effect from none, so it does not count as agreeing
    wide = Claim("faster", "f", 0.538, _iv(0.046, -0.871, 0.539), "%", +1)
    assert wide.value_agrees() == "inconclusive" and wide.direction_agrees() == "no"
    narrow = Claim("faster", "f", 0.538, _iv(0.5, 0.3, 0.6), "%", +1)
    assert narrow.value_agrees() == "yes"
    no_effect = Claim("equal", "f", 0.0, _iv(-0.018, -0.069, 0.034), "%", None)
    assert no_effect.value_agrees() == "yes"  # the paper claims no effect: 0 is its value


def test_claim_rule_on_a_decreasing_trend():
    c = Claim("concave", "f", None, _iv(-0.1, -0.2, -0.01), "x", -1)
    assert c.value_agrees() == "n/a" and c.direction_agrees() == "yes"
    c = Claim("concave", "f", None, _iv(-0.1, -0.2, 0.01), "x", -1)
    assert c.direction_agrees() == "no"


def _sweep_table(n_tasks=3, ns=(1, 2, 3, 4)):
    """A `drone_sweep`-shaped table: every learner on the same tasks for every N, with a
    task effect shared across N (what makes the rows of one task dependent)."""
    rng = np.random.default_rng(1)
    task_effect = rng.normal(0, 0.2, n_tasks)
    rows = []
    for algo, base in (("meta", 0.6), ("pre", 0.5), ("random", 0.55), ("iac", 0.4)):
        for n in ns:
            for t in range(n_tasks):
                g = base + 0.02 * n + (task_effect[t] if algo == "meta" else 0.0)
                g += rng.normal(0, 0.01)
                conv = 100.0 if algo == "random" else float(20 * n + 10 * t)
                rows.append(
                    {
                        "algo": algo,
                        "n_drones": n,
                        "task": t,
                        "convergence_iteration": conv,
                        "converged": conv < 100,
                        "final_G": g,
                    }
                )
    return pd.DataFrame(rows)


def test_clustered_statistics_have_the_group_as_the_unit():
    # 3 tasks x 4 N: the per-task mean gain, then a t-interval over the 3 tasks
    tasks = np.repeat(np.arange(3), 4)
    ns = np.tile(np.arange(1, 5), 3).astype(float)
    b = np.ones(12)
    a = 1.0 + np.array([0.5, 0.0, -0.2])[tasks] + 0.01 * ns
    g = clustered_gain(a, b, tasks)
    per_task = (a / b - 1).reshape(3, 4).mean(1)
    half = scipy.stats.t.ppf(0.975, 2) * per_task.std(ddof=1) / math.sqrt(3)
    assert g["n"] == 3 and math.isclose(g["mean"], paired_gain(a, b)["mean"])
    assert np.allclose(g["ci95"], [per_task.mean() - half, per_task.mean() + half])
    assert paired_gain(a, b)["n"] == 12  # the pooled rows: what the sweep used to count
    # slope: one fit per task (all with slope 2 here, offsets differ): mean = pooled slope
    y = 2.0 * ns + np.array([0.0, 50.0, 100.0])[tasks]
    s = clustered_slope(ns, y, tasks)
    assert s["n"] == 3 and math.isclose(s["mean"], scipy.stats.linregress(ns, y).slope)
    assert np.allclose(s["ci95"], [2.0, 2.0])
    q = clustered_quadratic(ns, -(ns**2) + tasks, tasks)
    assert q["n"] == 3 and math.isclose(q["mean"], -1.0)
    # speed-up: the ratio of the pooled means, resampling whole tasks (n = tasks)
    it_a, it_b = 10.0 * ns + tasks, 20.0 * ns + tasks
    sp = clustered_speedup(it_a, it_b, tasks)
    assert sp["n"] == 3 and math.isclose(sp["mean"], 1 - it_a.mean() / it_b.mean())
    # A row with b = 0 counts in its task's means like any other (task 0: a 1.2, b 0.5);
    # a row with a NaN is left out of both of its task's means.
    zero_row = clustered_gain([1.4, 1.0, 1.5, 1.5], [1.0, 0.0, 1.0, 1.0], [0, 0, 1, 1])
    assert zero_row["n"] == 2 and math.isclose(zero_row["mean"], (1.2 + 1.5) / 1.5 - 1)
    nan_row = clustered_gain([1.4, 1.0, 1.5, 1.5], [1.0, math.nan, 1.0, 1.0], [0, 0, 1, 1])
    assert math.isclose(nan_row["mean"], (1.4 + 1.5) / 2.0 - 1)


def test_sweep_comparisons_over_every_n_count_tasks_and_match_the_auditor():
    from uavmeta.reproduce.figures import _iterations_summary, _service_summary

    data = _sweep_table()
    sv, _ = _service_summary(data)
    it, _ = _iterations_summary(data, 100)
    for d in (sv["meta_over_iac"], sv["trend"]["meta"]["slope"], it["iac_minus_vdrl_slope"]):
        assert d["n"] == 3  # tasks, not the 12 (N, task) rows
    assert it["pre_faster_than_original"]["n"] == 3
    # each task's means over N, then the gain of the means over the 3 tasks
    a = data[data.algo == "meta"].set_index(["n_drones", "task"]).final_G
    c = data[data.algo == "iac"].set_index(["n_drones", "task"]).final_G.reindex(a.index)
    per_task_a = a.groupby(level="task").mean().to_numpy()
    per_task_c = c.groupby(level="task").mean().to_numpy()
    ratio, lo, hi = ratio_of_means_ci95(per_task_a, per_task_c)
    assert np.allclose(sv["meta_over_iac"]["mean"], ratio - 1.0)
    assert np.allclose(sv["meta_over_iac"]["ci95"], [lo - 1.0, hi - 1.0], equal_nan=True)


def test_sweep_convergence_intervals_and_bands_stay_within_0_to_i():
    from uavmeta.reproduce.figures import _iterations_summary

    data = _sweep_table(n_tasks=2)
    it, draw = _iterations_summary(data, 100)
    for init in ("meta", "pre", "iac"):
        for d in it["convergence_iteration"][init].values():
            assert 0.0 <= d["ci95"][0] <= d["ci95"][1] <= 100.0
    assert (
        interval(data[data.algo == "meta"].query("n_drones == 1").convergence_iteration)["ci95"][0]
        < 0
    )  # unclipped, the 2-task interval goes below 0
    fig = draw()
    for band in fig.axes[0].collections:
        ys = np.concatenate([p.vertices[:, 1] for p in band.get_paths()])
        assert ys.min() >= 0.0 and ys.max() <= 100.0


def test_a_speedup_where_neither_learner_converged_is_not_measured():
    never = np.zeros(2, bool)
    sp = paired_speedup([100, 100], [100, 100], (never, never))
    assert math.isnan(sp["mean"]) and sp["converged"] == [0, 0]
    c = Claim("30.6% faster", "f", 0.306, sp, "%", +1)
    assert c.value_agrees() == "n/a (not measured)" == c.direction_agrees()
    from uavmeta.reproduce.report import _ours

    assert "not measured" in _ours(c) and "+0.0%" not in _ours(c)
    s = _fake_summaries()
    s["convergence"]["vdrl_faster_than_qmix"] = sp
    # and one inconclusive row (an equality too wide to show): both asides in one parenthesis
    s["meta-convergence"]["meta_over_random"] = {"mean": 0.0, "ci95": [-0.5, 0.5], "n": 2}
    text = render(s, {}, command="c", budget=QUICK, wall_s=1, parts_s=1)
    assert "+0.0% [+0.0%, +0.0%]" not in text
    count = next(line for line in text.splitlines() if line.startswith("Values agree"))
    assert "1 not measured)" in count and ") (" not in count, count  # one parenthesis
    # one converged run is a measurement (the other counts as I)
    sp = paired_speedup([60, 100], [100, 100], (np.array([True, False]), never))
    assert math.isclose(sp["mean"], 0.2) and sp["converged"] == [1, 0]


def test_an_equality_claim_with_an_interval_wider_than_its_margin_is_inconclusive():
    from uavmeta.reproduce.report import SERVICE_MARGIN

    wide = Claim("equal", "f", 0.0, _iv(-0.125, -1.713, 1.463, 2), "%", None, margin=0.056)
    assert wide.value_agrees() == "inconclusive"
    narrow = Claim("equal", "f", 0.0, _iv(-0.018, -0.04, 0.034), "%", None, margin=0.056)
    assert narrow.value_agrees() == "yes"
    apart = Claim("equal", "f", 0.0, _iv(0.2, 0.1, 0.3), "%", None, margin=0.056)
    assert apart.value_agrees() == "no"
    rows = {c.text: c for c in claims(_fake_summaries())}
    equal = next(c for t, c in rows.items() if t.startswith("meta2: the meta-trained VD-RL's"))
    assert equal.margin == SERVICE_MARGIN
    # one unit (--seeds 1: one unseen task) gives [m, m]: no interval, not certainty
    for one in (
        Claim("equal", "f", 0.0, _iv(0.0, 0.0, 0.0, 1), "%", None, margin=0.056),
        Claim("grows", "f", None, _iv(0.08, 0.08, 0.08, 1), "G/DBS", 1),
    ):
        assert "yes" not in (one.value_agrees(), one.direction_agrees())
    assert one.direction_agrees() == "no (no interval)"


def test_the_report_has_the_similar_speed_and_value_gap_claims_in_the_papers_words():
    s = _fake_summaries()
    texts = {c.text: c for c in claims(s)}
    # VDRL3: "the proposed VD-RL algorithm has a similar convergence speed to the IAC
    # algorithm": an equality claim on the speed-up, with a margin
    similar = next(c for t, c in texts.items() if "similar convergence speed to the IAC" in t)
    assert similar.ours == s["convergence"]["vdrl_faster_than_iac"]
    assert similar.margin is not None and similar.sign is None and similar.paper == 0.0
    # VDRL2: "V_2(S_0) at DBS 2 is much larger than V_1(S_0) at DBS 1": only the sign
    gap = next(c for t, c in texts.items() if "much larger than" in t)
    assert gap.figure == "value-within-iterations" and gap.sign == 1
    assert gap.ours == s["value-within-iterations"]["V2_minus_V1_s0"]
    assert '"much" is not tested' in gap.text
    # meta3: "only slightly improves": the row says that only the sign is tested
    slightly = next(c for t, c in texts.items() if "only slightly improves" in t)
    assert '"only slightly" is not tested' in slightly.text


def test_arrival_times_are_clipped_and_seeds_that_never_got_there_are_counted():
    import warnings

    from uavmeta.reproduce.figures import _arrival_interval

    nan = np.nan
    t = np.array([[10.0, 400.0], [5.0, nan], [nan, nan]])  # [S=3, E=2]; seed 2: never
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # np.nanmean of an all-NaN row warned here
        d = _arrival_interval(t, 1800.0)
    assert d["n"] == 2 and d["seeds_without"] == 1 and d["episodes_with"] == 3
    assert math.isclose(d["mean"], (205.0 + 5.0) / 2)
    assert d["ci95"][0] == 0.0 and interval([205.0, 5.0])["ci95"][0] < 0
    assert d["ci95"][1] <= 1800.0


def test_every_line_of_the_convergence_figure_has_its_own_style():
    from uavmeta.reproduce.figures import COLORS, STYLES
    from uavmeta.reproduce.recipes import CONVERGENCE_ALGOS

    styles = [(COLORS[k], STYLES.get(k, "-")) for k in CONVERGENCE_ALGOS]
    assert len(set(styles)) == len(styles)
    assert ("random" in CONVERGENCE_ALGOS) and ("greedy" in CONVERGENCE_ALGOS)


# ------------------------------------------------------------------ the real command


def _cli(args, **kw):
    env = {
        **os.environ,
        "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src"),
        "JAX_COMPILATION_CACHE_DIR": os.environ.get("JAX_COMPILATION_CACHE_DIR", "/tmp/jaxcache"),
    }
    return subprocess.Popen(
        [sys.executable, "-m", "uavmeta", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def test_a_stop_between_the_long_steps_still_says_how_to_resume():
    """Between two parts (or before a part's driver has installed its checkpointing
    handler) Ctrl-C has nothing to save, but reproduce can always go on: say how."""
    code = (
        "import os, signal, time\n"
        "from uavmeta._entry import stopped_with_hint\n"
        "with stopped_with_hint('uavmeta reproduce all --out r --resume'):\n"
        "    os.kill(os.getpid(), signal.SIGINT)\n"
        "    time.sleep(30)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 130, res.stderr
    assert (
        res.stderr.strip() == "SIGINT: stopped; resume with: uavmeta reproduce all --out r --resume"
    )


@pytest.mark.slow
def test_ctrl_c_is_one_line_exit_130_and_resume_finishes(tmp_path):
    out = tmp_path / "r"
    proc = _cli(["reproduce", "convergence", "--quick", "--out", str(out), "--quiet"])
    part = out / "parts" / "vdrl-N2" / "run.json"
    deadline = time.time() + 300
    while not part.exists() and time.time() < deadline:
        time.sleep(0.2)
    assert part.exists()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    last = [ln for ln in err.splitlines() if ln.strip()][-1]
    assert last.startswith("SIGINT: stopped") and "--resume" in last
    assert not (out / "convergence.png").exists()
    proc = _cli(["reproduce", "convergence", "--quick", "--out", str(out), "--quiet", "--resume"])
    _, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, err
    assert (out / "convergence.png").is_file()


@pytest.mark.slow
def test_reproduce_all_quick_writes_every_figure_and_the_report(tmp_path):
    out = tmp_path / "r"
    proc = _cli(["reproduce", "all", "--quick", "--out", str(out), "--quiet"])
    _, err = proc.communicate(timeout=1200)
    assert proc.returncode == 0, err
    for name in FIGURE_LABELS:
        for ext in ("png", "csv", "json"):
            assert (out / f"{name}.{ext}").is_file()
    text = (out / "REPORT.md").read_text()
    summaries = {n: json.loads((out / f"{n}.json").read_text()) for n in FIGURE_LABELS}
    for c in claims(summaries):
        assert f"| {c.text} |" in text


@pytest.mark.slow
def test_two_processes_split_the_parts_and_give_the_one_process_figures(tmp_path, tiny_run):
    # jobs=2: a second process makes value-decomposition's part while this one makes the
    # meta-learning figure; the figure data equal the one-process run's (tiny_run).
    out = tmp_path / "r"
    doc = reproduce(["value-decomposition", "trajectories"], out, budget=TINY, jobs=2)
    worker = json.loads((out / "parts" / "worker.json").read_text())
    assert worker["ran"] == ["vdrl-N2"]
    assert "vdrl-N2" in doc["ran"] and doc["loaded"] == []
    assert {"meta-N2", "pre-N2"} <= set(doc["ran"])
    one, two = tiny_run[0] / "value-decomposition.csv", out / "value-decomposition.csv"
    assert one.read_text() == two.read_text()
    assert (out / "trajectories.png").is_file()


def test_the_convergence_summary_compares_each_pair_the_way_round_its_claim_reads(monkeypatch):
    """The headline numbers from known curves: VD-RL's final G 0.6 against IAC's 0.4
    is +50% (the paper's "+53.2% over IAC" row), and VD-RL settling at 100 iterations
    against QMIX's 200 is 50% faster. Swapped arguments would read -33% and -100%."""
    from types import SimpleNamespace

    from uavmeta.reproduce import figures
    from uavmeta.reproduce.recipes import CONVERGENCE_ALGOS
    from uavmeta.runner.metrics import convergence_iteration

    def ramp(final, settle, n=1000):  # linear to `final`, then flat
        return np.r_[np.linspace(0.0, final, settle), np.full(n - settle, final)]

    finals = {"vdrl": 0.6, "iac": 0.4, "as_written": 0.5, "qmix": 0.45}
    settle = {"vdrl": 50, "qmix": 150}
    shape = {k: ramp(finals.get(k, 0.3), settle.get(k, 300)) for k in CONVERGENCE_ALGOS}
    seeds = 3
    curves = {k: np.stack([c] * seeds) for k, c in shape.items()}
    monkeypatch.setattr(figures, "convergence_runs", lambda ctx: curves)
    monkeypatch.setattr(figures, "oracle_of_seeds", lambda ctx, n: [{"G": 0.8}] * seeds)
    ctx = SimpleNamespace(budget=SimpleNamespace(main_drones=5), seeds=list(range(seeds)))
    summary = figures.convergence(ctx).summary
    assert summary["vdrl_over_iac"]["mean"] == pytest.approx(0.5)
    assert summary["as_written_over_iac"]["mean"] == pytest.approx(0.25)
    conv = {k: convergence_iteration(shape[k]) for k in ("vdrl", "qmix", "iac")}
    assert conv["vdrl"] < conv["qmix"] < conv["iac"]
    faster = summary["vdrl_faster_than_qmix"]["mean"]
    assert faster == pytest.approx(1 - conv["vdrl"] / conv["qmix"]) and faster > 0
    assert summary["vdrl_faster_than_iac"]["mean"] == pytest.approx(1 - conv["vdrl"] / conv["iac"])
    vdrl = summary["algorithms"]["vdrl"]
    assert vdrl["final_G"]["mean"] == pytest.approx(0.6)
    assert vdrl["G_over_oracle"]["mean"] == pytest.approx(0.75)


def test_quick_compile_flags_are_set_before_the_memory_check_starts_xla(tmp_path, monkeypatch):
    # `--seeds` runs a memory estimate, whose shapes start XLA: set after it, --quick's
    # flags were silently ignored (XLA reads them once)
    import uavmeta.cli.reproduce as command

    order = []
    monkeypatch.setattr(command, "fast_compile", lambda: order.append("flags"))
    monkeypatch.setattr(command, "_check_seeds_fit", lambda seeds, quick: order.append("memory"))
    (tmp_path / "file").write_text("")  # --out refused next: nothing is computed
    res = CliRunner().invoke(
        app,
        ["reproduce", "convergence", "--quick", "--seeds", "2", "--out", str(tmp_path / "file")],
    )
    assert res.exit_code == 2 and order == ["flags", "memory"], (order, res.output)
