"""Where a training rollout's time goes: the actor against the simulator, with and without
a seed axis on the actor's weights.

Run: ``python benchmarks/rollout_parts.py [--rounds 3]``.

On one device (one core) and the `paper` preset, each row
rolls out 1,024 episodes of the seeds' own worlds (`episode_batch`, as an iteration of
`make_train` does), jitted and vmapped over seeds, and prints microseconds per episode:

- with the default VD-RL's actors (`drone_table`, the design the rollout uses), laid out
  as 16 seeds x 64 episodes (one device's share of `bench train`), 4 x 256 and 1 x 1,024;
- with the random feasible policy (no network; the simulator's own cost), the same three
  ways.

The actor's share is its row minus the random policy's. With a seed axis, every seed's
small per-event matmul runs on its own inside the event loop; one seed with 1,024
episodes makes one larger matmul per event. The rows alternate `--rounds` times and the
best of each is kept. The last line is JSON.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
from _iteration import experience_fn, initial_state
from _script import run_script

from uavmeta.algos.heuristics import random_feasible_policy
from uavmeta.algos.train import make_trainer
from uavmeta.config import load_config

EPISODES = 1024
LAYOUTS = ((16, 64), (4, 256), (1, 1024))  # seeds x episodes per seed


def _program(cfg, n_seeds: int, actor: bool):
    """(compiled rollout of every seed's episodes -> total G, its arguments)."""
    trainer = make_trainer(cfg)
    keys, state = initial_state(trainer, n_seeds)
    params = state.params
    experience = experience_fn(cfg, trainer, None if actor else random_feasible_policy)
    fn = jax.jit(jax.vmap(lambda key, p: jnp.sum(experience(key, p, 0).utility)))
    return fn.lower(keys, params).compile(), (keys, params)


def _seconds(fn, args, calls: int = 5) -> float:
    jax.block_until_ready(fn(*args))
    t0 = time.perf_counter()
    for _ in range(calls):
        jax.block_until_ready(fn(*args))
    return (time.perf_counter() - t0) / calls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3, help="alternations of the rows")
    args = ap.parse_args()
    if args.rounds < 1:
        ap.error(f"--rounds: must be at least 1, got {args.rounds}")
    programs = {}
    for n_seeds, per_seed in LAYOUTS:
        cfg = load_config("paper", [f"train.episodes_per_iteration={per_seed}"])
        for actor in (True, False):
            programs[(n_seeds, per_seed, actor)] = _program(cfg, n_seeds, actor)
    best = dict.fromkeys(programs, float("inf"))
    for _ in range(args.rounds):
        for name, (fn, fn_args) in programs.items():
            best[name] = min(best[name], _seconds(fn, fn_args))
    print(f"{'seeds x episodes':>17} {'actor us/ep':>12} {'random us/ep':>13} {'actor share':>12}")
    out = {}
    for n_seeds, per_seed in LAYOUTS:
        actor_us = 1e6 * best[(n_seeds, per_seed, True)] / EPISODES
        random_us = 1e6 * best[(n_seeds, per_seed, False)] / EPISODES
        print(
            f"{n_seeds:>8} x {per_seed:<6} {actor_us:12.1f} {random_us:13.1f} "
            f"{actor_us - random_us:12.1f}"
        )
        out[f"{n_seeds}x{per_seed}"] = {
            "actor_us_per_episode": actor_us,
            "random_us_per_episode": random_us,
        }
    print(json.dumps(out))


if __name__ == "__main__":
    run_script(main, "rollout_parts")
