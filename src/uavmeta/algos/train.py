"""The training loop: ``make_train(cfg, algo) -> train(key) -> (params, metrics)``.

``train`` is a pure, jittable function of one seed's key; iterations are a
`jax.lax.scan` and seeds are ``jax.jit(jax.vmap(train))(keys)`` (`train_seeds`).
An iteration collects ``cfg.train.episodes_per_iteration`` episodes with the current
policy and makes one update (nothing for the heuristics).

The world of a seed: unless an `EnvParams` is given, the key ``jax.random.key(seed)``
names the layout (``fold_in(key, 0)``), the task (1) and, in ``fixed`` mode, the one
realization that every episode replays (2), exactly as
`uavmeta.scenario.instance.generate_instance(cfg, seed)`. In ``resample`` mode every
episode draws a fresh realization of the seed's task. Parameters start from
``fold_in(key, 3)`` and the episodes' randomness from ``fold_in(key, 4)``.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax

from uavmeta.algos import iac, qmix, vdrl
from uavmeta.algos.base import Algorithm
from uavmeta.algos.heuristics import greedy_policy, random_feasible_policy, stay_home_policy
from uavmeta.algos.networks import NetSpec, net_spec
from uavmeta.algos.rollout import collect
from uavmeta.env.core import EnvParams, make_env_params
from uavmeta.scenario import sample_layout, sample_realization, sample_task

__all__ = [
    "ALGORITHMS",
    "episode_envs",
    "evaluate_params",
    "get_algorithm",
    "make_optimizer",
    "make_train",
    "seed_env",
    "seed_keys",
    "step_size",
    "train_seeds",
]


def _heuristic(name: str, policy, params_of_env) -> Algorithm:
    return Algorithm(
        name=name,
        init=lambda key, spec: {},
        policy=lambda spec: policy,
        policy_params=lambda params, env: params_of_env(env),
    )


ALGORITHMS: dict[str, Algorithm] = {
    "vdrl": vdrl.ALGO,
    "iac": iac.ALGO,
    "qmix": qmix.ALGO,
    "random": _heuristic("random", random_feasible_policy, lambda env: None),
    "greedy": _heuristic("greedy", greedy_policy, lambda env: env.flight_time),
    "stay_home": _heuristic("stay_home", stay_home_policy, lambda env: None),
}
"""Name -> `Algorithm` (the learners and the heuristic baselines)."""


def get_algorithm(algo: str | Algorithm) -> Algorithm:
    """An `Algorithm` by name (see `ALGORITHMS`) or passed through; ValueError if unknown."""
    if isinstance(algo, Algorithm):
        return algo
    try:
        return ALGORITHMS[algo]
    except KeyError:
        raise ValueError(
            f"algo: unknown algorithm {algo!r}; allowed: {', '.join(ALGORITHMS)}"
        ) from None


def step_size(lr: float, tc) -> Callable:
    """The step-size schedule ``i -> alpha_i`` of `TrainConfig` `tc` (see `lr_schedule`)."""
    if tc.lr_schedule == "constant":
        return optax.constant_schedule(lr)
    tau = tc.lr_decay_iterations
    return lambda i: lr / (1.0 + i / tau)


def make_optimizer(lr: float, tc) -> optax.GradientTransformation:
    """Adam (default) or plain SGD with the decaying step size of `step_size`.

    Adam is element-wise, so one Adam over the stacked per-drone networks is exactly N
    independent per-drone Adams.
    """
    sched = step_size(lr, tc)
    return optax.adam(sched) if tc.optimizer == "adam" else optax.sgd(sched)


def seed_keys(seeds) -> jax.Array:
    """Typed PRNG keys ``jax.random.key(s)`` for the integer seeds [S] -> [S]."""
    return jax.vmap(jax.random.key)(jnp.asarray(seeds, jnp.uint32))


def seed_env(key: jax.Array, cfg):
    """(`Layout`, `Task`, `EnvParams` of the fixed realization) of one seed's key."""
    layout = sample_layout(jax.random.fold_in(key, 0), cfg.world)
    task = sample_task(jax.random.fold_in(key, 1), cfg)
    real = sample_realization(jax.random.fold_in(key, 2), layout, task, cfg)
    return layout, task, make_env_params(layout, real, cfg)


def episode_envs(key: jax.Array, cfg, layout, task, env0: EnvParams, n_episodes: int):
    """The worlds of a batch of `n_episodes` episodes: `env0` itself in ``fixed`` mode
    (every episode replays it), or in ``resample`` mode a tree with a leading axis E of
    fresh realizations of `task` on `layout`, drawn from `key`."""
    if cfg.tasks.mode != "resample":
        return env0
    reals = jax.vmap(sample_realization, in_axes=(0, None, None, None))(
        jax.random.split(key, n_episodes), layout, task, cfg
    )
    return jax.vmap(make_env_params, in_axes=(None, 0, None))(layout, reals, cfg)


def _nan_aux(n_drones: int) -> dict:
    nan = jnp.asarray(jnp.nan, jnp.float32)
    return {
        "critic_loss": nan,
        "actor_loss": nan,
        "entropy": nan,
        "v0": nan,
        "v0_parts": jnp.full((n_drones,), jnp.nan, jnp.float32),
    }


def make_train(
    cfg,
    algo: str | Algorithm = "vdrl",
    env: EnvParams | None = None,
    iterations: int | None = None,
    progress: Callable | None = None,
    progress_every: int = 50,
):
    """Build ``train(key) -> (params, metrics)`` for config `cfg` and algorithm `algo`.

    `env`: one fixed world for every seed (for example from
    `uavmeta.env.core.instance_env_params`); by default each seed's key draws its own
    (module docstring). `iterations` overrides ``cfg.train.iterations``. `progress`, a
    host function of the iteration index, is called (through `jax.debug.callback`)
    every `progress_every` iterations, for progress bars; it must not affect results.

    ``metrics`` has one entry per iteration I: ``G`` [I] (mean over the iteration's
    episodes), ``served`` [I, N] (each drone's share of the users, sum = G),
    ``v0`` [I] (V(S_0)), ``v0_parts`` [I, N] (V_n(s_{n,0})), ``critic_loss``,
    ``actor_loss``, ``entropy`` [I] (NaN for heuristics). Vmap over keys for seeds.
    """
    algorithm = get_algorithm(algo)
    tc = cfg.train
    n_iter = int(iterations if iterations is not None else tc.iterations)
    n_ep = tc.episodes_per_iteration
    spec: NetSpec = net_spec(cfg)
    resample = cfg.tasks.mode == "resample"
    if env is not None and resample:
        raise ValueError("tasks.mode: 'resample' needs a task; pass no env to make_train")
    opt_a, opt_c = make_optimizer(tc.actor_lr, tc), make_optimizer(tc.critic_lr, tc)
    policy = algorithm.policy(spec)

    def train(key: jax.Array):
        layout, task, env_fixed = seed_env(key, cfg)
        env0 = env if env is not None else env_fixed
        params = algorithm.init(jax.random.fold_in(key, 3), spec)
        opt_state = (
            (opt_a.init(params["actor"]), opt_c.init(params["critic"])) if algorithm.learns else ()
        )

        def iteration(carry, i):
            params, opt_state = carry
            if progress is not None:
                jax.lax.cond(
                    i % progress_every == 0, lambda: jax.debug.callback(progress, i), lambda: None
                )
            k_it = jax.random.fold_in(jax.random.fold_in(key, 4), i)
            k_roll, k_real = jax.random.split(k_it)
            env_i = episode_envs(k_real, cfg, layout, task, env0, n_ep)
            pparams = algorithm.policy_params(params, env0)
            exp, _ = collect(policy, pparams, env_i, k_roll, n_ep, spec, batched_env=resample)
            if algorithm.learns:
                grad_fn = jax.value_and_grad(algorithm.loss, has_aux=True)
                (_, aux), grads = grad_fn(
                    params, exp, spec, tc.gamma, tc.entropy_coef, **algorithm.loss_options(tc)
                )
                ua, sa = opt_a.update(grads["actor"], opt_state[0], params["actor"])
                uc, sc = opt_c.update(grads["critic"], opt_state[1], params["critic"])
                params = {
                    **params,
                    "actor": optax.apply_updates(params["actor"], ua),
                    "critic": optax.apply_updates(params["critic"], uc),
                }
                opt_state = (sa, sc)
            else:
                aux = _nan_aux(spec.n_drones)
            metrics = {
                "G": jnp.mean(exp.utility),
                "served": jnp.mean(jnp.sum(exp.mu, axis=-1), axis=0),
                **aux,
            }
            return (params, opt_state), metrics

        (params, _), metrics = jax.lax.scan(iteration, (params, opt_state), jnp.arange(n_iter))
        return params, metrics

    return train


def train_seeds(
    cfg,
    algo: str | Algorithm,
    seeds,
    env: EnvParams | None = None,
    iterations: int | None = None,
    progress: Callable | None = None,
):
    """Train every seed at once: ``jit(vmap(train))(seed_keys(seeds))``.

    Returns (params with a leading seed axis S, metrics with leaves [S, I, ...]).
    """
    train = make_train(cfg, algo, env=env, iterations=iterations, progress=progress)
    return jax.jit(jax.vmap(train))(seed_keys(seeds))


def evaluate_params(
    cfg,
    algo: str | Algorithm,
    params,
    seeds,
    n_episodes: int,
    eval_seed: int = 0,
    env: EnvParams | None = None,
):
    """G of `n_episodes` fresh episodes per seed with the given (trained) parameters.

    params: leading seed axis S (as returned by `train_seeds`; ``{}`` for heuristics).
    Episodes run in the seed's world (the fixed realization; a fresh one per episode in
    ``resample`` mode) with uniforms from ``fold_in(key(seed), 10**6 + eval_seed)``, so
    the numbers are a pure function of (config, params, seeds, eval_seed).
    Returns (G [S, E], the episodes of the first seed as an `Episode` batch [E, ...]).
    """
    algorithm = get_algorithm(algo)
    spec = net_spec(cfg)
    policy = algorithm.policy(spec)
    resample = cfg.tasks.mode == "resample"

    def one(key, p):
        layout, task, env_fixed = seed_env(key, cfg)
        env0 = env if env is not None else env_fixed
        k = jax.random.fold_in(key, 10**6 + eval_seed)
        k_roll, k_real = jax.random.split(k)
        env_e = episode_envs(k_real, cfg, layout, task, env0, n_episodes)
        exp, ep = collect(
            policy,
            algorithm.policy_params(p, env0),
            env_e,
            k_roll,
            n_episodes,
            spec,
            batched_env=resample,
        )
        return exp.utility, ep

    g, eps = jax.jit(jax.vmap(one))(seed_keys(seeds), params)
    return g, jax.tree.map(lambda x: x[0], eps)
