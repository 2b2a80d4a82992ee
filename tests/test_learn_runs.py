"""Training loop, runs on disk, the CLI, and the slow "it learns" check."""

from __future__ import annotations

import itertools
import json
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _instances import seed_env
from uavmeta.algos.train import evaluate_params, make_train, seed_keys, train_seeds
from uavmeta.config import ConfigError, load_config
from uavmeta.env.core import plans_array, rollout
from uavmeta.env.policies import plan_policy
from uavmeta.runner.metrics import convergence_iteration, mean_ci95, moving_average
from uavmeta.runner.runs import RunError, evaluate_run, in_other_world, load_run, train_run

TINY = [
    "world.n_drones=2",
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "world.area_radius=3000.0",
    "network.actor_hidden=[16]",
    "network.critic_hidden=[16]",
    "network.mixer_embed=4",
    "network.mixer_hyper_hidden=8",
    "train.iterations=30",
]


def test_train_metrics_shapes_and_fixed_world():
    cfg = load_config("paper", TINY)
    params, m = train_seeds(cfg, None, [0, 1])
    assert m["G"].shape == (2, 30) and m["served"].shape == (2, 30, 2)
    assert m["v0_parts"].shape == (2, 30, 2)
    np.testing.assert_allclose(m["served"].sum(-1), m["G"], atol=1e-5)
    np.testing.assert_allclose(m["v0_parts"].sum(-1), m["v0"], atol=1e-5)
    assert bool(jnp.all(jnp.isfinite(m["critic_loss"])))
    assert params["actor"][0]["w"].shape[:2] == (2, 2)  # seeds, drones
    # a seed's world is generate_instance's world: the same env params
    from uavmeta.env.core import instance_env_params
    from uavmeta.scenario.instance import generate_instance

    env = seed_env(jax.random.key(1), cfg)[2]
    env2 = instance_env_params(generate_instance(cfg, 1))
    np.testing.assert_allclose(env.flight_time, env2.flight_time, rtol=1e-5)


def test_a_chunk_past_its_limit_leaves_the_state_as_the_limit_left_it():
    # One compiled chunk length serves every chunk: run(state, 5, limit=3) must be
    # exactly run(state, 3), or a last, shorter chunk would make an unrecorded update.
    from uavmeta.algos.train import make_trainer

    trainer = make_trainer(load_config("paper", TINY))
    state = trainer.init(jax.random.key(4))
    run = jax.jit(trainer.run, static_argnums=(1, 2))
    three, m3 = run(state, 3, None)
    capped, m5 = run(state, 5, 3)
    assert int(capped.iteration) == 3 == int(three.iteration)
    for a, b in zip(jax.tree.leaves(capped.params), jax.tree.leaves(three.params), strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(
        jax.tree.leaves(capped.opt_state), jax.tree.leaves(three.opt_state), strict=True
    ):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(m5["G"][:3], m3["G"])


def test_heuristics_train_without_updates_and_seeds_are_independent():
    cfg = load_config("paper", TINY)
    _, m = train_seeds(cfg, "greedy", [0, 1])
    assert bool(jnp.all(jnp.isnan(m["critic_loss"])))
    g = np.asarray(m["G"])
    np.testing.assert_allclose(g, np.broadcast_to(g[:, :1], g.shape), atol=1e-6)  # fixed world
    _, m1 = train_seeds(cfg, "vdrl", [1])
    _, m01 = train_seeds(cfg, "vdrl", [0, 1])
    np.testing.assert_allclose(m1["G"][0], m01["G"][1], atol=1e-6)


def test_convergence_and_ci_helpers():
    curve = np.concatenate([np.linspace(0, 1, 200), np.ones(800)])
    it = convergence_iteration(curve)
    assert it is not None and 190 <= it <= 250
    # Within 2% of the plateau, not 0.02 of G: the same curve at a plateau of 0.3
    # converges at the same iteration (an absolute 0.02 would be 6.7% of it).
    assert convergence_iteration(0.3 * curve) == it
    noisy = np.random.default_rng(0).uniform(0, 1, 1000)
    assert convergence_iteration(noisy) is None
    assert moving_average(np.arange(5.0), 2).tolist() == [0.5, 1.5, 2.5, 3.5]
    m, lo, hi = mean_ci95([1.0, 2.0, 3.0])
    assert m == 2.0 and hi - m == pytest.approx(4.303 / np.sqrt(3), rel=1e-3)


def _refuse_constant(name):
    raise ValueError(f"not strict JSON: {name}")


def test_saved_run_reloads_and_evaluates_to_the_same_numbers(tmp_path):
    cfg = load_config("paper", TINY)
    out = tmp_path / "run"
    doc = train_run(cfg, "vdrl", [3, 4], out, progress=False)
    for f in ("run.json", "config.yaml", "metrics.parquet", "params.npz", "curve.png"):
        assert (out / f).is_file(), f
    # strict JSON: a seed that did not converge has the convergence iteration null, and
    # counts as the 30 iterations in the mean
    on_disk = json.loads((out / "run.json").read_text(), parse_constant=_refuse_constant)
    assert doc["summary"]["converged_seeds"] == 0  # 30 iterations: too short to settle
    assert on_disk["summary"]["convergence_iteration"] == [None, None]
    assert on_disk["summary"]["convergence_mean"] == 30.0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp left
    run = load_run(out)
    assert run.algo == "vdrl" and run.seeds == (3, 4) and len(run.metrics) == 2 * 30
    assert repr(run) == f"Run({str(out)!r}, algo='vdrl', seeds=[3, 4], 30 iterations, complete)"
    assert doc["summary"]["final_G_mean"] == pytest.approx(
        run.metrics.groupby("seed")["G"].apply(lambda g: g.iloc[-3:].mean()).mean()
    )
    params, metrics = train_seeds(cfg, "vdrl", [3, 4])
    np.testing.assert_allclose(
        run.metrics["G"].to_numpy(), np.asarray(metrics["G"]).ravel(), atol=1e-6
    )
    g_mem, _ = evaluate_params(cfg, "vdrl", params, [3, 4], 16)
    res = evaluate_run(run, 16, map_path=tmp_path / "map.png")
    assert res["G_mean"] == pytest.approx(float(np.asarray(g_mem).mean()), abs=1e-6)
    assert res["seeds"] == 2 and res["episodes"] == 16
    assert (tmp_path / "map.png").stat().st_size > 1000
    assert res["world_overrides"] == []
    # The trained policies in another world: the parameters as trained, the config
    # changed, and the same G as evaluating those parameters in that world directly.
    slower = in_other_world(run, ["world.speed=12", "tasks.mode=resample"])
    assert slower.cfg.world.speed == 12 and slower.cfg.tasks.mode == "resample"
    assert run.cfg.world.speed == cfg.world.speed  # the loaded run is not changed
    for a, b in zip(jax.tree.leaves(slower.params), jax.tree.leaves(run.params), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    other = evaluate_run(slower, 16)
    g_other, _ = evaluate_params(slower.cfg, "vdrl", params, [3, 4], 16)
    assert other["G_mean"] == pytest.approx(float(np.asarray(g_other).mean()), abs=1e-6)
    assert other["G_mean"] != pytest.approx(res["G_mean"], abs=1e-6)
    assert other["world_overrides"] == ["world.speed=12", "tasks.mode=resample"]
    with pytest.raises(ValueError, match=r"train.actor_lr=1: an evaluation may change only"):
        in_other_world(run, ["train.actor_lr=1"])
    with pytest.raises(RunError, match=r"^world.n_clusters=4: the trained networks do not fit"):
        in_other_world(run, ["world.n_clusters=4"])  # the state and actions count clusters
    with pytest.raises(ConfigError, match="world.speed"):
        in_other_world(run, ["world.speed=-1"])
    with pytest.raises(RunError, match="exists"):
        train_run(cfg, "vdrl", [3], out, progress=False)
    from uavmeta.algos.train import configured_algorithm

    with pytest.raises(TypeError, match="algo: a run directory records its learner by name"):
        train_run(cfg, configured_algorithm(cfg), [3], tmp_path / "obj", progress=False)
    assert not (tmp_path / "obj").exists()


def test_cli_train_evaluate_and_bad_input(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from uavmeta.cli import app

    r = CliRunner()
    out = tmp_path / "r"
    args = ["train", "--algo", "random", "--seeds", "2", "--out", str(out), "--quiet"]
    for s in TINY:
        args += ["--set", s]
    res = r.invoke(app, args)
    assert res.exit_code == 0, res.output
    res = r.invoke(app, ["evaluate", str(out), "--episodes", "4", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output.strip().splitlines()[-1])
    keys = {"algo", "G_mean", "G_ci95", "episodes", "seeds", "G_by_seed", "world_overrides"}
    assert set(doc) == keys
    assert doc["algo"] == "random" and doc["seeds"] == 2 and doc["episodes"] == 4
    assert doc["G_ci95"][0] <= doc["G_mean"] <= doc["G_ci95"][1]
    assert list(doc["G_by_seed"]) == ["0", "1"]  # per seed, for paired comparisons
    assert np.mean(list(doc["G_by_seed"].values())) == pytest.approx(doc["G_mean"])
    res = r.invoke(app, ["evaluate", str(out), "--episodes", "4", "--set", "world.speed=12"])
    assert res.exit_code == 0 and "random in the world with world.speed=12: G " in res.output
    assert res.output.rstrip().endswith(f"map {out / 'trajectories-other-world.png'}")
    assert "[95% CI " in res.output
    # one seed has no interval, and says so rather than print [m, m] (trial 35)
    one = tmp_path / "one"
    res = r.invoke(app, [*args[:4], "1", "--out", str(one), *args[7:]])
    assert res.exit_code == 0 and "(no interval) over 1 seed;" in res.output, res.output
    res = r.invoke(app, ["evaluate", str(one), "--episodes", "4"])
    assert res.exit_code == 0 and "(no interval) (1 seed x 4 episodes)" in res.output
    # a run this user may not write (a colleague's): its G, no map, and a note saying so;
    # it was refused for the map the user never asked for (trial 39)
    (one / "trajectories.png").unlink()
    with monkeypatch.context() as m:
        real_access = os.access
        m.setattr("os.access", lambda p, mode: mode != os.W_OK and real_access(p, mode))
        res = r.invoke(app, ["evaluate", str(one), "--episodes", "4"])
    assert res.exit_code == 0 and res.stdout.rstrip().endswith("(1 seed x 4 episodes)"), res.output
    assert (
        res.stderr
        == f"note: {str(one)!r} is not writable: no map (--map PATH draws one elsewhere)\n"
    )
    assert not (one / "trajectories.png").exists()
    # a map that cannot be written (a full disk) keeps the result, then says why: the
    # JSON was lost with the error (trial 40)
    where = one / "m.png"

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device", str(where))

    with monkeypatch.context() as m:
        m.setattr("uavmeta.runner.plots.plot_trajectories", full_disk)
        argv = ["evaluate", str(one), "--episodes", "4", "--json", "--map", str(where)]
        res = r.invoke(app, argv)
        default = r.invoke(app, argv[:5])  # the map by default: no --map named (trial 41)
    named = f"error: map {str(one / 'trajectories.png')!r}: "
    assert default.exit_code == 1 and default.stderr.startswith(named), default.stderr
    assert res.exit_code == 1 and json.loads(res.stdout)["seeds"] == 1, res.output
    assert res.stderr == f"error: --map {str(where)!r}: No space left on device; no map written\n"
    for bad, message in (
        ("network.actor_hidden=[8]", "--set network.actor_hidden=[8]: an evaluation may change"),
        ("algo.name=greedy", "--set algo.name=greedy: an evaluation may change only the"),
        ("world.speeed=3", "world.speeed: unknown field (did you mean world.speed?)"),
    ):
        res = r.invoke(app, ["evaluate", str(out), "--set", bad])
        assert res.exit_code == 2 and res.stderr.count("\n") == 1, (bad, res.output)
        assert message in res.stderr, (bad, res.stderr)
    for bad, name in (
        (["train", "--algo", "ppo", "--out", str(tmp_path / "x")], "--algo"),
        (["train", "--seeds", "0", "--out", str(tmp_path / "x")], "--seeds"),
        (["train", "--out", str(out)], "--out"),
        (["evaluate", str(tmp_path / "none")], "RUN_DIR"),
        (["evaluate", str(out), "--episodes", "0"], "--episodes"),
        (["evaluate", str(out), "--episodes", "10000000000000"], "must be in 1..1,000,000"),
        (["info", "--episodes", "3000000000"], "must be in 2..1,000,000"),
        (["train", "--address", "h:1", "--out", str(tmp_path / "x")], "--address"),
    ):
        res = r.invoke(app, bad)
        assert res.exit_code == 2, (bad, res.output)
        assert name in res.output
    assert not (tmp_path / "x").exists()
    # A damaged copy of the run: one line naming the file, not the zipfile/YAML error.
    for damaged, damage in (("params.npz", b"PK\x03\x04 cut"), ("config.yaml", b"world: [")):
        copy = tmp_path / f"bad-{damaged}"
        shutil.copytree(out, copy)
        (copy / damaged).write_bytes(damage)
        res = r.invoke(app, ["evaluate", str(copy)])
        assert res.exit_code == 2, (damaged, res.output)
        assert f"{damaged}': " in res.output and "Traceback" not in res.output
    copy = tmp_path / "no-metrics"
    shutil.copytree(out, copy)
    (copy / "metrics.parquet").unlink()
    res = r.invoke(app, ["evaluate", str(copy)])
    assert res.exit_code == 2 and "metrics.parquet' is missing" in res.stderr, res.output


def test_a_learner_at_vdrls_step_sizes_is_told_its_own_pick(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from uavmeta.cli import app
    from uavmeta.cli.learn import step_size_note

    def note(preset, overrides):
        return step_size_note(load_config(preset, overrides), preset, overrides)

    said = note("paper", ["algo.name=ippo"])
    assert "--preset paper_ippo (actor 0.001, critic 0.003" in said
    assert "train.actor_lr=0.01, train.critic_lr=0.003" in said
    assert note("paper_ippo", []) is None  # already its pick
    assert note("paper", ["algo.name=ippo", "train.actor_lr=0.05"]) is None  # chosen
    assert note("paper", ["algo.name=qmix"]) is None  # QMIX's pick is VD-RL's
    assert note("paper", ["algo.name=vdrl"]) is None
    # a world of one's own that extends paper carries VD-RL's step sizes too
    world = tmp_path / "mine.yaml"
    world.write_text("extends: paper\nworld:\n  n_drones: 3\n")
    said = note(str(world), ["algo.name=ippo"])
    assert "--set train.actor_lr=0.001 --set train.critic_lr=0.003" in said
    world.write_text("extends: paper\ntrain:\n  actor_lr: 0.02\n")
    assert note(str(world), ["algo.name=ippo"]) is None  # step sizes of its own
    # The command says it once the run starts; a refused command says only its error.
    sets = sum([["--set", s] for s in TINY], [])
    args = ["train", "--algo", "iac", "--seeds", "1", "--iterations", "2", *sets]
    res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "run")])
    assert res.exit_code == 0, res.output
    assert "note: iac trains at VD-RL's step sizes" in res.stderr
    assert "--preset paper_iac" in res.stderr
    res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "quiet"), "--quiet"])
    assert res.exit_code == 0 and "note:" not in res.output
    res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "run")])  # exists
    assert res.exit_code == 2 and res.stderr.strip().splitlines() == [
        f"error: --out: {str(tmp_path / 'run')!r} exists; it holds a complete run: pass "
        "--force to replace it, or name a new folder"  # not --resume, which is refused
    ]
    # --force replaces a run directory, never a folder of the user's nor the working one
    res = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "run"), "--force", "--quiet"])
    assert res.exit_code == 0, res.output
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    res = CliRunner().invoke(app, [*args, "--out", str(mine), "--force"])
    assert res.exit_code == 2 and "is not a run directory" in res.stderr, res.output
    assert (mine / "notes.txt").read_text() == "keep me" and len(list(mine.iterdir())) == 1
    monkeypatch.chdir(tmp_path / "run")
    for here in (".", "", ".."):
        res = CliRunner().invoke(app, [*args, "--out", here, "--force"])
        assert res.exit_code == 2 and "working directory" in res.stderr, (here, res.output)
    assert (tmp_path / "run" / "run.json").is_file() and (mine / "notes.txt").is_file()


def _brute_force_optimum(cfg, key) -> float:
    """Best G over every joint open-loop plan (each drone: up to K-1 clusters)."""
    _, _, env = seed_env(key, cfg)
    w = cfg.world
    per_drone = [
        p for L in range(w.max_steps) for p in itertools.product(range(w.n_clusters), repeat=L)
    ]
    joint = list(itertools.product(per_drone, repeat=w.n_drones))
    plans = jnp.stack([jnp.asarray(plans_array(j, w.n_drones, w.max_steps)) for j in joint])
    u = jnp.zeros((w.n_drones, w.max_steps))
    g = jax.jit(jax.vmap(lambda p: rollout(plan_policy, p, env, u).utility))(plans)
    return float(jnp.max(g))


# A world small enough to brute-force (2 drones, 3 clusters, K = 3: 13^2 joint plans)
# with the paper's 7.5 km area, so drones cannot finish their visits before the
# requests arrive (in a 3 km area 3 of 10 seeds had an optimum of G = 0).
LEARN_WORLD = [
    "world.n_drones=2",
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "network.actor_hidden=[16]",
    "network.critic_hidden=[16]",
    "train.iterations=3000",
    "train.actor_lr=3e-3",
]


@pytest.mark.slow  # five compilations
def test_train_seeds_and_evaluate_params_keep_their_compiled_programs(tmp_path):
    # A notebook cell run again compiled everything again: each call jitted a new
    # closure (trial 36). The same config and learner reuse the program; another config,
    # or a learner file that has changed, builds a new one.
    from uavmeta.algos import train as train_module

    cfg = load_config("paper", [*TINY, "train.iterations=1"])
    programs = train_module._train_program
    before = programs.cache_info()
    p1, _ = train_seeds(cfg, None, [0, 1])
    train_seeds(cfg, None, [2, 3])  # other seeds of as many: the same program
    assert programs.cache_info().hits == before.hits + 1
    assert programs.cache_info().misses == before.misses + 1
    g1, _ = evaluate_params(cfg, None, p1, [0, 1], 4)
    hits = train_module._evaluation_program.cache_info().hits
    g2, _ = evaluate_params(cfg, None, p1, [0, 1], 4)
    assert train_module._evaluation_program.cache_info().hits == hits + 1
    np.testing.assert_array_equal(np.asarray(g1), np.asarray(g2))
    mine = tmp_path / "mine.py"
    body = "import dataclasses\nfrom uavmeta.algos import vdrl\nALGO = vdrl.ALGO{}\n"
    mine.write_text(body.format(""))
    train_seeds(cfg, f"{mine}:ALGO", [0, 1])
    misses = programs.cache_info().misses
    train_seeds(cfg, f"{mine}:ALGO", [0, 1])
    assert programs.cache_info().misses == misses
    mine.write_text(body.format("  # edited"))
    train_seeds(cfg, f"{mine}:ALGO", [0, 1])
    assert programs.cache_info().misses == misses + 1
    # train_run reads a generator of seeds once, not refused (trial 37)
    doc = train_run(cfg, "vdrl", (s for s in (0, 1)), tmp_path / "gen", progress=False)
    assert doc["seeds"] == [0, 1]


def _share_reaching_optimum(overrides, seeds=range(10)) -> tuple[int, np.ndarray, np.ndarray]:
    cfg = load_config("paper", LEARN_WORLD + overrides)
    seeds = list(seeds)
    params, _ = train_seeds(cfg, None, seeds)
    g, _ = evaluate_params(cfg, None, params, seeds, 64)
    learned = np.asarray(g).mean(axis=1)
    best = np.array([_brute_force_optimum(cfg, k) for k in seed_keys(seeds)])
    ratio = np.where(best > 1e-9, learned / np.maximum(best, 1e-9), 1.0)  # G = 0 world
    return int((ratio >= 0.95).sum()), learned, best


@pytest.mark.slow
def test_default_vdrl_learns_a_tiny_world():
    """It learns: 95% of the brute-forced optimum for at least 9 of 10 seeds.

    Measured on 2026-12-15: 10 of 10 seeds, G / optimum 0.984-1.000 (mean 0.998).
    """
    reached, learned, best = _share_reaching_optimum([])
    assert reached >= 9, (learned, best)


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason=(
        "VD-RL as the paper prints it (credit: step, preset paper_as_written) does not learn "
        "this world: fewer than 9 of 10 seeds reach 95% of the optimum (measured 2026-12-15: "
        "4 of 10, G / optimum 0.61-1.00). docs/learning.md: the per-drone advantage "
        "credits a drone with the whole r_k. strict: if it ever passes, this marker must go."
    ),
)
def test_vdrl_as_written_learns_a_tiny_world():
    reached, learned, best = _share_reaching_optimum(["algo.credit=step"])
    assert reached >= 9, (learned, best)


def test_make_train_is_jittable_per_seed():
    cfg = load_config("paper", TINY)
    train = jax.jit(make_train(cfg, "iac", iterations=5))
    params, m = train(jax.random.key(0))
    assert m["G"].shape == (5,)


def test_cli_algorithm_names_match_the_registry():
    # The CLI lists the names without importing jax at start-up, from the config's
    # registry; a learner registered in one place only is caught here.
    from uavmeta.algos.train import ALGORITHMS
    from uavmeta.cli.learn import ALGO_NAMES
    from uavmeta.config import ALGO_CONFIGS

    assert tuple(ALGORITHMS) == ALGO_NAMES == tuple(ALGO_CONFIGS)


def test_a_name_other_than_the_configs_algorithm_takes_its_defaults_or_is_refused():
    from uavmeta.algos.train import configured_algorithm, resolve_config

    paper = load_config("paper")
    as_iac = resolve_config(paper, "iac")
    assert as_iac.algo.name == "iac" and as_iac.algo.estimator == "td"
    assert as_iac.world == paper.world and paper.algo.name == "vdrl"  # not changed
    assert resolve_config(paper, "vdrl") is paper
    assert resolve_config(paper, None) is paper
    with pytest.raises(ValueError, match=r"asked for 'iac'.*credit.*set algo.name=iac"):
        resolve_config(load_config("paper_as_written"), "iac")
    with pytest.raises(ValueError, match="unknown algorithm 'ppo2'"):
        resolve_config(paper, "ppo2")
    separate = load_config("paper", ["algo.name=iac", "algo.shared_network=false"])
    assert configured_algorithm(separate).name == "iac"
    from uavmeta.algos.networks import net_spec

    spec = net_spec(separate)
    shapes = jax.eval_shape(
        lambda k: configured_algorithm(separate).init(k, spec), jax.random.key(0)
    )
    assert shapes["actor"][0]["w"].shape == (5, spec.obs_dim, 64)
    with pytest.raises(ValueError, match="asked for 'vdrl'"):
        make_train(separate, "vdrl")


@pytest.mark.slow
@pytest.mark.parametrize("episodes", [1, 16, 64])
@pytest.mark.parametrize(
    "variant",
    [
        [],
        ["algo.credit=step"],
        ["algo.name=iac"],
        ["algo.name=iac", "algo.shared_network=false", "algo.estimator=gae"],
        ["algo.name=qmix"],
    ],
    ids=["vdrl", "vdrl_step", "iac", "iac_separate_gae", "qmix"],
)
def test_every_learner_trains_with_1_16_and_64_episodes_per_iteration(variant, episodes):
    cfg = load_config("paper", TINY + variant + [f"train.episodes_per_iteration={episodes}"])
    _, m = train_seeds(cfg, None, [0, 1], iterations=4)
    assert m["G"].shape == (2, 4)
    for key in ("G", "critic_loss", "actor_loss", "grad_norm"):
        assert bool(jnp.all(jnp.isfinite(m[key]))), key
    assert int(jnp.max(m["nonfinite"])) == 0
    assert float(jnp.max(m["grad_norm"])) > 0.0  # it does update


def test_an_existing_out_is_answered_with_only_the_flags_that_would_be_accepted(tmp_path):
    """A complete run cannot be resumed, a folder of the user's cannot be replaced: the
    refusal of an existing --out suggests neither there."""
    from typer.testing import CliRunner

    from uavmeta.cli import app

    def said(out) -> str:
        res = CliRunner().invoke(app, ["train", "--iterations", "2", "--out", str(out)])
        assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
        return res.stderr

    stopped = tmp_path / "stopped"
    stopped.mkdir()
    (stopped / "run.json").write_text(json.dumps({"kind": "train", "status": "interrupted"}))
    assert "pass --resume to continue it or --force to replace it" in said(stopped)
    (stopped / "run.json").write_text(json.dumps({"kind": "train", "status": "complete"}))
    assert "complete run: pass --force to replace it" in said(stopped)
    assert "--resume" not in said(stopped)
    (stopped / "run.json").write_text(json.dumps({"kind": "train", "status": "diverged"}))
    assert "diverged: run it again with smaller step sizes and --force" in said(stopped)
    assert "--resume" not in said(stopped)  # it would diverge again, bit for bit
    mine = tmp_path / "mine"
    mine.mkdir()
    assert "it holds no run: pass --force to use it" in said(mine)  # empty: nothing to resume
    (mine / "notes.txt").write_text("keep me")
    text = said(mine)
    assert "not a run directory" in text and "pass --resume" not in text, text


def test_a_map_that_was_not_written_pickles_with_its_result():
    # a pool's or Ray's worker sends its errors back pickled: the first MapNotWritten
    # raised a TypeError there instead (trial 41)
    import pickle

    from uavmeta.runner.runs import MapNotWritten

    err = MapNotWritten.of(OSError(28, "No space left on device", "/r/m.png"), {"G_mean": 0.5})
    back = pickle.loads(pickle.dumps(err))
    assert isinstance(back, OSError) and back.result == {"G_mean": 0.5}
    assert (back.errno, back.strerror, back.filename) == (28, "No space left on device", "/r/m.png")
    plain = pickle.loads(pickle.dumps(MapNotWritten.of(OSError("cannot draw"), {})))
    assert str(plain) == "cannot draw" and plain.errno is None
