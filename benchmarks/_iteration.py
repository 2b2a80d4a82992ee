"""One training iteration's experience, built as `make_train` builds it, for the timing
benchmarks (update_roofline.py, stacked_layout.py, rollout_parts.py)."""

from __future__ import annotations

import jax

from uavmeta.algos.networks import net_spec
from uavmeta.algos.train import episode_batch, iteration_keys, seed_env, seed_keys


def experience_fn(cfg, trainer, policy=None):
    """``experience(key, params, i)``: the `Experience` of seed `key`'s iteration `i` with
    parameters `params` (leaves [E, N, K, ...], E = train.episodes_per_iteration), as
    `make_train` collects it. policy: the trainer's learner's (None), or another
    `uavmeta.env.core.Policy` taking no parameters (for example the random one)."""
    algo, spec = trainer.algorithm, net_spec(cfg)
    act = algo.policy(spec) if policy is None else policy

    def experience(key, params, i):
        world = seed_env(key, cfg)
        k_roll, k_real, _ = iteration_keys(key, i)
        pp = algo.policy_params(params, world[2]) if policy is None else None
        n = cfg.train.episodes_per_iteration
        return episode_batch(cfg, world, act, pp, k_real, k_roll, n, spec).experience

    return experience


def initial_state(trainer, n_seeds: int):
    """(seed keys [S], the trainer's initial state of seeds 0 .. S-1, leaves [S, ...])."""
    keys = seed_keys(range(n_seeds))
    return keys, jax.jit(jax.vmap(trainer.init))(keys)
