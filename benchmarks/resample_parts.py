"""Where a resample-mode episode's time goes: the draws of its realization against the
rollout that uses it.

Run: ``python benchmarks/resample_parts.py [--batch 4096] [--seconds 3]``.

On one device (one core) and the `paper` preset's world (U = 300 users, N = 5 drones),
each row is one jitted program vmapped over a batch of keys, timed for `--seconds` after
a warm-up call, and printed in microseconds per episode and as a share of the rollout
row, which is the baseline run in the same process (the random feasible policy on one
fixed realization, as `bench env`'s fixed mode but without a network):

- the 2 U N threefry bits of the shadowing terms (`uavmeta._random.random_bits`);
- the 2 U N standard normals made of them (`uavmeta._random.normal`);
- the per-user draws (activity, request time, bits: two uniforms and a truncated normal);
- a whole realization (`sample_realization`: the draws and the rate table);
- a realization and its `EnvParams` (`make_env_params`);
- the rollout alone, and a realization, its `EnvParams` and the rollout (resample mode).

``bench env``'s resample figure is the last row's rate on every core. The last line is
JSON.
"""

from __future__ import annotations

import argparse
import json
from functools import partial

import jax
from _script import run_script

from uavmeta import _random
from uavmeta.config import load_config
from uavmeta.env.core import make_env_params, rollout
from uavmeta.env.policies import random_feasible_policy
from uavmeta.runner.bench import _rate
from uavmeta.scenario import sample_layout, sample_realization, sample_task


def _microseconds_per_item(fn, keys, seconds: float) -> float:
    """Mean wall time of ``jit(vmap(fn))(keys)`` per key, in microseconds (timed as `bench
    env` times its rows, after a warm-up call)."""
    items_per_s, _ = _rate(jax.jit(jax.vmap(fn)), lambda _: (keys,), keys.shape[0], seconds)
    return 1e6 / items_per_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=4096, help="episodes per call")
    ap.add_argument("--seconds", type=float, default=3.0, help="timing per row")
    args = ap.parse_args()
    cfg = load_config("paper")
    layout = sample_layout(jax.random.key(0), cfg.world)
    task = sample_task(jax.random.key(1), cfg)
    n_users, n_drones = layout.user_cluster.shape[0], layout.altitudes.shape[0]
    shape = (2, n_users, n_drones)
    env0 = make_env_params(layout, sample_realization(jax.random.key(2), layout, task, cfg), cfg)
    decisions = (cfg.world.n_drones, cfg.world.max_steps)
    play = partial(rollout, random_feasible_policy, None)

    def realization(key):
        return sample_realization(key, layout, task, cfg)

    def user_draws(key):
        k_a, k_t, k_b = jax.random.split(key, 3)
        return (
            _random.uniform(k_a, (n_users,)),
            _random.truncated_normal(k_t, -1.0, 1.0, (n_users,)),
            _random.uniform(k_b, (n_users,)),
        )

    def resample_episode(key):
        k_z, k_u = jax.random.split(key)
        env = make_env_params(layout, realization(k_z), cfg)
        return play(env, jax.random.uniform(k_u, decisions))

    rows = {
        f"shadowing bits (2 U N = {2 * n_users * n_drones})": lambda k: _random.random_bits(
            k, shape
        ),
        "shadowing normals (2 U N)": lambda k: _random.normal(k, shape),
        "per-user draws (3 U)": user_draws,
        "realization (draws and rate table)": realization,
        "realization and EnvParams": lambda k: make_env_params(layout, realization(k), cfg),
        "rollout on a fixed realization (baseline)": lambda k: play(
            env0, jax.random.uniform(k, decisions)
        ),
        "resample episode (realization, EnvParams, rollout)": resample_episode,
    }
    keys = jax.random.split(jax.random.key(3), args.batch)
    times = {name: _microseconds_per_item(fn, keys, args.seconds) for name, fn in rows.items()}
    base = times["rollout on a fixed realization (baseline)"]
    print(f"paper world, one device, batch {args.batch}: microseconds per episode")
    for name, us in times.items():
        print(f"{name:52s} {us:8.2f} us  {us / base:5.2f}x the rollout")
    print(json.dumps({"us_per_episode": times, "rollout_us": base}))


if __name__ == "__main__":
    run_script(main, "resample_parts")
