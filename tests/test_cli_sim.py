"""The simulator's commands: instance, simulate (both engines), info."""

from __future__ import annotations

import json
import math

import pytest
from typer.testing import CliRunner

from uavmeta.cli import app

SMALL = [
    "--set",
    "world.n_drones=3",
    "--set",
    "world.n_clusters=4",
    "--set",
    "world.users_per_cluster=5",
]


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


def _close(a, b, tol=1e-6):
    """Structural equality of two outcome documents, floats to `tol`."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], tol) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_close(x, y, tol) for x, y in zip(a, b, strict=True))
    if isinstance(a, float):
        return math.isclose(a, b, rel_tol=0, abs_tol=tol)
    return a == b


def test_instance_is_reproducible_and_plans_are_feasible(runner, tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for path in (a, b):
        res = runner.invoke(app, ["instance", "--seed", "7", "--plans", "random", "-o", str(path)])
        assert res.exit_code == 0, res.output
    assert a.read_text() == b.read_text()
    doc = json.loads(a.read_text())
    assert len(doc["plans"]) == len(doc["altitudes"]) == 5
    res = runner.invoke(app, ["simulate", str(a), "--engine", "reference"])
    out = json.loads(res.stdout)
    # Random plans are the clusters the random feasible policy flew: all are executed.
    assert [[v["cluster"] for v in d["visits"]] for d in out["drones"]] == doc["plans"]
    assert out["G"] > 0
    assert "note:" not in res.stderr  # flown as written: nothing to say


def test_a_dash_is_stdout_for_instance_and_stdin_for_simulate_and_oracle(
    runner, tmp_path, monkeypatch
):
    # `-o -` wrote a file named "-", which `simulate -` then read instead of stdin
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["instance", "--seed", "7", "--plans", "random", "-o", "-"])
    assert res.exit_code == 0 and not (tmp_path / "-").exists(), res.output
    assert res.stderr.startswith("wrote stdout: 5 drones")
    runner.invoke(app, ["instance", "--seed", "7", "--plans", "random", "-o", "a.json"])
    assert res.stdout == (tmp_path / "a.json").read_text()  # the bytes of the file
    piped = runner.invoke(app, ["simulate", "-"], input=res.stdout)
    from_file = runner.invoke(app, ["simulate", "a.json"])
    assert piped.exit_code == 0 and piped.stdout == from_file.stdout, piped.output
    bad = runner.invoke(app, ["simulate", "-"], input="{")
    assert bad.exit_code == 2 and bad.stderr.startswith("error: file: stdin is not JSON")
    bad = runner.invoke(app, ["oracle", "-", "--write-plan"], input=res.stdout)
    assert bad.exit_code == 2 and "--write-plan: not with FILE - (stdin)" in bad.stderr


def test_an_instance_of_a_resample_mode_preset_says_which_realization_it_holds(runner, tmp_path):
    fixed, resample = tmp_path / "f.json", tmp_path / "r.json"
    res = runner.invoke(app, ["instance", "--seed", "3", "-o", str(fixed), *SMALL])
    assert res.exit_code == 0 and "note:" not in res.stderr
    args = ["instance", "--seed", "3", "-o", str(resample), *SMALL]
    res = runner.invoke(app, [*args, "--set", "tasks.mode=resample"])
    assert res.exit_code == 0 and "note: tasks.mode=resample: an instance holds one" in res.stderr
    assert fixed.read_text() == resample.read_text()  # seed 3's fixed realization


def test_simulate_says_which_plans_were_cut_short(runner, tmp_path):
    path = tmp_path / "w.json"
    runner.invoke(app, ["instance", "--seed", "1", "-o", str(path), *SMALL])
    doc = json.loads(path.read_text())
    doc["plans"] = [[1, 1, 2], [0, 3], []]  # drone 0 names the cluster it is at again
    path.write_text(json.dumps(doc))
    res = runner.invoke(app, ["simulate", str(path)])
    assert res.exit_code == 0, res.output
    flown = [[v["cluster"] for v in d["visits"]] for d in json.loads(res.stdout)["drones"]]
    assert flown[0] == [1] and flown[2] == []
    notes = [line for line in res.stderr.splitlines() if line.startswith("note: drone")]
    assert notes[0].startswith("note: drone 0 flew 1 of the 3 clusters of its plan ([1] of")
    assert not any(n.startswith("note: drone 2") for n in notes)  # an empty plan is kept


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("extra", [[], SMALL])
def test_engines_agree(runner, tmp_path, seed, extra):
    path = tmp_path / "w.json"
    res = runner.invoke(
        app, ["instance", "--seed", str(seed), "--plans", "random", "-o", str(path), *extra]
    )
    assert res.exit_code == 0, res.output
    outs = {}
    for engine in ("jax", "reference"):
        res = runner.invoke(app, ["simulate", str(path), "--engine", engine])
        assert res.exit_code == 0, res.output
        outs[engine] = json.loads(res.stdout)
    assert _close(outs["jax"], outs["reference"])
    served = [[v["served"] for v in d["visits"]] for d in outs["jax"]["drones"]]
    assert served == [[v["served"] for v in d["visits"]] for d in outs["reference"]["drones"]]
    assert math.isclose(sum(outs["jax"]["r"]), outs["jax"]["G"], abs_tol=1e-9)


def test_simulate_without_plans_keeps_drones_home(runner, tmp_path):
    path = tmp_path / "w.json"
    runner.invoke(app, ["instance", "--seed", "1", "-o", str(path), *SMALL])
    res = runner.invoke(app, ["simulate", str(path)])
    assert res.exit_code == 0
    out = json.loads(res.stdout)
    assert out["G"] == 0.0 and all(d["visits"] == [] and d["home"] == 0.0 for d in out["drones"])


@pytest.mark.parametrize(
    ("mutate", "key"),
    [
        (lambda d: d.pop("V"), "V"),
        (lambda d: d.update(K=2.5), "K"),
        (lambda d: d["users"][3].update(rate=[1.0]), "users[3].rate"),
        (lambda d: d["users"][0].update(cluster=99), "users[0].cluster"),
        (lambda d: d.update(plans=[[0]]), "plans"),
        (lambda d: d["altitudes"].__setitem__(1, -5.0), "altitudes[1]"),
    ],
)
def test_bad_instance_is_refused_naming_the_key(runner, tmp_path, mutate, key):
    good = tmp_path / "good.json"
    runner.invoke(app, ["instance", "--seed", "2", "-o", str(good), *SMALL])
    doc = json.loads(good.read_text())
    mutate(doc)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    res = runner.invoke(app, ["simulate", str(bad)])
    assert res.exit_code == 2
    assert res.stdout == ""  # nothing run
    assert res.stderr.startswith(f"error: {key}")
    assert len(res.stderr.strip().splitlines()) == 1


def test_not_json_and_nan_are_refused(runner, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    res = runner.invoke(app, ["simulate", str(bad)])
    assert res.exit_code == 2 and "not JSON" in res.stderr
    bad.write_text('{"T": NaN}')
    res = runner.invoke(app, ["simulate", str(bad)])
    assert res.exit_code == 2 and res.stderr.startswith("error: T: must be finite")
    res = runner.invoke(app, ["simulate", str(tmp_path / "missing.json")])
    assert res.exit_code == 2 and "cannot read" in res.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["simulate", "x.json", "--engine", "fortran"], "--engine"),
        (["instance", "-o", "x.json", "--set", "world.n_drones=0"], "world.n_drones=0"),
        (["instance", "-o", "x.json", "--set", "world.speed=fast"], "world.speed='fast'"),
        (["instance", "-o", "x.json", "--set", "world.wings=2"], "world.wings: unknown"),
        (["instance", "-o", "x.json", "--preset", "nowhere"], "unknown preset 'nowhere'"),
        (["instance", "-o", "x.json", "--plans", "clever"], "--plans"),
    ],
)
def test_bad_arguments_exit_2_and_write_nothing(runner, tmp_path, monkeypatch, args, needle):
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, args)
    assert res.exit_code == 2
    assert needle in res.stderr
    assert not (tmp_path / "x.json").exists()


def test_info_json_on_a_small_world(runner):
    res = runner.invoke(app, ["info", "--episodes", "64", "--json", *SMALL])
    assert res.exit_code == 0, res.output
    stats = json.loads(res.stdout)
    for key in (
        "share_visits_hovering",
        "share_decisions_energy_masked",
        "share_zero_length_flights",
    ):
        assert 0.0 <= stats[key] <= 1.0
    assert stats["share_zero_length_flights"] == 0.0  # the mask forbids re-picking a cluster
    g, lo, hi = stats["G_random"]
    assert 0.0 <= lo <= g <= hi <= 1.0
    assert stats["mean_flight_leg_s"] > 0 and stats["episodes"] == 64


def test_info_clips_the_interval_of_G_to_0_1(runner):
    # One drone, one cluster, 10 episodes: G is often 0, so the t-interval dips below 0.
    tiny = ["--set", "world.n_drones=1", "--set", "world.n_clusters=1"]
    res = runner.invoke(app, ["info", "--episodes", "10", "--json", *tiny])
    assert res.exit_code == 0, res.output
    g, lo, hi = json.loads(res.stdout)["G_random"]
    assert 0.0 <= lo <= g <= hi <= 1.0 and lo == 0.0


def test_info_on_a_world_without_flights_says_why_and_averages_nothing(runner):
    # T = 1 s: no round trip fits, every drone stays home and the mask removes every
    # cluster; the warning says so instead of calling the mask unimportant.
    argv = ["info", "--episodes", "10", "--set", "world.mission_time=1"]
    res = runner.invoke(app, argv)
    assert res.exit_code == 0, res.output
    row = next(line for line in res.stdout.splitlines() if "mean flight leg" in line)
    assert "n/a" in row and "0.0" not in row
    warning = res.stderr.strip().splitlines()
    assert len(warning) == 1 and warning[0].startswith("warning: degenerate preset"), res.stderr
    assert "100.0% of decisions" in warning[0] and "hardly matters" not in warning[0]
    res = runner.invoke(app, [*argv, "--json"])
    stats = json.loads(res.stdout)
    assert stats["mean_flight_leg_s"] is None and stats["mean_hover_s"] is None
    # with --json too: in the object, and on stderr (trial 28: --json dropped it)
    assert len(stats["degenerate"]) >= 1 and "100.0% of decisions" in " ".join(stats["degenerate"])
    assert res.stderr.startswith("warning: degenerate preset"), res.stderr


def test_degenerate_reasons_name_the_side_of_the_range():
    from uavmeta.env.stats import degenerate_reasons

    def reasons(hover, masked):
        return degenerate_reasons(
            {"share_visits_hovering": hover, "share_decisions_energy_masked": masked}
        )

    assert reasons(0.5, 0.5) == []
    (low,) = reasons(0.5, 0.01)
    assert "1.0% of decisions" in low and "hardly matters" in low
    (high,) = reasons(0.5, 1.0)
    assert "100.0%" in high and "hardly matters" not in high
    assert "almost every visit hovers" in reasons(0.99, 0.5)[0]
    assert "never happens" in reasons(float("nan"), 0.5)[0]


def test_paper_preset_is_not_degenerate():
    """Hovering and the energy mask both matter in the paper's world (`uavmeta info`)."""
    from uavmeta import load_config
    from uavmeta.env.stats import scenario_statistics

    stats = scenario_statistics(load_config("paper"), n_episodes=256, seed=1)
    assert 0.2 <= stats["share_visits_hovering"] <= 0.8
    assert 0.2 <= stats["share_decisions_energy_masked"] <= 0.8
    assert stats["mean_hover_s"] > 5.0
