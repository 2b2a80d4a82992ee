"""A learner of the user's own trains through the library without being registered
(docs/extending.md), and the worked example of that page, `examples/rloo.py`, computes
what it says."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import re
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from _instances import experience, seed_env
from uavmeta.algos.networks import net_spec
from uavmeta.algos.train import make_train
from uavmeta.config import load_config

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "rloo.py"
TINY = [
    "world.n_drones=2",
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "network.actor_hidden=[8]",
    "network.critic_hidden=[8]",
]


@pytest.fixture(scope="module")
def rloo():
    spec = importlib.util.spec_from_file_location("rloo_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_leave_one_out_advantage_by_hand(rloo):
    # G = [0.2, 0.5, 0.8]: the others' means are 0.65, 0.5, 0.35, so A = [-0.45, 0, 0.45];
    # the advantages of a batch always sum to 0.
    adv = rloo.leave_one_out_advantage(jnp.array([0.2, 0.5, 0.8]))
    np.testing.assert_allclose(adv, [-0.45, 0.0, 0.45], atol=1e-6)
    g = jax.random.uniform(jax.random.key(0), (7,))
    assert abs(float(jnp.sum(rloo.leave_one_out_advantage(g)))) < 1e-5


def _experience(rloo, cfg, n_episodes: int):
    spec = net_spec(cfg)
    params = rloo.init_params(jax.random.key(1), spec)
    env = seed_env(jax.random.key(2), cfg)[2]
    pp = rloo.ALGO.policy_params(params, env)
    exp = experience(rloo.ALGO.policy(spec), pp, env, jax.random.key(3), n_episodes, spec)
    return spec, params, exp


def test_the_actor_gradient_follows_the_better_episodes(rloo):
    cfg = load_config("paper", TINY)
    spec, params, exp = _experience(rloo, cfg, 4)

    @jax.jit  # each function below is one program, not op by op
    def grads(exp):
        return jax.grad(lambda p: rloo.rloo_loss(p, exp, spec, 1.0)[0])(params)

    # Equal utilities: no episode is better than the others, so no gradient at all.
    flat = grads(dataclasses.replace(exp, utility=jnp.full_like(exp.utility, 0.5)))
    assert all(float(jnp.max(jnp.abs(x))) == 0.0 for x in jax.tree.leaves(flat))
    # Otherwise a small step along -gradient raises the log-probability of the best
    # episode's actions and lowers the worst one's.
    exp = dataclasses.replace(exp, utility=jnp.array([0.1, 0.4, 0.6, 0.9]))
    step = jax.tree.map(lambda p, g: p - 1e-2 * g, params, grads(exp))

    from uavmeta.algos.base import action_log_probs

    @jax.jit
    def episode_logp(p):
        logp, _ = action_log_probs(p["actor"], exp, spec)
        return jnp.sum(logp, axis=(1, 2))  # [E]

    change = episode_logp(step) - episode_logp(params)
    assert float(change[3]) > 0 > float(change[0])


def test_an_unregistered_learner_trains_through_make_train(rloo):
    cfg = load_config("paper", [*TINY, "train.episodes_per_iteration=4"])
    train = jax.jit(make_train(cfg, rloo.ALGO, iterations=3))
    params, metrics = train(jax.random.key(0))
    start = rloo.init_params(jax.random.fold_in(jax.random.key(0), 3), net_spec(cfg))
    assert jax.tree.structure(params) == jax.tree.structure(start)
    assert np.all(np.isfinite(metrics["G"])) and metrics["G"].shape == (3,)
    assert np.all(metrics["nonfinite"] == 0)
    again, metrics2 = train(jax.random.key(0))
    np.testing.assert_array_equal(metrics["G"], metrics2["G"])
    moved = [
        float(jnp.max(jnp.abs(a - b)))
        for a, b in zip(jax.tree.leaves(params), jax.tree.leaves(start), strict=True)
    ]
    assert max(moved) > 0


def test_an_unregistered_learner_needs_a_discount_in_the_config(rloo):
    cfg = load_config("paper", [*TINY, "algo.name=random"])
    with pytest.raises(ValueError, match="algo.name='random'.*no gamma"):
        make_train(cfg, rloo.ALGO)


def test_the_example_compares_with_vdrl_and_refuses_bad_flags(rloo, capsys):
    sets = sum([["--set", o] for o in TINY], [])
    out = rloo.main([*sets, "--seeds", "2", "--iterations", "4", "--episodes", "2"])
    printed = capsys.readouterr().out
    assert "rloo: final G" in printed and "vdrl: final G" in printed
    diff = out["rloo"]["final_G"] - out["vdrl"]["final_G"]
    assert out["difference"][0] == pytest.approx(float(np.mean(diff)))
    # E and the iterations come from the config unless their flags are given.
    seen = []

    def spy(cfg, algo, seeds, iterations=None):  # no training: the arguments are the test
        seen.append((cfg.train.episodes_per_iteration, iterations))
        return None, {"G": np.full((len(seeds), iterations), 0.5, np.float32)}

    train_seeds = rloo.train_seeds
    rloo.train_seeds = spy
    try:
        rloo.main([*sets, "--seeds", "1", "--set", "train.episodes_per_iteration=3",
                   "--set", "train.iterations=2"])  # fmt: skip
        rloo.main([*sets, "--seeds", "1", "--set", "train.iterations=2", "--episodes", "4"])
    finally:
        rloo.train_seeds = train_seeds
    assert seen == [(3, 2), (3, 2), (4, 2), (4, 2)]
    for argv, message in (
        (["--episodes", "1"], "--episodes: RLOO needs at least 2"),
        (["--set", "train.episodes_per_iteration=1", "--episodes", "1"], "RLOO needs at least 2"),
        (["--seeds", "0"], "--seeds: must be at least 1, got 0"),
        (["--set", "train.actr_lr=1"], "did you mean train.actor_lr"),
        (["--preset", "nope"], "unknown preset 'nope'"),
        (["--seeds", "two"], "argument --seeds: invalid int value: 'two'"),
        (["--seed", "2"], "unrecognized arguments: --seed 2"),  # no abbreviations
    ):
        with pytest.raises(SystemExit) as exit_info:
            rloo.main(argv)
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and len(err.strip().splitlines()) == 1, err
        assert message in err


def test_the_command_line_trains_evaluates_and_resumes_a_learner_of_ones_own(tmp_path):
    import hashlib
    import json
    import shutil

    from typer.testing import CliRunner

    from uavmeta.cli import app

    mine = tmp_path / "my_rloo.py"
    shutil.copy(EXAMPLE, mine)
    spec = f"{mine}:ALGO"
    sets = sum([["--set", o] for o in [*TINY, "train.episodes_per_iteration=2"]], [])
    run = tmp_path / "run"
    train = ["train", "--algo", spec, "--seeds", "2", "--iterations", "4", "--quiet", *sets]
    r = CliRunner()
    res = r.invoke(app, [*train, "--out", str(run)])
    assert res.exit_code == 0, res.output
    doc = json.loads((run / "run.json").read_text())
    assert doc["algo"] == spec and "algo.name=" not in " ".join(doc["overrides"])
    assert doc["algo_source_sha256"] == hashlib.sha256(mine.read_bytes()).hexdigest()
    res = r.invoke(app, ["evaluate", str(run), "--episodes", "3", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout.strip().splitlines()[-1])["algo"] == spec
    # --resume continues only with the code the run started with.
    doc["status"] = "running"
    (run / "run.json").write_text(json.dumps(doc))
    mine.write_text(mine.read_text() + "\n# edited\n")
    res = r.invoke(app, [*train, "--out", str(run), "--resume"])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --resume: "), res.stderr
    assert f"learner's source file {str(mine)!r} has changed" in lines[0]
    assert "cannot resume" in lines[0]
    # evaluate reads the policy with the code as it is now, and says so.
    doc["status"] = "complete"
    (run / "run.json").write_text(json.dumps(doc))
    res = r.invoke(app, ["evaluate", str(run), "--episodes", "3", "--json"])
    assert res.exit_code == 0, res.output
    assert f"note: the learner's file {str(mine)!r} has changed since" in res.stderr
    # A run whose learner no longer loads is refused with one line, naming the file.
    mine.unlink()
    doc["status"] = "complete"
    (run / "run.json").write_text(json.dumps(doc))
    res = r.invoke(app, ["evaluate", str(run)])
    assert res.exit_code == 2 and "no such file" in res.stderr, res.output
    for bad, message in (
        (f"{tmp_path / 'none.py'}:ALGO", "no such file"),
        (f"{EXAMPLE}:NOPE", "has no 'NOPE'"),
        (f"{EXAMPLE}:main", "'main' is a function, not a uavmeta.algos.base.Algorithm"),
        ("no_such_module_anywhere:ALGO", "cannot import 'no_such_module_anywhere'"),
        ("x.py:", "expected FILE.py:NAME or package.module:NAME"),
    ):
        res = r.invoke(app, ["train", "--algo", bad, "--out", str(tmp_path / "x"), *sets])
        assert res.exit_code == 2, (bad, res.output)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: --algo: "), res.stderr
        assert message in res.stderr, (bad, res.stderr)
    assert not (tmp_path / "x").exists()


def test_the_command_line_refuses_a_learner_the_config_cannot_train(tmp_path):
    from typer.testing import CliRunner

    from uavmeta.cli import app

    out = tmp_path / "new" / "run"
    sets = sum([["--set", o] for o in [*TINY, "algo.name=random"]], [])
    argv = ["train", "--algo", f"{EXAMPLE}:ALGO", "--seeds", "2", "--iterations", "5"]
    res = CliRunner().invoke(app, [*argv, *sets, "--out", str(out)])
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: algo.name='random'"), res.stderr
    assert "no gamma" in lines[0]
    assert not (tmp_path / "new").exists()  # not even the parent folder


def test_a_learner_file_imports_the_modules_beside_it(tmp_path):
    # As `python FILE.py` would: a learner split over two files loads from any folder.
    from uavmeta.algos import plugins

    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "my_helpers.py").write_text("from uavmeta.algos import vdrl\nBASE = vdrl.ALGO\n")
    (folder / "learner.py").write_text(
        "import dataclasses\nfrom my_helpers import BASE\n"
        "ALGO = dataclasses.replace(BASE, name='mine')\n"
    )
    assert plugins.load_algorithm(f"{folder / 'learner.py'}:ALGO").name == "mine"
    # first only while the file runs, then last: its functions may import helpers later,
    # but a file there named like an installed package (pandas.py) must not shadow it
    assert sys.path[-1] == str(folder)
    sys.path.remove(str(folder))


def test_an_edited_learner_file_is_imported_again_and_its_run_records_what_ran(tmp_path):
    # A notebook that edits its learner file trained the first version for the rest of
    # the session, while the run recorded the sha256 of the edited file (trial 36).
    from uavmeta.algos import plugins

    mine = tmp_path / "edited.py"
    first = "import dataclasses\nfrom uavmeta.algos import vdrl\n"
    mine.write_text(first + "ALGO = dataclasses.replace(vdrl.ALGO, name='v1')\n")
    spec = f"{mine}:ALGO"
    assert plugins.load_algorithm(spec).name == "v1"
    v1 = plugins.load_algorithm(spec)
    assert plugins.load_algorithm(spec) is v1  # unchanged: not imported again
    mine.write_text(first + "ALGO = dataclasses.replace(vdrl.ALGO, name='v2')\n")
    assert plugins.load_algorithm(spec).name == "v2"
    assert plugins.source_digest(spec) == hashlib.sha256(mine.read_bytes()).hexdigest()
    # an edit that does not import leaves the last good version in use, not half of it
    mine.write_text(first + "ALGO = dataclasses.replace(vdrl.ALGO, name='v3')\n1 / 0\n")
    with pytest.raises(ValueError, match="ZeroDivisionError"):
        plugins.load_algorithm(spec)
    mine.write_text(first + "ALGO = dataclasses.replace(vdrl.ALGO, name='v4')\n")
    mine.write_text(mine.read_text() + "raise KeyboardInterrupt\n")
    with pytest.raises(KeyboardInterrupt):
        plugins.load_algorithm(spec)
    name = next(k for k, m in sys.modules.items() if getattr(m, "__file__", "") == str(mine))
    assert sys.modules[name].ALGO.name == "v2"
    # compiled as Python compiles it, not with this package's `from __future__ import
    # annotations` (trial 37): annotations stay objects
    mine.write_text(
        first + "ALGO = vdrl.ALGO\ndef f(x: int) -> int: ...\nANN = f.__annotations__\n"
    )
    plugins.load_algorithm(spec)
    assert sys.modules[name].ANN == {"x": int, "return": int}


def test_a_learner_file_that_exits_on_import_is_refused_in_one_line(tmp_path):
    from typer.testing import CliRunner

    from uavmeta.algos import plugins
    from uavmeta.cli import app

    for n, body in enumerate(("raise SystemExit(0)", "import sys\nsys.exit(3)")):
        mine = tmp_path / f"exits{n}.py"
        mine.write_text(body + "\n")
        out = tmp_path / "x"
        res = CliRunner().invoke(app, ["train", "--algo", f"{mine}:ALGO", "--out", str(out)])
        assert res.exit_code == 2, (body, res.output)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: --algo: importing"), res.stderr
        assert "SystemExit" in lines[0] and str(mine) in lines[0]
        assert not out.exists()
    # Ctrl-C while importing still stops the command.
    mine = tmp_path / "interrupted.py"
    mine.write_text("raise KeyboardInterrupt\n")
    with pytest.raises(KeyboardInterrupt):
        plugins.load_algorithm(f"{mine}:ALGO")


def test_an_algorithm_with_a_field_that_is_no_function_is_refused_where_it_is_built():
    from uavmeta.algos import vdrl
    from uavmeta.algos.base import Algorithm

    ok = dict(init=vdrl.ALGO.init, policy=vdrl.ALGO.policy, policy_params=vdrl.ALGO.policy_params)
    with pytest.raises(TypeError, match="Algorithm.name: expected a non-empty string, got 3"):
        Algorithm(name=3, **ok)
    with pytest.raises(TypeError, match="Algorithm 'x': init must be a function, got str"):
        Algorithm(name="x", **{**ok, "init": "not a function"})
    with pytest.raises(TypeError, match="'x': loss must be a function or None, got int"):
        Algorithm(name="x", **ok, loss=42)
    assert dataclasses.replace(vdrl.ALGO, name="mine").learns


BROKEN_LEARNERS = """
from uavmeta.algos import vdrl
import dataclasses

def _scalar_loss(*args, **kwargs):
    return vdrl.ALGO.loss(*args, **kwargs)[0]

def _no_critic(key, spec):
    return {"actor": vdrl.ALGO.init(key, spec)["actor"]}

def _no_v0(*args, **kwargs):
    loss, aux = vdrl.ALGO.loss(*args, **kwargs)
    return loss, {k: v for k, v in aux.items() if k != "v0"}

def _raises(*args, **kwargs):
    raise ValueError("my own bug")

def _entropy_per_drone(*args, **kwargs):
    loss, aux = vdrl.ALGO.loss(*args, **kwargs)
    return loss, {**aux, "entropy": aux["v0_parts"]}  # [N] where [] is meant

def _parts_as_a_row(*args, **kwargs):
    loss, aux = vdrl.ALGO.loss(*args, **kwargs)
    return loss, {**aux, "v0_parts": aux["v0_parts"][None, :], "v0": aux["v0"][None]}

NOAUX = dataclasses.replace(vdrl.ALGO, name="noaux", loss=_scalar_loss)
NOCRITIC = dataclasses.replace(vdrl.ALGO, name="nocritic", init=_no_critic)
NOV0 = dataclasses.replace(vdrl.ALGO, name="nov0", loss=_no_v0)
RAISES = dataclasses.replace(vdrl.ALGO, name="raises", loss=_raises)
SHAPE = dataclasses.replace(vdrl.ALGO, name="shape", loss=_entropy_per_drone)
ROW = dataclasses.replace(vdrl.ALGO, name="row", loss=_parts_as_a_row)
"""


def _train_refusal(tmp_path, spec: str) -> str:
    """The one stderr line of `uavmeta train --algo spec` on the tiny world, which must
    exit 2 and write nothing."""
    from typer.testing import CliRunner

    from uavmeta.cli import app

    out = tmp_path / spec.rpartition(":")[2]
    sets = sum([["--set", o] for o in TINY], [])
    argv = ["train", "--algo", spec, "--seeds", "1", "--iterations", "2", *sets]
    res = CliRunner().invoke(app, [*argv, "--out", str(out)])
    assert res.exit_code == 2, (spec, res.output)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and not out.exists(), (spec, res.stderr)
    return lines[0]


def test_a_learner_that_breaks_its_contract_is_named_in_one_line_before_a_run_exists(tmp_path):

    mine = tmp_path / "broken.py"
    mine.write_text(BROKEN_LEARNERS)
    for name, message in (
        ("NOAUX", "loss must return (loss [], aux dict), got one array of shape ()"),
        ("NOCRITIC", "init must return a dict with 'actor' and 'critic'"),
        ("NOV0", "its update's aux lacks v0"),
        ("RAISES", f"ValueError: my own bug (at {mine}:16 in _raises)"),
        ("SHAPE", "its update's aux entry entropy has shape [2], expected []"),
        ("ROW", "its update's aux entry v0_parts has shape [1, 2], expected [2]"),
    ):
        line = _train_refusal(tmp_path, f"{mine}:{name}")
        assert line.startswith(f"error: --algo {mine}:{name}: one training iteration fails")
        assert message in line, (name, line)


CONFIGURED_LEARNERS = """
import dataclasses
from uavmeta.algos import vdrl

def _renamed(algorithm, opts):
    return dataclasses.replace(algorithm, name=f"{algorithm.name}-gamma-{opts.gamma}")

def _raises(algorithm, opts):
    raise RuntimeError("configure was called")

NAMED = dataclasses.replace(vdrl.ALGO, name="named", configure=_renamed)
RAISES = dataclasses.replace(vdrl.ALGO, name="raises", configure=_raises)
NONE = dataclasses.replace(vdrl.ALGO, name="none", configure=lambda a, o: None)
"""


def test_a_learner_of_ones_own_is_configured_by_the_config_s_algo_section(tmp_path):
    # Its configure runs with cfg.algo (the section its loss options read), as a library
    # learner's does; what it raises or returns wrongly is named in one line.

    from uavmeta.algos.train import configured_algorithm

    mine = tmp_path / "configured.py"
    mine.write_text(CONFIGURED_LEARNERS)
    cfg = load_config("paper", TINY)
    assert configured_algorithm(cfg, f"{mine}:NAMED").name == "named-gamma-1.0"
    for name, message in (
        ("RAISES", f"building the learner fails: RuntimeError: configure was called (at {mine}:9"),
        ("NONE", "configure must return an Algorithm, got NoneType"),
    ):
        assert message in _train_refusal(tmp_path, f"{mine}:{name}"), name


def test_make_train_names_an_algo_that_is_neither_a_name_nor_an_algorithm():
    cfg = load_config("paper", TINY)
    with pytest.raises(TypeError, match="algo: expected a learner's name .*, got a dict"):
        make_train(cfg, {"name": "vdrl"})


def test_the_python_api_names_a_bad_count_seed_world_or_parameter_tree(tmp_path):
    # From a notebook these ran nothing (iterations=0), truncated (2.5), or failed deep
    # inside vmap or XLA; each is now refused naming the argument, before any tracing.
    from uavmeta.algos.train import evaluate_params, train_seeds
    from uavmeta.env import instance_env_params
    from uavmeta.meta.tasks import run_key
    from uavmeta.runner import train_run
    from uavmeta.scenario.instance import generate_instance

    cfg = load_config("paper", [*TINY, "train.iterations=2"])
    with pytest.raises(ValueError, match="seeds: expected a sequence of integer seeds"):
        train_run(cfg, "vdrl", 2, tmp_path / "run")  # a TypeError of int() (trial 36)
    assert not (tmp_path / "run").exists()
    for bad in (0, -3, 2.5, "5", True):
        with pytest.raises(
            ValueError, match=rf"iterations: must be an integer of at least 1, got {bad!r}"
        ):
            make_train(cfg, iterations=bad)
    with pytest.raises(
        ValueError, match=r"seeds: expected a sequence of integer seeds \(range\(5\)"
    ):
        train_seeds(cfg, None, seeds=5)
    with pytest.raises(ValueError, match="seeds: none given"):
        train_seeds(cfg, None, seeds=[])
    # A 0-d integer array names a seed, as a Python int does (trial 24).
    assert np.array_equal(
        generate_instance(cfg, np.array(3)).clusters, generate_instance(cfg, 3).clusters
    )
    assert np.array_equal(
        jax.random.key_data(run_key(jnp.int32(3))), jax.random.key_data(run_key(3))
    )
    for bad in (2**32, 1.5, -1, True, jax.random.key(0)):  # 2**32 was seed 0's world
        with pytest.raises(
            ValueError,
            match=rf"seed: must be an integer in 0..2\*\*32-1, got {re.escape(repr(bad))}",
        ):
            generate_instance(cfg, bad)
        with pytest.raises(ValueError, match="seed: must be an integer"):
            run_key(bad)
    # A world of another K would train with k/K scaled by the config's K.
    other = instance_env_params(
        generate_instance(load_config("paper", [*TINY, "world.max_steps=5"]), 0)
    )
    with pytest.raises(
        ValueError, match=r"env: the world has N=2, C=3, K=5; the config has N=2, C=3, K=3"
    ):
        make_train(cfg, env=other)
    params, _ = train_seeds(cfg, None, seeds=range(2))
    with pytest.raises(ValueError, match=r"n_episodes: must be an integer of at least 1, got 0"):
        evaluate_params(cfg, None, params, range(2), n_episodes=0)
    with pytest.raises(ValueError, match="env: the world has"):
        evaluate_params(cfg, None, params, range(2), 2, env=other)
    one_seed = jax.tree.map(lambda x: x[0], params)
    with pytest.raises(
        ValueError, match=r"params\['actor'\]\[0\]\['b'\]: shape \[2, 8\], expected \[1, 2, 8\]"
    ):
        evaluate_params(cfg, None, one_seed, [0], n_episodes=2)
    with pytest.raises(ValueError, match=r"expected \[3, 2, 8\] \(a leading axis of 3 seed"):
        evaluate_params(cfg, None, params, range(3), n_episodes=2)
    with pytest.raises(ValueError, match="not the parameters of 'iac'"):
        evaluate_params(cfg, "iac", params, range(2), n_episodes=2)
    g, _ = evaluate_params(cfg, None, params, range(2), n_episodes=3)
    assert g.shape == (2, 3)
    for ignored in ({}, None, (), np.zeros(3)):  # a heuristic ignores its parameters
        assert evaluate_params(cfg, "greedy", ignored, range(2), n_episodes=2)[0].shape == (2, 2)
