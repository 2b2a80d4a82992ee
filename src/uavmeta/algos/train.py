"""The training loop: ``make_train(cfg, algo) -> train(key) -> (params, metrics)``.

The algorithm and its options are the config's ``algo`` section; `algo` may name
another algorithm than ``cfg.algo.name`` only while that section holds nothing but its
defaults, and then that algorithm runs with its own defaults (`resolve_config`).

``train`` is a pure, jittable function of one seed's key; iterations are a
`jax.lax.scan` and seeds are ``jax.jit(jax.vmap(train))(keys)`` (`train_seeds`).
An iteration collects ``cfg.train.episodes_per_iteration`` episodes with the current
policy and makes one update (nothing for the heuristics).

Long runs go through `make_trainer` instead: ``init(key) -> TrainState`` and
``run(state, n) -> (state, metrics)``, which advances any number of iterations from any
state. Iteration i draws its randomness from ``fold_in(fold_in(key, 4), i)`` with i the
absolute index held in the state, so running 2000 iterations in one scan or in chunks
of any size, with a checkpoint between chunks, gives the same numbers bit for bit.

The world of a seed: unless an `EnvParams` is given, the key ``jax.random.key(seed)``
names the layout (``fold_in(key, 0)``), the task (1) and, in ``fixed`` mode, the one
realization that every episode replays (2), with the same keys and draws as
`uavmeta.scenario.instance.generate_instance(cfg, seed)` (equal to float32 rounding, not
bit for bit: that function runs the draws op by op, training inside one compiled
program, and XLA rounds the two differently). In ``resample`` mode every
episode draws a fresh realization of the seed's task. Parameters start from
``fold_in(key, 3)`` and the episodes' randomness from ``fold_in(key, 4)``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from uavmeta._pytree import pytree_dataclass
from uavmeta.algos import iac, ppo, qmix, vdrl
from uavmeta.algos.base import Algorithm, make_optimizer, step_size
from uavmeta.algos.heuristics import greedy_policy, random_feasible_policy, stay_home_policy
from uavmeta.algos.networks import NetSpec, net_spec
from uavmeta.algos.plugins import is_spec, load_algorithm, source_digest
from uavmeta.algos.rollout import collect
from uavmeta.config import EVAL_SEED_LIMIT, EVALUATION_STREAM, SEED_LIMIT
from uavmeta.env.core import EnvParams, make_env_params
from uavmeta.scenario import sample_realization
from uavmeta.scenario.worlds import seed_layout, seed_realization, seed_task

__all__ = [
    "ALGORITHMS",
    "CACHED_PROGRAMS",
    "NONFINITE_QUANTITIES",
    "EpisodeBatch",
    "TrainState",
    "Trainer",
    "check_count",
    "check_env_matches",
    "clear_compiled_programs",
    "configured_algorithm",
    "episode_batch",
    "episode_envs",
    "evaluate_params",
    "evaluate_worlds",
    "evaluation_keys",
    "get_algorithm",
    "iteration_keys",
    "make_optimizer",
    "make_train",
    "make_trainer",
    "resolve_config",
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
    "ippo": ppo.IPPO,
    "mappo": ppo.MAPPO,
    "random": _heuristic("random", random_feasible_policy, lambda env: None),
    "greedy": _heuristic("greedy", greedy_policy, lambda env: env.flight_time),
    "stay_home": _heuristic("stay_home", stay_home_policy, lambda env: None),
}
"""Name -> `Algorithm` (the learners and the heuristic baselines). A new algorithm is one
entry here and its options section in `uavmeta.config.ALGO_CONFIGS` and `AlgoConfig`."""


def get_algorithm(algo: str | Algorithm) -> Algorithm:
    """An `Algorithm` by name (see `ALGORITHMS`), by ``FILE.py:NAME`` or
    ``package.module:NAME`` (a learner of the user's own, `uavmeta.algos.plugins`), or
    passed through; ValueError if unknown."""
    if isinstance(algo, Algorithm):
        return algo
    if is_spec(algo):
        return load_algorithm(algo)
    try:
        return ALGORITHMS[algo]
    except KeyError:
        raise ValueError(
            f"algo: unknown algorithm {algo!r}; allowed: {', '.join(ALGORITHMS)}"
        ) from None


def resolve_config(cfg, algo: str | Algorithm | None = None):
    """`cfg` with its ``algo`` section set for algorithm `algo` (a new `Config`; `cfg` is
    not changed).

    None or ``cfg.algo.name``: `cfg` itself. Another name: that algorithm's default
    options (`uavmeta.config.algo_defaults`) when ``cfg.algo`` holds only the defaults of
    its own algorithm; otherwise ValueError, since the options set would be dropped
    silently. An `Algorithm` whose name has no options section, and a learner of the
    user's own named ``FILE.py:NAME`` (`uavmeta.algos.plugins`), pass `cfg` through.
    """
    from uavmeta.config import ALGO_CONFIGS, algo_defaults

    if algo is not None and not isinstance(algo, str | Algorithm):
        raise TypeError(
            f"algo: expected a learner's name or a uavmeta.algos.base.Algorithm, got a "
            f"{type(algo).__name__}"
        )
    if is_spec(algo):  # a learner of the user's own: no options section of its own
        load_algorithm(algo)
        return cfg
    name = algo.name if isinstance(algo, Algorithm) else algo
    if name is None or name == cfg.algo.name:
        return cfg
    if name not in ALGO_CONFIGS:
        if isinstance(algo, Algorithm):
            return cfg
        get_algorithm(name)  # the registry's message names the allowed ones
    if cfg.algo != algo_defaults(cfg.algo.name):
        changed = {
            k: v
            for k, v in cfg.algo.model_dump().items()
            if v != getattr(algo_defaults(cfg.algo.name), k)
        }
        raise ValueError(
            f"algo: asked for {name!r} but the config sets {cfg.algo.name} options "
            f"{changed}; set algo.name={name} and its own options in the config instead"
        )
    return cfg.model_copy(update={"algo": algo_defaults(name)})


def configured_algorithm(cfg, algo: str | Algorithm | None = None) -> Algorithm:
    """The `Algorithm` that trains under `cfg` for `algo` (default ``cfg.algo.name``):
    the registry's entry configured by the options of ``resolve_config(cfg, algo).algo``
    (for example IAC with separate networks). A learner of the user's own is configured
    by the config's ``algo`` section too, the one its loss options read."""
    cfg = resolve_config(cfg, algo)
    algorithm = get_algorithm(algo if algo is not None else cfg.algo.name)
    return algorithm.configured(cfg.algo)


def seed_keys(seeds) -> jax.Array:
    """Typed PRNG keys ``jax.random.key(s)`` for the integer seeds [S] -> [S]; a seed
    outside 0..2**32-1 is a `ValueError` (it would wrap around or overflow)."""
    values = np.asarray(seeds)
    if values.ndim != 1:  # `seeds=5` would be one seed numbered 5, or fail inside vmap
        raise ValueError(
            f"seeds: expected a sequence of integer seeds (range(5) for five), got {seeds!r}"
        )
    integral = values.dtype.kind in "iu"
    if values.size and not (integral and values.min() >= 0 and values.max() < SEED_LIMIT):
        raise ValueError(f"seeds: each must be an integer in 0..2**32-1, got {seeds!r}")
    return jax.vmap(jax.random.key)(jnp.asarray(values, jnp.uint32))


def _batch_keys(seeds) -> jax.Array:
    """`seed_keys` of the seeds a batch trains or evaluates at once; `ValueError` for
    none (a batch of zero seeds would run and return empty results)."""
    keys = seed_keys(seeds)
    if not len(keys):
        raise ValueError("seeds: none given; name at least one seed")
    return keys


def check_count(name: str, value) -> int:
    """`value` as a Python int when it is an integer >= 1 (iterations, episodes, seeds
    of a Python call), else `ValueError` naming `name` and the value: a float or a bool
    would be truncated silently, and 0 or less would run nothing or fail inside XLA."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name}: must be an integer of at least 1, got {value!r}")
    return int(value)


def seed_env(key: jax.Array, cfg, env: EnvParams | None = None):
    """The world ``(Layout, Task, EnvParams of the fixed realization)`` of one seed's key
    (module docstring). A given `env` replaces the fixed realization (one world for every
    seed); the layout and task stay the seed's."""
    layout, task = seed_layout(key, cfg), seed_task(key, cfg)
    if env is not None:
        return layout, task, env
    real = seed_realization(key, layout, task, cfg)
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


@pytree_dataclass
class EpisodeBatch:
    """One batch of E episodes: the worlds they ran in and what happened."""

    envs: EnvParams  # env0 (``fixed``) or E fresh realizations, leaves [E, ...] (``resample``)
    experience: Any  # `uavmeta.algos.rollout.Experience`, leaves [E, N, K, ...]
    episodes: Any  # `uavmeta.env.core.Episode` batch, leaves [E, ...]


def episode_batch(
    cfg,
    world: tuple,
    policy,
    policy_params,
    k_real: jax.Array,
    k_roll: jax.Array,
    n_episodes: int,
    spec: NetSpec,
) -> EpisodeBatch:
    """Build the worlds of `n_episodes` episodes and run `policy` in them.

    `world` is ``(layout, task, env0)``, a seed's (`seed_env`) or a given task's. The
    worlds are `episode_envs` drawn from `k_real` (env0 itself in ``fixed`` mode), the
    decisions' uniforms come from `k_roll` (`uavmeta.algos.rollout.collect`).
    `policy_params` are the algorithm's ``policy_params(params, env0)``. Training,
    evaluation, the trajectory map and meta-training all build their episodes here.
    """
    layout, task, env0 = world
    envs = episode_envs(k_real, cfg, layout, task, env0, n_episodes)
    resample = cfg.tasks.mode == "resample"
    exp, ep = collect(policy, policy_params, envs, k_roll, n_episodes, spec, batched_env=resample)
    return EpisodeBatch(envs=envs, experience=exp, episodes=ep)


def iteration_keys(key: jax.Array, iteration) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(k_roll, k_real, k_update) of training iteration `iteration` (absolute index, [] int)
    of the seed's `key`: a split of ``fold_in(fold_in(key, 4), iteration)``."""
    k_it = jax.random.fold_in(jax.random.fold_in(key, 4), iteration)
    k_roll, k_real, k_upd = jax.random.split(k_it, 3)
    return k_roll, k_real, k_upd


def evaluation_keys(key: jax.Array, eval_seed: int = 0) -> tuple[jax.Array, jax.Array]:
    """(k_roll, k_real) of the evaluation episodes of the seed's `key`: a split of
    ``fold_in(key, EVALUATION_STREAM + eval_seed)`` (`uavmeta.config`: 10**6), a stream
    no training iteration uses. eval_seed: 0..EVAL_SEED_LIMIT-1 (2**32 - 10**6 - 1, so
    that the stream fits 32 bits), else `ValueError`."""
    if isinstance(eval_seed, int | np.integer) and not 0 <= eval_seed < EVAL_SEED_LIMIT:
        raise ValueError(f"eval_seed: must be in 0..{EVAL_SEED_LIMIT - 1}, got {eval_seed}")
    k_roll, k_real = jax.random.split(jax.random.fold_in(key, EVALUATION_STREAM + eval_seed))
    return k_roll, k_real


NONFINITE_QUANTITIES = ("loss", "gradient", "parameters")
"""Bit i of the ``nonfinite`` metric is set when quantity i held a NaN or inf after the
iteration's update (bit 0: a loss, bit 1: the gradient, bit 2: the parameters)."""


def _nan_aux(n_drones: int) -> dict:
    nan = jnp.asarray(jnp.nan, jnp.float32)
    return {
        "critic_loss": nan,
        "actor_loss": nan,
        "entropy": nan,
        "v0": nan,
        "v0_parts": jnp.full((n_drones,), jnp.nan, jnp.float32),
        "grad_norm": nan,
    }


def _check_update_aux(name: str, aux, n_drones: int) -> None:
    """TypeError, while tracing, when an update's aux lacks what the metrics record, or
    holds it in another shape (every entry [] but v0_parts [N])."""
    want = _nan_aux(n_drones)
    missing = sorted(set(want) - set(aux)) if isinstance(aux, dict) else sorted(want)
    said = (
        "the loss's aux reports critic_loss, actor_loss, entropy, v0 [] and v0_parts [N]: "
        "uavmeta.algos.base.loss_with_aux builds them"
    )
    if missing == ["grad_norm"]:  # what the update adds, not the loss
        raise TypeError(
            f"algo {name!r}: its update's aux lacks grad_norm (an Update adds the global "
            "L2 norm of the gradient [], e.g. optax.global_norm, to the loss's aux: "
            "uavmeta.algos.base.gradient_update does)"
        )
    if missing:
        raise TypeError(f"algo {name!r}: its update's aux lacks {', '.join(missing)} ({said})")
    for key, expected in want.items():  # a wrong shape would fail only when the run ends
        shape = tuple(jnp.shape(aux[key]))
        # a scalar may come as [1] (the metrics flatten it); v0_parts must be [N]
        fine = math.prod(shape) == 1 if expected.shape == () else shape == expected.shape
        if not fine:
            raise TypeError(
                f"algo {name!r}: its update's aux entry {key} has shape {list(shape)}, "
                f"expected {list(expected.shape)} ({said}, with N = {n_drones})"
            )


def _all_finite(tree) -> jax.Array:
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.asarray(True)


def _nonfinite_code(aux: dict, params) -> jax.Array:
    """The ``nonfinite`` bit field of `NONFINITE_QUANTITIES` for one update -> [] int32."""
    loss_bad = ~(jnp.isfinite(aux["critic_loss"]) & jnp.isfinite(aux["actor_loss"]))
    grad_bad = ~jnp.isfinite(aux["grad_norm"])
    params_bad = ~_all_finite(params)
    return (
        loss_bad.astype(jnp.int32)
        + 2 * grad_bad.astype(jnp.int32)
        + 4 * params_bad.astype(jnp.int32)
    )


@pytree_dataclass
class TrainState:
    """Everything one seed's training carries from one iteration to the next.

    Plain arrays only (the key is stored as raw key data), so a checkpoint is a flat
    list of arrays. Vmapped over seeds every leaf gains a leading axis S.
    """

    params: Any  # parameter tree of the algorithm ({} for heuristics)
    opt_state: Any  # optimiser state of its `Update` (() for heuristics)
    key_data: jax.Array  # [2] uint32 raw data of the seed's PRNG key
    iteration: jax.Array  # [] int32 iterations completed


@dataclasses.dataclass(frozen=True)
class Trainer:
    """The training of one seed as two pure, jittable functions (vmap them over seeds).

    - ``init(key) -> TrainState`` (iteration 0)
    - ``run(state, n, limit=None) -> (state, metrics)``: `n` more iterations (a static
      int), metrics with leaves [n, ...] as in `make_train`; with `limit`, iterations
      whose index is `limit` or more leave the state unchanged (their metrics are junk).
    """

    init: Callable[[jax.Array], TrainState]
    run: Callable[..., tuple[TrainState, dict]]
    algorithm: Algorithm
    iterations: int  # the configured number of iterations, train.iterations


def check_env_matches(env: EnvParams, cfg) -> None:
    """`ValueError` unless the world `env` has the config's drones N, clusters C and
    flights K (``cfg.world``): the networks are built from the config, the rollout from
    the world, so a world with another K would train with the drone state's ``k/K``
    scaled by the wrong K, and another N or C fail inside vmap."""
    n_clusters, _, n_drones = np.shape(env.delay)[-3:]
    have = (int(n_drones), int(n_clusters), int(env.max_steps))
    w = cfg.world
    want = (w.n_drones, w.n_clusters, w.max_steps)
    if have != want:
        raise ValueError(
            "env: the world has N={}, C={}, K={}; the config has N={}, C={}, K={} (build "
            "the config with the world's world.n_drones, world.n_clusters and "
            "world.max_steps)".format(*have, *want)
        )


def make_trainer(
    cfg,
    algo: str | Algorithm | None = None,
    env: EnvParams | None = None,
    *,
    world: tuple | None = None,
    init_params: Any = None,
) -> Trainer:
    """Build the `Trainer` of config `cfg` and algorithm `algo` (see the module docstring;
    default ``cfg.algo.name``; another name follows `resolve_config`).

    `env`: one fixed world for every seed (for example from
    `uavmeta.env.core.instance_env_params`); by default each seed's key draws its own.
    `world`: ``(layout, task, env0)`` used instead of the seed's world, in either mode
    (meta-learning trains on given tasks; the arrays may be traced, e.g. vmapped).
    `init_params`: a parameter tree to start from instead of ``algorithm.init``.
    """
    algorithm = configured_algorithm(cfg, algo)
    cfg = resolve_config(cfg, algo)
    tc = cfg.train
    n_ep = tc.episodes_per_iteration
    spec: NetSpec = net_spec(cfg)
    resample = cfg.tasks.mode == "resample"
    if env is not None and resample:
        raise ValueError("tasks.mode: 'resample' needs a task; pass no env to make_train")
    if env is not None:
        check_env_matches(env, cfg)
    update = algorithm.updater(cfg, spec) if algorithm.learns else None
    policy = algorithm.policy(spec)

    def world_of(key):
        return world if world is not None else seed_env(key, cfg, env)

    def init(key: jax.Array) -> TrainState:
        if init_params is not None:
            params = init_params
        else:
            params = algorithm.init(jax.random.fold_in(key, 3), spec)
        opt_state = update.init(params) if update is not None else ()
        return TrainState(
            params=params,
            opt_state=opt_state,
            key_data=jax.random.key_data(key),
            iteration=jnp.zeros((), jnp.int32),
        )

    def iteration(layout, task, env0, key, carry: TrainState, _):
        params, opt_state, i = carry.params, carry.opt_state, carry.iteration
        k_roll, k_real, k_upd = iteration_keys(key, i)
        pparams = algorithm.policy_params(params, env0)
        world = (layout, task, env0)
        exp = episode_batch(cfg, world, policy, pparams, k_real, k_roll, n_ep, spec).experience
        if update is not None:
            params, opt_state, aux = update.apply(params, opt_state, exp, k_upd, i)
            _check_update_aux(algorithm.name, aux, spec.n_drones)
            nonfinite = _nonfinite_code(aux, params)
        else:
            aux = _nan_aux(spec.n_drones)
            nonfinite = jnp.zeros((), jnp.int32)
        metrics = {
            "G": jnp.mean(exp.utility),
            "served": jnp.mean(jnp.sum(exp.mu, axis=-1), axis=0),
            **aux,
            "nonfinite": nonfinite,
        }
        new = TrainState(
            params=params, opt_state=opt_state, key_data=carry.key_data, iteration=i + 1
        )
        return new, metrics

    def run(state: TrainState, n: int, limit: int | None = None):
        key = jax.random.wrap_key_data(state.key_data)
        layout, task, env0 = world_of(key)
        body = partial(iteration, layout, task, env0, key)
        if limit is not None:
            # Past `limit` an iteration leaves the state as it is: one compiled chunk
            # length serves every chunk, the last, shorter one included.
            def body(carry, x, _inner=body):
                new, metrics = _inner(carry, x)
                keep = carry.iteration < limit
                return jax.tree.map(lambda a, b: jnp.where(keep, a, b), new, carry), metrics

        return jax.lax.scan(body, state, None, length=int(n))

    return Trainer(init=init, run=run, algorithm=algorithm, iterations=int(tc.iterations))


def make_train(
    cfg,
    algo: str | Algorithm | None = None,
    env: EnvParams | None = None,
    iterations: int | None = None,
):
    """Build ``train(key) -> (params, metrics)`` for config `cfg` and algorithm `algo`
    (default ``cfg.algo.name``; a name other than ``cfg.algo.name`` runs that algorithm
    with its default options if ``cfg.algo`` holds only defaults, else raises
    ValueError: `resolve_config`).

    `env`: one fixed world for every seed (for example from
    `uavmeta.env.core.instance_env_params`); by default each seed's key draws its own
    (module docstring). `iterations` overrides ``cfg.train.iterations``.

    ``metrics`` has one entry per iteration I: ``G`` [I] (mean over the iteration's
    episodes), ``served`` [I, N] (each drone's share of the users, sum = G),
    ``v0`` [I] (V(S_0)), ``v0_parts`` [I, N] (V_n(s_{n,0})), ``critic_loss``,
    ``actor_loss``, ``entropy``, ``grad_norm`` [I] (NaN for heuristics) and
    ``nonfinite`` [I] int32 (`NONFINITE_QUANTITIES`). Vmap over keys for seeds.
    """
    if iterations is not None:
        check_count("iterations", iterations)
    trainer = make_trainer(cfg, algo, env=env)
    n_iter = int(iterations if iterations is not None else trainer.iterations)

    def train(key: jax.Array):
        state, metrics = trainer.run(trainer.init(key), n_iter)
        return state.params, metrics

    return train


CACHED_PROGRAMS = 8
"""How many batch programs of `train_seeds` and of `evaluate_worlds` a process keeps
compiled (each kind), so that a second call with the same config and learner (a notebook
cell run again) compiles nothing."""


def clear_compiled_programs() -> None:
    """Forget the programs `train_seeds` and `evaluate_params` keep (`CACHED_PROGRAMS`):
    for a learner defined in a notebook that reads a global value, which its kept
    program has traced in (a learner file that changes is traced again by itself)."""
    _train_program.cache_clear()
    _evaluation_program.cache_clear()


def _cached_program(factory, cfg, algo, *args):
    """``factory(cfg, algo, *args, source)``, the jitted batch program, kept by
    `functools.lru_cache` under its arguments; a learner file's `source` (the sha256 of
    the code imported) is part of the key, so an edited file compiles anew. A config or
    learner that cannot be hashed (an `Algorithm` holding a list) is built each time."""
    source = source_digest(algo) if is_spec(algo) else None
    try:
        hash((cfg, algo, *args))
    except TypeError:
        return factory.__wrapped__(cfg, algo, *args, source)
    return factory(cfg, algo, *args, source)


@functools.lru_cache(maxsize=CACHED_PROGRAMS)
def _train_program(cfg, algo, iterations, source):  # noqa: ARG001 (source: the cache key)
    return jax.jit(jax.vmap(make_train(cfg, algo, iterations=iterations)))


def train_seeds(
    cfg,
    algo: str | Algorithm | None,
    seeds,
    env: EnvParams | None = None,
    iterations: int | None = None,
):
    """Train every seed at once: ``jit(vmap(train))(seed_keys(seeds))``; `algo` None is
    ``cfg.algo.name``.

    Returns (params with a leading seed axis S, metrics with leaves [S, I, ...]). The
    compiled program is kept (`CACHED_PROGRAMS` of them, without `env`): the same call
    again, or with other seeds of as many, compiles nothing.
    """
    keys = _batch_keys(seeds)
    if env is None:
        return _cached_program(_train_program, cfg, algo, iterations)(keys)
    train = make_train(cfg, algo, env=env, iterations=iterations)
    return jax.jit(jax.vmap(train))(keys)


def evaluate_worlds(
    cfg,
    algo: str | Algorithm | None,
    params,
    seeds,
    n_episodes: int,
    eval_seed: int = 0,
    env: EnvParams | None = None,
):
    """Fresh episodes per seed with the given (trained) parameters, and their worlds.

    params: leading seed axis S (as returned by `train_seeds`; ``{}`` for heuristics).
    Episodes run in the seed's world (`seed_env`, the one training used: the fixed
    realization, or a fresh one per episode in ``resample`` mode), with the keys of
    `evaluation_keys`, so the result is a pure function of (config, params, seeds,
    eval_seed). Returns (world ``(layout, task, env0)`` with leaves [S, ...],
    `EpisodeBatch` with leaves [S, E, ...]).
    """
    check_count("n_episodes", n_episodes)
    if env is not None:
        check_env_matches(env, cfg)
    keys = _batch_keys(seeds)
    algorithm = configured_algorithm(cfg, algo)
    spec = net_spec(cfg)
    if algorithm.learns:
        _check_seed_axis(params, algorithm, spec, len(keys))
    else:
        params = {}  # ignored by a heuristic's policy: not mapped over, whatever it is
    if env is None:  # kept compiled, as `train_seeds`' program
        program = _cached_program(_evaluation_program, cfg, algo, n_episodes, eval_seed)
        return program(keys, params)
    return _evaluation_program.__wrapped__(cfg, algo, n_episodes, eval_seed, None, env)(
        keys, params
    )


@functools.lru_cache(maxsize=CACHED_PROGRAMS)
def _evaluation_program(cfg, algo, n_episodes, eval_seed, source, env=None):  # noqa: ARG001
    """`evaluate_worlds`' jitted program: (keys [S], params [S, ...]) -> its result."""
    algorithm = configured_algorithm(cfg, algo)
    spec = net_spec(cfg)
    policy = algorithm.policy(spec)

    def one(key, p):
        world = seed_env(key, cfg, env)
        k_roll, k_real = evaluation_keys(key, eval_seed)
        pparams = algorithm.policy_params(p, world[2])
        return world, episode_batch(cfg, world, policy, pparams, k_real, k_roll, n_episodes, spec)

    return jax.jit(jax.vmap(one))


def _check_seed_axis(params, algorithm: Algorithm, spec: NetSpec, n_seeds: int) -> None:
    """`ValueError` unless every leaf of `params` is [n_seeds, *the leaf of
    ``algorithm.init``]: parameters of one seed (no seed axis), or of another number of
    seeds, would fail inside vmap with a message about drone-sized axes."""
    want = jax.eval_shape(lambda key: algorithm.init(key, spec), jax.random.key(0))
    if jax.tree.structure(want) != jax.tree.structure(params):
        raise ValueError(
            f"params: not the parameters of {algorithm.name!r} for this config (another "
            "algorithm's, or another network's?)"
        )
    got = jax.tree_util.tree_leaves_with_path(params)
    for (path, leaf), w in zip(got, jax.tree.leaves(want), strict=True):
        shape = tuple(np.shape(leaf))
        if shape[:1] == (n_seeds,) and shape[1:] != w.shape:
            raise ValueError(
                f"params{jax.tree_util.keystr(path)}: shape {list(shape[1:])} per seed, "
                f"expected {list(w.shape)}: not the parameters of {algorithm.name!r} for "
                "this config (another algorithm's, or another network's?)"
            )
        if shape != (n_seeds, *w.shape):
            raise ValueError(
                f"params{jax.tree_util.keystr(path)}: shape {list(shape)}, expected "
                f"{[n_seeds, *w.shape]} (a leading axis of {n_seeds} seed(s), as train_seeds "
                "returns; give one seed's parameters p as jax.tree.map(lambda x: x[None], p))"
            )


def evaluate_params(
    cfg,
    algo: str | Algorithm | None,
    params,
    seeds,
    n_episodes: int,
    eval_seed: int = 0,
    env: EnvParams | None = None,
):
    """G of `n_episodes` fresh episodes per seed with the given (trained) parameters
    (`evaluate_worlds`, same arguments).

    Returns (G [S, E], the episodes of the first seed as an `Episode` batch [E, ...]).
    """
    _, batch = evaluate_worlds(cfg, algo, params, seeds, n_episodes, eval_seed, env)
    return batch.experience.utility, jax.tree.map(lambda x: x[0], batch.episodes)
