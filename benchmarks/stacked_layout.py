"""How the update applies the per-drone networks: one row axis or several, in one process.

The VD-RL update applies every drone's actor and critic to all the states of an
experience, ``obs [E, N, K, D]`` per seed. Two layouts of the same arithmetic:

- ``flat`` (the current design, `uavmeta.algos.networks.apply_stacked`): each drone's
  states flattened to one row axis ``[N, E K, D]``;
- ``nested`` (the design before it, `apply_stacked_reference`): the drone's states as
  they are, ``[N, E, K, D]``;
- ``transposed`` (tried, not adopted): ``flat`` with a custom gradient that keeps each
  layer's input transposed, ``[D, E K]``, for its weight gradient (``x^T @ g`` without
  a transposing copy in the backward pass, at the cost of one in the forward pass).

Both compute the same values; XLA on CPU runs the weight gradients (contractions over
the rows) faster over one axis than over two. The same VD-RL update and the same whole
training iteration (rollout and update, as `make_train` runs them) are traced once with
each layout and timed alternately, at S seeds x E episodes per iteration on one device.
Run: ``python benchmarks/stacked_layout.py [--quick]``; prints a table, then one JSON
line with the times and the ratios to ``flat`` (above 1: slower than ``flat``).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import jax
import jax.numpy as jnp
from _iteration import experience_fn, initial_state
from _script import run_script

from uavmeta.algos import networks, vdrl
from uavmeta.algos.networks import net_spec
from uavmeta.algos.train import make_trainer
from uavmeta.config import load_config

_ACT = {"tanh": jnp.tanh, "relu": jax.nn.relu, "elu": jax.nn.elu}


@jax.custom_vjp
def _dense(x, w, b):
    """x [R, D_in] @ w [D_in, D_out] + b, keeping x transposed for the weight gradient."""
    return x @ w + b


def _dense_fwd(x, w, b):
    return x @ w + b, (x.T, w)


def _dense_bwd(res, g):
    x_t, w = res
    return g @ w.T, x_t @ g, jnp.sum(g, axis=0)


_dense.defvjp(_dense_fwd, _dense_bwd)


def _apply_transposed(layers, x, activation="tanh", agent_axis=0):
    """`apply_stacked` (one row axis per drone) through `_dense`."""
    xs = jnp.moveaxis(x, agent_axis, 0)
    rows = xs.shape[1:-1]

    def mlp(p, h):
        for i, layer in enumerate(p):
            h = _dense(h, layer["w"], layer["b"])
            if i < len(p) - 1:
                h = _ACT[activation](h)
        return h

    out = jax.vmap(mlp)(layers, xs.reshape(xs.shape[0], math.prod(rows), xs.shape[-1]))
    return jnp.moveaxis(out.reshape(xs.shape[0], *rows, out.shape[-1]), 0, agent_axis)


LAYOUTS = {
    "flat": networks.apply_stacked,
    "nested": networks.apply_stacked_reference,
    "transposed": _apply_transposed,
}


def _programs(cfg, n_seeds: int, iterations: int) -> tuple[dict, tuple]:
    """Compiled (update, iterations) programs per layout, and their arguments."""
    trainer = make_trainer(cfg)
    update = trainer.algorithm.updater(cfg, net_spec(cfg))
    keys, state = initial_state(trainer, n_seeds)
    experience = experience_fn(cfg, trainer)
    exps = jax.jit(jax.vmap(lambda k, p: experience(k, p, 0)))(keys, state.params)
    args = (state.params, state.opt_state, exps, keys)
    programs = {}
    for name, apply in LAYOUTS.items():
        # the learners look the function up in these two modules when traced
        networks.apply_stacked = vdrl.apply_stacked = apply
        one = jax.jit(jax.vmap(lambda p, o, e, k: update.apply(p, o, e, k, 0)[:2]))
        run = jax.jit(jax.vmap(lambda s: trainer.run(s, iterations)))
        programs[name] = (one.lower(*args).compile(), run.lower(state).compile())
    networks.apply_stacked = vdrl.apply_stacked = LAYOUTS["flat"]
    return programs, (args, state)


def _mean_seconds(fn, *args, calls: int) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        jax.block_until_ready(fn(*args))
    return (time.perf_counter() - t0) / calls


def measure(n_seeds: int, episodes: int, iterations: int, rounds: int) -> dict:
    """Best seconds per update and per training iteration of each layout, alternating
    the layouts `rounds` times (so both see the same machine load)."""
    cfg = load_config("paper", [f"train.episodes_per_iteration={episodes}"])
    programs, (args, state) = _programs(cfg, n_seeds, iterations)
    best = {name: {"update_s": float("inf"), "iteration_s": float("inf")} for name in programs}
    for _ in range(rounds):
        for name, (one, run) in programs.items():
            b = best[name]
            b["update_s"] = min(b["update_s"], _mean_seconds(one, *args, calls=5))
            b["iteration_s"] = min(
                b["iteration_s"], _mean_seconds(run, state, calls=1) / iterations
            )
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one round of few iterations")
    args = ap.parse_args()
    rounds = 1 if args.quick else 5
    # (seeds, episodes, iterations per timed run): one device's share of `bench train`,
    # and `uavmeta train`'s paper setting (10 seeds, E = 1)
    cases = ((16, 64, 2 if args.quick else 3), (10, 1, 20 if args.quick else 100))
    out = {}
    print(f"{'seeds x episodes':>17} {'layout':>7} {'update ms':>10} {'iteration ms':>13}")
    for n_seeds, episodes, iterations in cases:
        best = measure(n_seeds, episodes, iterations, rounds)
        for name, b in best.items():
            print(
                f"{n_seeds:>8} x {episodes:<6} {name:>7} {1e3 * b['update_s']:10.1f} "
                f"{1e3 * b['iteration_s']:13.1f}"
            )
        case = f"{n_seeds}x{episodes}"
        out[case] = {f"{name}_{k}": v for name, b in best.items() for k, v in b.items()}
        for other in ("nested", "transposed"):
            for k in ("update", "iteration"):
                ratio = best[other][f"{k}_s"] / best["flat"][f"{k}_s"]
                out[case][f"{other}_over_flat_{k}"] = ratio
            print(
                f"{'':>17} {other} / flat: update {out[case][f'{other}_over_flat_update']:.2f}x, "
                f"iteration {out[case][f'{other}_over_flat_iteration']:.2f}x"
            )
    print(json.dumps(out))


if __name__ == "__main__":
    run_script(main, "stacked_layout")
