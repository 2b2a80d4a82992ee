"""Where one VD-RL iteration's time goes, and how far its update is from this core's
matmul speed.

Run: ``python benchmarks/update_roofline.py [--seeds 16] [--episodes 64] [--iterations 5]``.

On one device (one core) and the `paper` preset, times per iteration: the rollout of the
E episodes of every seed, the update (loss, gradient and Adam step on those episodes) and
the whole iteration as `make_train` runs it, each as a `jax.lax.scan` over iterations
inside one jit, compilation excluded. XLA's cost analysis gives the update's
floating-point operations; dividing by its time gives the rate it runs at, printed
against two plain float32 matmuls timed in the same process: one of the update's shapes
without the per-(seed, drone) batch ([S E N K, 64] @ [64, 64]) and a square 1024^3, and
the three products of one batched layer (forward; weight gradient with the activations
row-major, as autodiff stores them, and feature-major). The last line is JSON. The
defaults (16 seeds x 64 episodes) are one device's share of `uavmeta bench train`'s 32
seeds x 64 episodes on a 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
from _iteration import experience_fn, initial_state
from _script import run_script

from uavmeta.algos.networks import net_spec
from uavmeta.algos.train import make_trainer
from uavmeta.config import load_config


def _seconds(fn, *args, repeats: int = 3) -> float:
    """Best wall time of ``fn(*args)`` over `repeats` calls after one warm-up call."""
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def _matmul_gflops(rows: int, inner: int, cols: int) -> float:
    """GFLOP/s of a plain float32 [rows, inner] @ [inner, cols] on the default device."""
    k1, k2 = jax.random.split(jax.random.key(0))
    a = jax.random.normal(k1, (rows, inner))
    b = jax.random.normal(k2, (inner, cols))
    mm = jax.jit(lambda a, b: a @ b)
    return 2.0 * rows * inner * cols / _seconds(mm, a, b, repeats=10) / 1e9


def _batched_gflops(batch: int, rows: int, width: int) -> dict[str, float]:
    """GFLOP/s of the three products of a batch of dense layers [rows, width] @ [width,
    width] (one per seed and drone): the forward product, the weight gradient with the
    activations stored row-major ([batch, rows, width], as autodiff gets them) and the
    same gradient with them stored feature-major ([batch, width, rows])."""
    k1, k2, k3 = jax.random.split(jax.random.key(1), 3)
    x = jax.random.normal(k1, (batch, rows, width))
    g = jax.random.normal(k2, (batch, rows, width))
    w = jax.random.normal(k3, (batch, width, width))
    xt, gt = jnp.swapaxes(x, 1, 2).copy(), jnp.swapaxes(g, 1, 2).copy()
    flop = 2.0 * batch * rows * width * width
    cases = {
        "forward": (lambda x, w: jnp.einsum("bmk,bkn->bmn", x, w), x, w),
        "weight gradient, row-major": (lambda x, g: jnp.einsum("bmk,bmn->bkn", x, g), x, g),
        "weight gradient, feature-major": (
            lambda x, g: jnp.einsum("bkm,bnm->bkn", x, g),
            xt,
            gt,
        ),
    }
    return {
        name: flop / _seconds(jax.jit(f), a, b, repeats=10) / 1e9
        for name, (f, a, b) in cases.items()
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--iterations", type=int, default=5, help="iterations per timing")
    args = ap.parse_args()
    n_it = args.iterations
    cfg = load_config("paper", [f"train.episodes_per_iteration={args.episodes}"])
    trainer = make_trainer(cfg)
    update = trainer.algorithm.updater(cfg, net_spec(cfg))
    keys, state = initial_state(trainer, args.seeds)
    experience = experience_fn(cfg, trainer)
    exps = jax.jit(jax.vmap(lambda k, p: experience(k, p, 0)))(keys, state.params)

    def rollouts(key, params):
        def body(total, i):
            return total + jnp.sum(experience(key, params, i).utility), None

        return jax.lax.scan(body, 0.0, jnp.arange(n_it))[0]

    def updates(params, opt_state, exp, key):
        def body(carry, i):
            p, o = carry
            p, o, _ = update.apply(p, o, exp, key, i)
            return (p, o), None

        return jax.lax.scan(body, (params, opt_state), jnp.arange(n_it))[0]

    rollout_s = _seconds(jax.jit(jax.vmap(rollouts)), keys, state.params) / n_it
    update_s = (
        _seconds(jax.jit(jax.vmap(updates)), state.params, state.opt_state, exps, keys) / n_it
    )
    whole_s = _seconds(jax.jit(jax.vmap(lambda s: trainer.run(s, n_it))), state) / n_it
    one_update = jax.jit(jax.vmap(lambda p, o, e, k: update.apply(p, o, e, k, 0)[:2]))
    cost = one_update.lower(state.params, state.opt_state, exps, keys).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    flops = float(cost["flops"])
    states = args.seeds * args.episodes * cfg.world.n_drones * cfg.world.max_steps
    hidden = cfg.network.actor_hidden[0]
    plain = _matmul_gflops(states, hidden, hidden)
    square = _matmul_gflops(1024, 1024, 1024)
    # one network per (seed, drone), each over its E K decision slots
    networks, slots = args.seeds * cfg.world.n_drones, args.episodes * cfg.world.max_steps
    batched = _batched_gflops(networks, slots, hidden)
    update_rate = flops / update_s / 1e9
    episodes = args.seeds * args.episodes
    print(f"{args.seeds} seeds x {args.episodes} episodes per iteration, one device")
    print(f"rollout          {1e3 * rollout_s:8.1f} ms per iteration")
    print(f"update           {1e3 * update_s:8.1f} ms per iteration ({flops / 1e9:.2f} GFLOP)")
    print(
        f"whole iteration  {1e3 * whole_s:8.1f} ms per iteration "
        f"({episodes / whole_s:,.0f} episodes/s)"
    )
    print(f"update rate      {update_rate:8.1f} GFLOP/s")
    print(f"plain matmul     {plain:8.1f} GFLOP/s ([{states}, {hidden}] @ [{hidden}, {hidden}])")
    print(f"square matmul    {square:8.1f} GFLOP/s (1024^3)")
    for name, rate in batched.items():
        print(f"batched {name:31s} {rate:6.1f} GFLOP/s")
    print(
        f"update at the plain matmul's rate: {1e3 * flops / plain / 1e9:.1f} ms, "
        f"at most {episodes / (flops / plain / 1e9):,.0f} episodes/s on this core "
        "with a rollout that cost nothing"
    )
    print(
        json.dumps(
            {
                "seeds": args.seeds,
                "episodes_per_iteration": args.episodes,
                "rollout_ms": 1e3 * rollout_s,
                "update_ms": 1e3 * update_s,
                "iteration_ms": 1e3 * whole_s,
                "update_gflop": flops / 1e9,
                "update_gflops_per_s": update_rate,
                "plain_matmul_gflops_per_s": plain,
                "square_matmul_gflops_per_s": square,
                "update_over_plain_matmul": update_rate / plain,
                "batched_gflops_per_s": batched,
            }
        )
    )


if __name__ == "__main__":
    run_script(main, "update_roofline")
