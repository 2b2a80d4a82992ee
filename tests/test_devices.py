"""`uavmeta.algos.devices.over_devices`: seeds spread over host devices train as on one.

The two-device check runs in a subprocess (this very file, ``-k two_devices``) with
XLA asked for two host devices, since the device count is fixed at XLA's first use.
"""

from __future__ import annotations

import os
import re

import jax
import numpy as np
import pytest

from _subproc import run_pytest
from uavmeta._host import FAST_COMPILE_XLA_FLAGS, fast_compile
from uavmeta.algos.devices import host_devices, over_devices
from uavmeta.algos.train import make_trainer, seed_keys
from uavmeta.config import load_config

TINY = [
    "world.n_drones=2",
    "world.n_clusters=3",
    "world.users_per_cluster=4",
    "world.max_steps=3",
    "network.actor_hidden=[8]",
    "network.critic_hidden=[8]",
    "train.episodes_per_iteration=4",
]
SUBPROCESS = "UAVMETA_TEST_TWO_DEVICES"


def _compare_with_one_device(n_seeds: int, mode: str = "fixed") -> None:
    cfg = load_config("paper", [*TINY, f"tasks.mode={mode}"])
    trainer = make_trainer(cfg, "vdrl")
    state = jax.jit(jax.vmap(trainer.init))(seed_keys(range(n_seeds)))
    run = jax.vmap(lambda s: trainer.run(s, 3))
    one = jax.jit(run)(state)
    spread = over_devices(run)(state)
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(spread), strict=True):
        assert a.shape == b.shape
        if np.issubdtype(a.dtype, np.floating):
            np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)
        else:
            np.testing.assert_array_equal(a, b)
    metrics = one[1]
    assert float(np.std(metrics["G"])) > 0  # seeds differ, so a shuffle would show


def test_one_device_is_a_plain_jit():
    # In this process the device count is whatever XLA started with; cap it at one.
    f = over_devices(lambda x: x * 2.0, devices=1)
    np.testing.assert_array_equal(f(np.arange(3.0)), [0.0, 2.0, 4.0])


def test_host_devices_respects_an_existing_count(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=3")
    host_devices(7)
    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=3"
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_foo=1")
    host_devices(7)
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_foo=1 --xla_force_host_platform_device_count=7"


def test_the_cpu_count_is_the_cpus_this_process_may_use(monkeypatch):
    """A job given 4 cores of a 128-core node asked XLA for 128 host devices and
    recorded ``cpus: 128`` (trial 39): the count is the process's affinity."""
    from uavmeta import _host
    from uavmeta.runner.jobs import environment_info

    monkeypatch.delattr(os, "process_cpu_count", raising=False)  # Python 3.13+ has it
    monkeypatch.setattr(os, "cpu_count", lambda: 128)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 5, 6, 7}, raising=False)
    assert _host.cpu_count() == 4
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    host_devices()
    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=4"
    assert environment_info()["platform"]["cpus"] == 4
    monkeypatch.setattr(os, "process_cpu_count", lambda: 3, raising=False)
    assert _host.cpu_count() == 3  # Python 3.13's own answer first
    monkeypatch.delattr(os, "process_cpu_count")
    monkeypatch.delattr(os, "sched_getaffinity")  # macOS, Windows
    assert _host.cpu_count() == 128
    monkeypatch.setattr(os, "cpu_count", lambda: None)  # undeterminable
    assert _host.cpu_count() == 1


def test_fast_compile_adds_its_flags_once_and_keeps_a_given_level(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_foo=1")
    fast_compile()
    assert os.environ["XLA_FLAGS"] == f"--xla_cpu_foo=1 {FAST_COMPILE_XLA_FLAGS}"
    fast_compile()  # a second call adds nothing
    assert os.environ["XLA_FLAGS"] == f"--xla_cpu_foo=1 {FAST_COMPILE_XLA_FLAGS}"
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=3")
    fast_compile()
    assert os.environ["XLA_FLAGS"] == "--xla_backend_optimization_level=3"


@pytest.mark.skipif(not os.environ.get(SUBPROCESS), reason="runs in the two-device subprocess")
def test_two_devices_inner():
    assert jax.local_device_count() == 2
    _compare_with_one_device(3)  # padded to four seeds, two per device, the copy dropped
    _compare_with_one_device(2, "resample")
    with pytest.raises(ValueError, match="leading axis"):
        over_devices(lambda x, y: x + y[:, :1])(np.zeros((4, 1)), np.zeros((3, 2)))


@pytest.mark.slow  # a two-device subprocess that compiles training twice (minutes)
def test_two_devices_give_the_one_device_results():
    flags = re.sub(
        r"--xla_force_host_platform_device_count=\S+", "", os.environ.get("XLA_FLAGS", "")
    )
    env = dict(os.environ, **{SUBPROCESS: "1"})
    env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count=2".strip()
    proc = run_pytest(__file__, "two_devices_inner", env, timeout=900)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "1 passed" in proc.stdout, proc.stdout[-2000:]
