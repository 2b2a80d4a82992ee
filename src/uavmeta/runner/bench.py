"""The throughput benchmarks, side by side: ``uavmeta bench env`` and ``bench train``.

Each prints a table, then one JSON line whose figures include a baseline run in the
same process, so that the ratio means something on a shared, noisy machine.

`bench_env` (simulator, one config):

- ``jax fixed``: `fixed` mode as training uses it: R realizations prepared beforehand,
  each replayed by E episodes (batch R * E), a random-weight 2x64 tanh MLP policy over
  the drone's state with sampled actions, fresh uniforms every batch.
- ``jax resample``: every episode draws its own realization (requests and channel)
  inside the jitted program, with `uavmeta._random`'s draws; ``resample, jax.random``
  is the same with `jax.random`'s own code, the previous design (`resample_ratio`).
- ``reference``: `uavmeta.env.reference.simulate` with the random feasible decider.

`bench_train` (VD-RL): iterations/s at 32 seeds with 1 and 64 episodes per iteration,
the wall time of 10 seeds x 2000 iterations, and `train_episodes_per_s`: episodes of
experience per second, updates included, at 32 seeds x 64 episodes per iteration with
the seeds spread over the host devices (`uavmeta.algos.devices.over_devices`), against
the previous design (`actor_policy_reference` on one device, `train_ratio`).

Batches are split over every host device (`uavmeta.algos.devices.host_devices` sets
one per CPU the process may use; the command line does so at start-up).
"""

from __future__ import annotations

import dataclasses
import resource
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from uavmeta._io import to_json

__all__ = ["bench_env", "bench_train", "env_figures", "mlp_policy", "time_train"]


def mlp_policy(params, view, mask, u):
    """A shared tanh MLP policy over the drone's state, sampled by inverse CDF.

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


def _cpu_seconds() -> float:
    """CPU seconds this process has used (user + system, every thread)."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _rate(fn, make_args, batch: int, seconds: float) -> tuple[float, float]:
    """(items per second over at least `seconds` of calls, seconds of the first call)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*make_args(0)))
    first = time.perf_counter() - t0
    n, i, t0 = 0, 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        i += 1
        jax.block_until_ready(fn(*make_args(i)))
        n += batch
    return n / (time.perf_counter() - t0), first


_ENV_ROWS = ("fixed", "resample", "resample_jax_random", "reference")


def env_figures(
    cfg,
    *,
    realizations=64,
    episodes=64,
    seconds=5.0,
    ref_seconds=5.0,
    devices: int | None = None,
    prng_impl: str = "threefry2x32",
    rows=_ENV_ROWS,
) -> dict:
    """Measure the rows of `bench_env`; returns a dict of figures (episodes per second,
    seconds). `devices` caps the host devices used (default: all; 1 = one core);
    `prng_impl` names the generator of the per-batch keys (``threefry2x32``, ``rbg``).
    Rows left out of `rows` are reported as NaN."""
    from uavmeta import _random
    from uavmeta.algos.devices import over_devices
    from uavmeta.algos.networks import init_mlp
    from uavmeta.env.core import make_env_params, rollout
    from uavmeta.scenario import sample_layout, sample_realization, sample_task

    w = cfg.world
    n_dev = min(devices or jax.local_device_count(), jax.local_device_count())
    batch = realizations * episodes
    key = jax.random.key(0)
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
    run_one = partial(rollout, mlp_policy, pparams)
    uniforms_shape = (w.n_drones, w.max_steps)

    def fixed_batch(envs, keys):  # [R] realizations, each replayed by E episodes
        def per_realization(env, k):
            u = jax.random.uniform(k, (episodes, *uniforms_shape))
            return jnp.mean(jax.vmap(run_one, in_axes=(None, 0))(env, u).utility)

        return jax.vmap(per_realization)(envs, keys)

    def resample_batch(keys, rng):  # [R * E]: every episode its own realization
        def one(k):
            k_r, k_u = jax.random.split(k)
            real = sample_realization(k_r, layout, task, cfg, rng)
            env = make_env_params(layout, real, cfg)
            return run_one(env, jax.random.uniform(k_u, uniforms_shape)).utility

        return jax.vmap(one)(keys)

    def keys(i, n):
        return jax.random.split(jax.random.key(100 + i, impl=prng_impl), n)

    nan = (float("nan"), float("nan"))
    fixed = over_devices(fixed_batch, n_dev)
    figures = {}
    figures["fixed"] = (
        _rate(fixed, lambda i: (envs, keys(i, realizations)), batch, seconds)
        if "fixed" in rows
        else nan
    )
    for row, rng in (("resample", _random), ("resample_jax_random", jax.random)):
        run = over_devices(partial(resample_batch, rng=rng), n_dev)
        figures[row] = (
            _rate(run, lambda i: (keys(i, batch),), batch, seconds) if row in rows else nan
        )
    ref_rate = _reference_rate(cfg, ref_seconds) if "reference" in rows else float("nan")
    return {
        "jax_episodes_per_s": figures["fixed"][0],
        "resample_episodes_per_s": figures["resample"][0],
        "resample_baseline_episodes_per_s": figures["resample_jax_random"][0],
        "reference_episodes_per_s": ref_rate,
        "ratio": figures["fixed"][0] / ref_rate,
        "resample_ratio": figures["resample"][0] / figures["resample_jax_random"][0],
        "compile_s": figures["fixed"][1],
        "resample_compile_s": figures["resample"][1],
        "batch": batch,
        "devices": n_dev,
    }


def bench_env(cfg, preset: str = "paper", quick: bool = False) -> dict:
    """Print the table of `env_figures` and its JSON line; returns the figures."""
    from rich.table import Table

    from uavmeta._terminal import table_console

    seconds = 2.0 if quick else 8.0
    r = env_figures(cfg, seconds=seconds, ref_seconds=seconds)
    table = Table(
        title=f"uavmeta bench env ({preset}, batch {r['batch']}, {r['devices']} host device(s))"
    )
    for col in ("engine", "episodes/s", "vs reference", "first call s"):
        table.add_column(col, justify="right" if col != "engine" else "left")
    ref = r["reference_episodes_per_s"]
    rows = (
        ("jax fixed (64 realizations x 64 episodes)", "jax_episodes_per_s", "compile_s"),
        ("jax resample (fresh realization each)", "resample_episodes_per_s", "resample_compile_s"),
        ("jax resample, jax.random draws (before)", "resample_baseline_episodes_per_s", None),
    )
    for name, rate, first in rows:
        table.add_row(
            name, f"{r[rate]:,.0f}", f"{r[rate] / ref:.1f}x", f"{r[first]:.1f}" if first else "-"
        )
    table.add_row("reference (plain Python)", f"{ref:,.0f}", "1.0x", "-")
    table_console().print(table)
    print(
        f"resample: {r['resample_ratio']:.2f}x the jax.random draws in the same process",
        flush=True,
    )
    keys = (
        "jax_episodes_per_s",
        "resample_episodes_per_s",
        "resample_baseline_episodes_per_s",
        "resample_ratio",
        "reference_episodes_per_s",
        "ratio",
        "compile_s",
    )
    print(to_json({k: round(r[k], 3) for k in keys} | {"devices": r["devices"]}))
    return r


def _with_episodes(cfg, episodes: int):
    return cfg.model_copy(
        update={"train": cfg.train.model_copy(update={"episodes_per_iteration": episodes})}
    )


def time_train(
    cfg,
    algo,
    n_seeds: int,
    iterations: int,
    episodes: int,
    devices: int | None = 1,
    calls: int = 1,
) -> dict:
    """Time `iterations` training iterations of `n_seeds` seeds vmapped, `episodes`
    episodes per iteration, seeds spread over `devices` host devices (None: all).

    The first call compiles and runs; `calls` more calls run only. Returns seconds of
    the first call, of one later call (the fastest) and the CPU seconds it used (all
    threads; on a shared machine the steadier measure of work), iterations/s and
    episodes of experience/s of that call (one iteration = one update of every seed).
    """
    from uavmeta.algos.devices import over_devices
    from uavmeta.algos.train import make_trainer, seed_keys

    trainer = make_trainer(_with_episodes(cfg, episodes), algo)
    state = jax.jit(jax.vmap(trainer.init))(seed_keys(range(n_seeds)))
    run = over_devices(jax.vmap(lambda s: trainer.run(s, iterations)), devices)
    t0 = time.perf_counter()
    jax.block_until_ready(run(state))
    first = time.perf_counter() - t0
    best, cpu = float("inf"), float("inf")
    for _ in range(calls):
        t0, c0 = time.perf_counter(), _cpu_seconds()
        jax.block_until_ready(run(state))
        best = min(best, time.perf_counter() - t0)
        cpu = min(cpu, _cpu_seconds() - c0)
    name = algo if isinstance(algo, str) else algo.name
    return {
        "algo": name,
        "seeds": n_seeds,
        "episodes": episodes,
        "iterations": iterations,
        "devices": len(jax.local_devices()[: devices or None]),
        "first_call_s": first,
        "run_s": best,
        "cpu_s": cpu,
        "it_per_s": iterations / best,
        "episodes_per_s": n_seeds * episodes * iterations / best,
    }


def _previous_vdrl():
    """VD-RL with the rollout policy of the previous design (`actor_policy_reference`)."""
    from uavmeta.algos import vdrl
    from uavmeta.algos.networks import actor_policy_reference

    return dataclasses.replace(
        vdrl.ALGO,
        policy=lambda spec: partial(actor_policy_reference, (spec, False)),
        policy_params=lambda params, env: (params["actor"], env.mission_time),
    )


def bench_train(cfg, quick: bool = False) -> dict:
    """Print the training table, then one JSON line (see the module docstring)."""
    from rich.table import Table

    from uavmeta._terminal import table_console
    from uavmeta.algos.train import train_seeds

    iters = 100 if quick else 500
    big = 3 if quick else 8  # iterations per call at 32 seeds x 64 episodes
    calls = 1 if quick else 2
    timed = partial(time_train, cfg, n_seeds=32, calls=calls)
    rows = [
        ("vdrl", timed("vdrl", iterations=iters, episodes=1, devices=None)),
        ("previous design", timed(_previous_vdrl(), iterations=big, episodes=64, devices=1)),
        ("vdrl", timed("vdrl", iterations=big, episodes=64, devices=1)),
        ("vdrl", timed("vdrl", iterations=big, episodes=64, devices=None)),
    ]
    # 10 seeds x 2000 iterations as `uavmeta train` runs them today (`train_seeds`):
    # the first call compiles and runs, the second runs only.
    full_iters = 200 if quick else 2000
    times, cpu = [], 0.0
    for _ in range(2):
        t0, c0 = time.perf_counter(), _cpu_seconds()
        jax.block_until_ready(train_seeds(cfg, "vdrl", range(10), iterations=full_iters))
        times.append(time.perf_counter() - t0)
        cpu = _cpu_seconds() - c0
    table = Table(title=f"VD-RL training throughput ({jax.devices()[0].platform})")
    columns = ("design", "seeds", "episodes/it", "devices", "iterations", "first call s")
    for col in (*columns, "run s", "cpu s", "it/s", "episodes/s"):
        table.add_column(col, justify="left" if col == "design" else "right")
    for name, r in rows:
        table.add_row(
            name,
            str(r["seeds"]),
            str(r["episodes"]),
            str(r["devices"]),
            str(r["iterations"]),
            f"{r['first_call_s']:.2f}",
            f"{r['run_s']:.2f}",
            f"{r['cpu_s']:.2f}",
            f"{r['it_per_s']:.1f}",
            f"{r['episodes_per_s']:,.0f}",
        )
    table.add_row(
        "train_seeds",
        "10",
        "1",
        "1",
        str(full_iters),
        f"{times[0]:.2f}",
        f"{times[1]:.2f}",
        f"{cpu:.2f}",
        f"{full_iters / times[1]:.1f}",
        f"{10 * full_iters / times[1]:,.0f}",
    )
    table_console().print(table)
    base, one, best = rows[1][1], rows[2][1], rows[3][1]
    ratio = best["episodes_per_s"] / base["episodes_per_s"]
    print(
        f"32 seeds x 64 episodes: {ratio:.2f}x the previous design in the same process "
        f"({one['episodes_per_s'] / base['episodes_per_s']:.2f}x on one device; CPU seconds "
        f"{base['cpu_s'] / best['cpu_s']:.2f}x fewer)",
        flush=True,
    )
    doc = {
        "bench": "train",
        "quick": quick,
        "device": str(jax.devices()[0]),
        "devices": best["devices"],
        "vdrl_32seeds_1ep_it_per_s": rows[0][1]["it_per_s"],
        "vdrl_32seeds_64ep_it_per_s": best["it_per_s"],
        "vdrl_32seeds_1ep_compile_s": rows[0][1]["first_call_s"] - rows[0][1]["run_s"],
        "vdrl_10seeds_iterations": full_iters,
        "vdrl_10seeds_wall_s": times[0],
        "vdrl_10seeds_run_s": times[1],
        "train_episodes_per_s": best["episodes_per_s"],
        "train_baseline_episodes_per_s": base["episodes_per_s"],
        "train_one_device_episodes_per_s": one["episodes_per_s"],
        "train_ratio": ratio,
        "train_cpu_ratio": base["cpu_s"] / best["cpu_s"],
    }
    print(to_json(doc))
    return doc
