"""The benchmarks report their figures and baselines (speed itself is never asserted)."""

from __future__ import annotations

import json
import math

import pytest
from typer.testing import CliRunner

from uavmeta import load_config
from uavmeta.cli import app

TINY = ["world.n_drones=2", "world.n_clusters=3", "world.users_per_cluster=4"]


@pytest.mark.slow  # a benchmark: compiles every design it compares (minutes)
def test_env_benchmark_reports_its_figures():
    from uavmeta.runner.bench import env_figures

    cfg = load_config("paper", TINY)
    r = env_figures(cfg, realizations=2, episodes=4, seconds=0.05, ref_seconds=0.05)
    for key in (
        "jax_episodes_per_s",
        "resample_episodes_per_s",
        "resample_baseline_episodes_per_s",
        "reference_episodes_per_s",
    ):
        assert r[key] > 0
    assert math.isclose(r["ratio"], r["jax_episodes_per_s"] / r["reference_episodes_per_s"])
    assert math.isclose(
        r["resample_ratio"], r["resample_episodes_per_s"] / r["resample_baseline_episodes_per_s"]
    )


@pytest.mark.slow  # a benchmark: compiles every design it compares (minutes)
def test_time_train_counts_episodes_of_every_seed():
    from uavmeta.runner.bench import _previous_vdrl, time_train

    cfg = load_config("paper", [*TINY, "network.actor_hidden=[8]", "network.critic_hidden=[8]"])
    for algo in ("vdrl", _previous_vdrl()):
        r = time_train(cfg, algo, n_seeds=3, iterations=2, episodes=4, devices=1)
        assert r["algo"] == "vdrl" and r["devices"] == 1
        assert math.isclose(r["episodes_per_s"], 3 * 4 * 2 / r["run_s"])
        assert math.isclose(r["it_per_s"], 2 / r["run_s"])
        assert r["first_call_s"] >= r["run_s"] > 0


@pytest.mark.slow
def test_bench_train_quick_prints_every_cell_and_the_json_line():
    res = CliRunner().invoke(
        app, ["bench", "train", "--quick", *sum([["--set", o] for o in TINY], [])]
    )
    assert res.exit_code == 0, res.output
    lines = res.stdout.strip().splitlines()
    doc = json.loads(lines[-1])
    assert doc["train_ratio"] == pytest.approx(
        doc["train_episodes_per_s"] / doc["train_baseline_episodes_per_s"]
    )
    assert doc["vdrl_10seeds_run_s"] > 0
    table = "\n".join(lines[:-1])
    assert "train_seeds" in table and " - " not in table  # no empty cells


@pytest.mark.parametrize(
    ("resumable", "said"),
    [(False, "it writes nothing"), (True, "rerun with --resume")],
)
def test_a_benchmark_script_stopped_by_ctrl_c_says_so_in_one_line(resumable, said):
    """benchmarks/_script.run_script: Ctrl-C (KeyboardInterrupt in main) ends the script
    with one line on stderr and exit status 130, no traceback."""
    import subprocess
    import sys
    from pathlib import Path

    bench = Path(__file__).parent.parent / "benchmarks"
    code = (
        f"import sys; sys.path.insert(0, {str(bench)!r}); from _script import run_script\n"
        "def main():\n    print('row 1 done')\n    raise KeyboardInterrupt\n"
        f"run_script(main, 'demo', resumable={resumable})\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 130, res.stderr
    assert res.stdout == "row 1 done\n"
    assert res.stderr.strip().splitlines() == [res.stderr.strip()]  # one line
    assert res.stderr.startswith("demo: interrupted; ") and said in res.stderr
