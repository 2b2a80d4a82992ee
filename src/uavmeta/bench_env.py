"""Throughput of the batched jitted rollout against the plain-Python reference.

`uavmeta bench env` runs this; `benchmarks/bench_env.py` is the same as a script.
Rows, all on one config in one process:

- ``jax fixed``: `fixed` mode as training uses it: R realizations prepared beforehand,
  each replayed by E episodes (batch R * E), a random-weight 2x64 tanh MLP policy over
  the SPEC observation with sampled actions, fresh uniforms every batch.
- ``jax resample``: every episode draws its own realization (requests and channel)
  inside the jitted program.
- ``reference``: `uavmeta.env.reference.simulate` with the random feasible decider.

With two or more XLA host devices (see `host_devices`) the batch is split across
them with `jax.pmap`, one core each.
"""

from __future__ import annotations

import os
import time
from functools import partial

import numpy as np

__all__ = ["host_devices", "mlp_policy", "run_env_benchmark"]


def host_devices(n: int | None = None) -> None:
    """Ask XLA for `n` host devices (default: the CPU count), one per core.

    Must run before jax is imported; does nothing if XLA_FLAGS already sets a count.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = n or os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()


def mlp_policy(params, view, mask, u):
    """A shared tanh MLP policy over the SPEC observation, sampled by inverse CDF.

    params: ``{"T": T in seconds, "layers": uavmeta.algos.networks.init_mlp(...)}``.
    """
    from uavmeta.algos.networks import mlp_apply
    from uavmeta.env.core import observation
    from uavmeta.env.policies import masked_categorical

    x = observation(view.location, view.departure, params["T"], mask.shape[-1])
    return masked_categorical(mlp_apply(params["layers"], x, "tanh"), mask, u)


def _reference_rate(cfg, seconds: float) -> float:
    """Episodes per second of the reference on freshly generated instances."""
    from uavmeta.env.reference import simulate, uniform_feasible_decider
    from uavmeta.scenario.instance import generate_instance

    rng = np.random.default_rng(0)
    insts = [generate_instance(cfg, s) for s in range(4)]
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        inst = insts[n % len(insts)]
        u = rng.random((inst.n_drones, inst.max_steps))
        simulate(inst, uniform_feasible_decider(u))
        n += 1
    return n / (time.perf_counter() - t0)


def run_env_benchmark(
    cfg,
    *,
    realizations=64,
    episodes=64,
    seconds=5.0,
    ref_seconds=5.0,
    devices: int | None = None,
    prng_impl: str = "threefry2x32",
    rows=("fixed", "resample", "reference"),
):
    """Measure the rows; returns a dict of figures (episodes per second, seconds).

    `devices` caps the host devices used (default: all; 1 = a plain jit on one core);
    `prng_impl` names the generator of the per-batch keys (``threefry2x32``, ``rbg``).
    Rows left out of `rows` are reported as NaN.
    """
    import jax
    import jax.numpy as jnp

    from uavmeta.algos.networks import init_mlp
    from uavmeta.env.core import make_env_params, rollout
    from uavmeta.scenario import sample_layout, sample_realization, sample_task

    w = cfg.world
    n_dev = min(devices or jax.local_device_count(), jax.local_device_count())
    batch = realizations * episodes
    if realizations % n_dev:
        n_dev = 1
    key = jax.random.key(0)
    batch_key = lambda i: jax.random.key(100 + i, impl=prng_impl)  # noqa: E731
    layout = sample_layout(jax.random.fold_in(key, 1), w)
    task = sample_task(jax.random.fold_in(key, 2), cfg)
    r_keys = jax.random.split(jax.random.fold_in(key, 3), realizations)
    reals = jax.vmap(lambda k: sample_realization(k, layout, task, cfg))(r_keys)
    envs = jax.vmap(lambda r: make_env_params(layout, r, cfg))(reals)
    pparams = {
        "T": jnp.asarray(w.mission_time, jnp.float32),
        "layers": init_mlp(
            jax.random.fold_in(key, 4), (w.n_clusters + 2, 64, 64, w.n_clusters + 1)
        ),
    }
    run_one = partial(rollout, mlp_policy)

    def fixed_batch(pp, envs, key):  # envs [R_local, ...]; E episodes replay each
        r_local = envs.flight_time.shape[0]
        u = jax.random.uniform(key, (r_local, episodes, w.n_drones, w.max_steps))
        per_real = jax.vmap(run_one, in_axes=(None, None, 0))
        eps = jax.vmap(per_real, in_axes=(None, 0, 0))(pp, envs, u)
        return jnp.mean(eps.utility)

    def resample_batch(pp, key):  # every episode draws its own realization
        n_local = batch // n_dev
        keys = jax.random.split(key, n_local)

        def one(k):
            k_r, k_u = jax.random.split(k)
            env = make_env_params(layout, sample_realization(k_r, layout, task, cfg), cfg)
            return run_one(pp, env, jax.random.uniform(k_u, (w.n_drones, w.max_steps)))

        return jnp.mean(jax.vmap(one)(keys).utility)

    if n_dev > 1:
        shard = lambda x: x.reshape(n_dev, x.shape[0] // n_dev, *x.shape[1:])  # noqa: E731
        envs_in = jax.tree.map(shard, envs)
        devs = jax.local_devices()[:n_dev]
        fixed = jax.pmap(fixed_batch, in_axes=(None, 0, 0), devices=devs)
        resample = jax.pmap(resample_batch, in_axes=(None, 0), devices=devs)
        keys_for = lambda k: jax.random.split(k, n_dev)  # noqa: E731
    else:
        envs_in = envs
        fixed, resample = jax.jit(fixed_batch), jax.jit(resample_batch)
        keys_for = lambda k: k  # noqa: E731

    def measure(fn, *args):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args, keys_for(batch_key(0))))
        compile_s = time.perf_counter() - t0
        n, t0, i = 0, time.perf_counter(), 0
        while time.perf_counter() - t0 < seconds:
            i += 1
            jax.block_until_ready(fn(*args, keys_for(batch_key(i))))
            n += batch
        return n / (time.perf_counter() - t0), compile_s

    nan = (float("nan"), float("nan"))
    fixed_rate, compile_s = measure(fixed, pparams, envs_in) if "fixed" in rows else nan
    resample_rate, resample_compile = measure(resample, pparams) if "resample" in rows else nan
    ref_rate = _reference_rate(cfg, ref_seconds) if "reference" in rows else float("nan")
    return {
        "jax_episodes_per_s": fixed_rate,
        "resample_episodes_per_s": resample_rate,
        "reference_episodes_per_s": ref_rate,
        "ratio": fixed_rate / ref_rate,
        "compile_s": compile_s,
        "resample_compile_s": resample_compile,
        "batch": batch,
        "devices": n_dev,
    }
