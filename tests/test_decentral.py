"""Decentralised VD-RL: the per-drone loss is the joint loss split by drone, and N
learners that exchange only their batches and replies train exactly as the vmapped
trainer does (in-process here; on real Ray actors in test_ray.py)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from uavmeta.algos import vdrl
from uavmeta.algos.decentral import (
    drone_batch,
    drone_loss,
    drone_params,
    make_world,
    stack_drones,
    world_credit,
)
from uavmeta.algos.networks import net_spec
from uavmeta.algos.train import train_seeds
from uavmeta.config import load_config
from uavmeta.runner.decentral import actor_param_count, comms_sizes, train_decentralised
from uavmeta.runner.runs import load_run

TINY = [
    "world.n_drones=3",
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "world.area_radius=3000.0",
    "network.actor_hidden=[8]",
    "network.critic_hidden=[8]",
    "train.episodes_per_iteration=2",
    "train.entropy_coef=0.01",
    "train.iterations=6",
]


@pytest.fixture(scope="module")
def cfg():
    return load_config("paper", TINY)


def _experience(cfg, seed=0):
    """A team's parameters and a jitted 4-episode experience of seed `seed`'s world."""
    from uavmeta.algos.rollout import collect

    spec = net_spec(cfg)
    world = make_world(cfg)

    @jax.jit
    def build(key):
        _, _, env0 = world.init(key)
        params = vdrl.ALGO.init(jax.random.fold_in(key, 3), spec)
        pparams = (params["actor"], env0.mission_time)
        exp, _ = collect(vdrl.ALGO.policy(spec), pparams, env0, key, 4, spec)
        return params, exp

    params, exp = build(jax.random.key(seed))
    return spec, params, exp


def test_drone_losses_sum_to_the_joint_loss_and_give_its_gradient(cfg):
    spec, params, exp = _experience(cfg)
    c = cfg.train.entropy_coef

    @jax.jit
    def joint_and_split(params, exp):
        a = cfg.algo
        joint = jax.value_and_grad(vdrl.vdrl_loss, has_aux=True)(
            params, exp, spec, a.gamma, c, credit=a.credit, lam=a.lam
        )
        credit = world_credit(exp, cfg)
        split = [
            jax.value_and_grad(drone_loss, has_aux=True)(
                drone_params(params, n), drone_batch(exp, credit, n), spec, a.gamma, a.lam, c
            )
            for n in range(spec.n_drones)
        ]
        return joint, split

    ((joint, aux), g_joint), split = joint_and_split(params, exp)
    total = sum(loss_n for (loss_n, _), _ in split)
    np.testing.assert_allclose(total, joint, rtol=1e-5)
    for n, ((_, aux_n), _) in enumerate(split):
        # float32 sums in another order: about 20 ulps apart with jax 0.8-0.10.1 (trial 26),
        # as the loss and gradients above; a drone's wrong share would be far off
        np.testing.assert_allclose(aux_n["v0"], aux["v0_parts"][n], rtol=1e-5)
    g_split = stack_drones([g for _, g in split])
    for a, b in zip(jax.tree.leaves(g_split), jax.tree.leaves(g_joint), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
    # the credit is a team quantity: drone 0's changes when the others serve nobody
    credit = world_credit(exp, cfg)
    alone = dataclasses.replace(exp, mu=exp.mu.at[:, 1:].set(0.0))
    assert not np.allclose(world_credit(alone, cfg)[:, 0], credit[:, 0])


def test_step_credit_is_refused_by_name():
    cfg = load_config("paper", [*TINY, "algo.credit=step"])
    with pytest.raises(ValueError, match=r"algo\.credit='step'"):
        make_world(cfg)


def test_in_process_learners_match_the_vmapped_trainer(cfg, tmp_path):
    seeds = [0, 1]
    doc = train_decentralised(cfg, seeds, tmp_path / "run", in_process=True, progress=False)
    params, m = train_seeds(cfg, "vdrl", seeds)
    run = load_run(tmp_path / "run")
    table = run.metrics.sort_values(["seed", "iteration"])
    for name in ("G", "critic_loss", "actor_loss", "entropy", "v0", "grad_norm"):
        np.testing.assert_allclose(
            table[name].to_numpy().reshape(2, -1), m[name], rtol=2e-5, atol=1e-6, err_msg=name
        )
    np.testing.assert_allclose(
        table[["served_0", "served_1", "served_2"]].to_numpy().reshape(2, -1, 3),
        m["served"],
        atol=1e-6,
    )
    for a, b in zip(jax.tree.leaves(run.params), jax.tree.leaves(params), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
    assert doc["decentralised"] and doc["status"] == "complete"

    # what crossed the wire, per iteration: one call per drone, and the raw bytes of
    # each part are exactly the protocol's formula
    comms = pd.read_parquet(tmp_path / "run" / "comms.parquet")
    assert len(comms) == cfg.train.iterations
    spec = net_spec(cfg)
    sizes = comms_sizes(
        spec.n_drones,
        cfg.train.episodes_per_iteration,
        cfg.world.max_steps,
        spec.obs_dim,
        spec.n_locations,
        actor_param_count(cfg),
        seeds=len(seeds),
    )
    for part, expected in sizes.items():
        assert (comms[f"{part}_bytes"] == expected).all(), part
    assert (comms["messages"] == 2 * spec.n_drones).all()
    raw_down = sizes["experience"] + sizes["credit"]
    assert (comms["bytes_to_drones"] >= raw_down).all()
    assert (comms["bytes_to_drones"] < raw_down + 4096 * spec.n_drones).all()


def test_drone_batch_holds_only_its_own_trajectory(cfg):
    _, _, exp = _experience(cfg)
    credit = world_credit(exp, cfg)
    b1 = drone_batch(exp, credit, 1)
    np.testing.assert_array_equal(b1.action[:, 0], exp.action[:, 1])
    assert b1.obs.shape[1] == 1 and b1.mask.shape[1] == 1
    assert int(b1.team_decisions) == int(jnp.sum(exp.valid))


def _train(args):
    from typer.testing import CliRunner

    from uavmeta.cli import app

    return CliRunner().invoke(app, ["train", *map(str, args)])


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        (["--algo", "iac"], "--decentralised: needs --algo vdrl"),
        (["--set", "algo.credit=step"], "algo.credit='step'"),
    ],
)
def test_decentralised_cli_refusals_name_the_option(tmp_path, extra, expected):
    args = ["--decentralised", "--seeds", 1, "--out", tmp_path / "run"]
    args += [a for t in TINY for a in ("--set", t)] + extra
    res = _train(args)
    assert res.exit_code == 2, res.output
    assert expected in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_an_unreachable_address_is_refused_before_anything_is_written(tmp_path):
    import socket

    with socket.socket() as s:  # a local port where nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    args = ["--decentralised", "--address", f"127.0.0.1:{port}", "--seeds", 1]
    args += [a for t in TINY for a in ("--set", t)] + ["--out", tmp_path / "runs" / "addr"]
    res = _train(args)
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: --address '127.0.0.1:{port}': ")
    assert not (tmp_path / "runs").exists()


def test_evaluate_of_an_unfinished_decentralised_run_suggests_force_not_resume(tmp_path):
    import json

    from typer.testing import CliRunner

    from uavmeta.cli import app

    run = tmp_path / "run"
    run.mkdir()
    doc = {
        "kind": "train",
        "status": "interrupted",
        "decentralised": True,
        "command": "uavmeta train --algo vdrl --decentralised --out old",
    }
    (run / "run.json").write_text(json.dumps(doc))
    res = CliRunner().invoke(app, ["evaluate", str(run)])
    assert res.exit_code == 2, res.output
    line = res.stderr.strip()
    assert "--resume" not in line, line
    assert line.endswith(f"uavmeta train --algo vdrl --decentralised --out {run} --force"), line
    # the same command again without --force: its advice is --force too
    args = ["--decentralised", "--seeds", 1, "--out", run]
    res = _train(args + [a for t in TINY for a in ("--set", t)])
    assert res.exit_code == 2, res.output
    line = res.stderr.strip()
    assert "--resume" not in line and "decentralised run" in line and "--force" in line, line


class _FakeRayError(Exception):
    """Stands for ray.exceptions.RayError (ActorDiedError and kin) in `_DyingRay`."""


class _DyingRay:
    """A `ray` stand-in whose actors run in this process, and whose drone 1 dies on its
    second update, as a learner process killed mid-run (kill -9) or a stopped head."""

    exceptions = type("exceptions", (), {"RayError": _FakeRayError})

    def __init__(self):
        self.updates = 0

    def remote(self, **_):
        fake = self

        class Handle:
            def __init__(self, obj):
                self.obj = obj

            def __getattr__(self, method):
                def remote(*args):
                    def get():
                        if method == "update" and self.obj.drone == 1:
                            fake.updates += 1
                            if fake.updates == 2:
                                raise _FakeRayError("The actor died unexpectedly.")
                        return getattr(self.obj, method)(*args)

                    return get

                return type("Method", (), {"remote": staticmethod(remote)})

        return lambda cls: type("Actor", (), {"remote": staticmethod(lambda *a: Handle(cls(*a)))})

    def get(self, ref):
        return ref()

    def kill(self, actor):
        raise _FakeRayError("the actor is dead already")  # close() must not mind


def test_a_lost_learner_fails_in_one_line_and_marks_the_run_failed(tmp_path, monkeypatch):
    import contextlib
    import json

    from uavmeta.runner import decentral

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setattr(
        decentral, "ray_session", lambda address: contextlib.nullcontext(_DyingRay())
    )
    run = tmp_path / "run"
    args = ["--decentralised", "--seeds", 1, "--quiet", "--out", run]
    res = _train(args + [a for t in TINY for a in ("--set", t)])
    assert res.exit_code == 1, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("error: the learner of drone 1 failed in 'update' ("), lines
    assert "The actor died unexpectedly." in lines[0] and lines[0].endswith(" --force"), lines
    doc = json.loads((run / "run.json").read_text())
    assert doc["status"] == "failed" and "actor died" in doc["error"], doc
