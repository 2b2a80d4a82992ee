"""A learner of your own, outside the package: REINFORCE with a leave-one-out baseline.

docs/extending.md walks through this file. The learner (RLOO, Kool et al. 2019) has
per-drone actors and no critic. Every decision of episode e is credited with that
episode's team utility G_e, less the mean G of the other E - 1 episodes of the same
iteration: ``A_e = G_e - mean_{e' != e} G_e'``. In fixed mode the E episodes replay the
same world, so the other episodes are a baseline that does not depend on episode e's
own actions. It needs E >= 2 episodes per iteration.

Run: ``python examples/rloo.py [--seeds 10] [--iterations 2000] [--episodes 16]
[--preset paper] [--set section.field=value ...]``. It trains RLOO and the default
VD-RL on the same seeds, with the same E and step sizes, and prints both final G and
their paired difference with a 95% interval.
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from uavmeta import load_config
from uavmeta.algos.base import (
    Algorithm,
    action_log_probs,
    loss_with_aux,
    mean_entropy,
)
from uavmeta.algos.losses import policy_gradient_loss
from uavmeta.algos.networks import actor_policy, drone_policy_params, init_stacked
from uavmeta.algos.train import train_seeds
from uavmeta.config import ConfigError
from uavmeta.runner.metrics import convergence_iteration, tail_mean
from uavmeta.stats import G_BOUNDS, mean_ci95


def leave_one_out_advantage(utility: jax.Array) -> jax.Array:
    """``A_e = G_e - mean_{e' != e} G_e'``: utility [E] (E >= 2) -> [E]."""
    n = utility.shape[0]
    return utility - (jnp.sum(utility) - utility) / (n - 1)


def init_params(key: jax.Array, spec) -> dict:
    """Per-drone actors (state D -> L logits, leaves [N, ...]) and no critic."""
    sizes = (spec.obs_dim, *spec.actor_hidden, spec.n_locations)
    actor = init_stacked(key, spec.n_drones, sizes, spec.init, spec.actor_out_scale)
    return {"actor": actor, "critic": {}}


def rloo_loss(params: dict, exp, spec, gamma, entropy_coef=0.0):
    """``-mean_E sum_{n,k} A_e log pi_n(a_{n,k} | s_{n,k}) - c H`` on an `Experience`
    [E, N, K, ...] -> (loss [], aux). `gamma` is unused: G_e is every decision's return."""
    del gamma
    if exp.utility.shape[0] < 2:
        raise ValueError("rloo: the leave-one-out baseline needs at least 2 episodes")
    adv = leave_one_out_advantage(exp.utility)[:, None, None]  # [E, 1, 1]
    logp, logits = action_log_probs(params["actor"], exp, spec)
    actor_loss = policy_gradient_loss(jnp.broadcast_to(adv, logp.shape), logp, exp.valid)
    entropy = mean_entropy(logits, exp, spec)
    no_values = jnp.zeros(logp.shape)
    return loss_with_aux(jnp.zeros(()), actor_loss, entropy, no_values, entropy_coef)


ALGO = Algorithm(
    name="rloo",
    init=init_params,
    policy=lambda spec: partial(actor_policy, (spec, False)),
    policy_params=drone_policy_params,
    loss=rloo_loss,
)
"""RLOO as an `Algorithm`: pass it wherever a learner's name goes (`make_train`,
`train_seeds`, `evaluate_params`)."""


def summarise(g: np.ndarray) -> dict:
    """Final G (mean of the last 10% of the iterations) and convergence iteration (None:
    not converged) of every seed's curve of G [S, I]."""
    return {
        "final_G": tail_mean(g),
        "converged": [convergence_iteration(c) for c in g],
    }


class _Parser(argparse.ArgumentParser):
    """argparse with the uavmeta CLI's error convention: one ``error: ...`` line on
    stderr and exit code 2 (argparse prints the usage lines too), and no abbreviated
    options (``--seed 2`` would silently mean ``--seeds 2``)."""

    def __init__(self, **kwargs):
        super().__init__(allow_abbrev=False, **kwargs)

    def error(self, message: str):
        """Print `message` as one ``error:`` line and exit with code 2."""
        print(f"error: {' '.join(str(message).splitlines())}", file=sys.stderr)
        sys.exit(2)


def main(argv: list[str] | None = None) -> dict:
    """Train RLOO and the default VD-RL on the same seeds and print their comparison.
    Returns ``{"rloo": summary, "vdrl": summary, "difference": (mean, lo, hi)}``."""
    ap = _Parser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper", help="preset name or YAML file")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0 .. S-1 (default 10)")
    ap.add_argument(
        "--iterations", type=int, default=None, help="default: the config's train.iterations"
    )
    ap.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="E, episodes per iteration (default: the config's train.episodes_per_iteration "
        "when it is at least 2, else 16)",
    )
    args = ap.parse_args(argv)
    for flag, value in (("--seeds", args.seeds), ("--iterations", args.iterations)):
        if value is not None and value < 1:
            ap.error(f"{flag}: must be at least 1, got {value}")
    try:
        cfg = load_config(args.preset, args.set)
        episodes = args.episodes
        if episodes is None:  # the paper's E = 1 is no choice for a leave-one-out baseline
            episodes = cfg.train.episodes_per_iteration
            episodes = episodes if episodes >= 2 else 16
        if episodes < 2:
            ap.error(f"--episodes: RLOO needs at least 2 episodes per iteration, got {episodes}")
        cfg = load_config(args.preset, [*args.set, f"train.episodes_per_iteration={episodes}"])
    except (ConfigError, OSError) as err:
        ap.error(str(err))
    iterations = args.iterations if args.iterations is not None else cfg.train.iterations
    if cfg.algo.name != "vdrl":
        ap.error(f"--preset: compares against VD-RL, but its algo.name is {cfg.algo.name!r}")
    seeds = list(range(args.seeds))
    out: dict = {}
    for name, algo in (("rloo", ALGO), ("vdrl", "vdrl")):
        t0 = time.perf_counter()
        _, metrics = train_seeds(cfg, algo, seeds, iterations=iterations)
        out[name] = summarise(np.asarray(jax.block_until_ready(metrics["G"])))
        mean, lo, hi = mean_ci95(out[name]["final_G"], G_BOUNDS)
        done = sum(c is not None for c in out[name]["converged"])
        print(
            f"{name}: final G {mean:.3f} [{lo:.3f}, {hi:.3f}], converged {done}/{len(seeds)}, "
            f"{time.perf_counter() - t0:.0f} s"
        )
    out["difference"] = mean_ci95(out["rloo"]["final_G"] - out["vdrl"]["final_G"])
    mean, lo, hi = out["difference"]
    print(f"rloo - vdrl, paired over {len(seeds)} seeds: {mean:+.3f} [{lo:+.3f}, {hi:+.3f}]")
    return out


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:  # nothing is written, so there is nothing to save
        print("rloo: interrupted", file=sys.stderr)
        sys.exit(130)
