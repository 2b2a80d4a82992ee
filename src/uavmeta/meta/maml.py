"""MAML over tasks (the paper's Algorithm 2): one meta-iteration as one jitted function.

For each of J tasks (vmapped), starting from the initial parameters theta:

1. collect an experience e_j with theta (its actions are sampled: it is *data*);
2. one inner step of the learner on e_j, plain SGD with step sizes alpha_a (actors) and
   alpha_c (critics and anything else):
   ``theta'_j = theta - alpha * grad_theta L(theta; e_j)``;
   (``meta.inner_steps`` > 1 repeats 1-2 from theta'_j on a fresh experience);
3. collect e'_j with theta'_j and evaluate the learner's loss ``L(theta'_j; e'_j)``.

The outer step (step size beta, Adam by default) descends ``sum_j L(theta'_j; e'_j)``.

`L` is the learner's own loss (``algorithm.loss``), the one whose gradient its ordinary
update follows: for VD-RL the critics' squared error plus ``-sum A~ log pi`` with the
advantage held constant. Descending it *is* "critics descend, actors ascend A~ log pi";
the paper prints the inner critic step with ``+`` and its eq. 14-15 as minimising
``A~ log pi``, both sign typos (docs/model.md section 5.9).

Second order: the meta-gradient differentiates through the inner step,
``d theta'/d theta = I - alpha H`` with H the Hessian of the inner loss. Quantities the
learner holds constant (advantages, critic targets: ``stop_gradient`` inside its loss)
stay constant here too, as MAML-RL treats its baseline. ``first_order`` drops the
``- alpha H`` term (the inner gradient is a constant), so
``g_SO - g_FO = - H (alpha * g')`` exactly, g' the outer gradient at theta'.

The experience's dependence on theta (``meta.correction``): e_j is sampled from
pi_theta, so the gradient of the *expected* post-adaptation objective has a
score-function term that autodiff through data cannot see. ``none`` ignores it (plain
MAML-RL, Finn et al. 2017); ``score`` adds the surrogate
``- sum_j stop_grad(G'_j - b_j) * log pi_theta(e_j)``, the E-MAML term (Al-Shedivat et
al. 2018, Stadie et al. 2018; DiCE's first-order term): G'_j is the team utility of
e'_j, b_j the leave-one-out mean of the other tasks' G' (a baseline independent of
e_j), and ``log pi_theta(e_j)`` the sum of every drone's log-probability of its actions
in e_j (under theta_s for the s-th inner experience). Only the actors feel it.

The core (`adapted_objective`, `meta_objective`) takes the learner as functions, so a
toy problem can be plugged in (tests); `make_meta_trainer` binds it to an algorithm and
the run's tasks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import optax

from uavmeta._pytree import pytree_dataclass

__all__ = [
    "CORRECTIONS",
    "META_ALGORITHMS",
    "META_EPISODE_STREAM",
    "MetaState",
    "MetaTrainer",
    "adapted_objective",
    "bound_loss",
    "experience_logp",
    "inner_update",
    "learning_config",
    "make_meta_trainer",
    "make_sample_fn",
    "meta_objective",
    "meta_update",
    "outer_optimizer",
]

CORRECTIONS = ("none", "score")
"""Values of ``meta.correction`` (module docstring)."""

META_EPISODE_STREAM = 22
"""``fold_in`` index of the episode randomness of meta-iteration i:
``fold_in(fold_in(run_key, 22), i)``, split into one key per task."""


def inner_update(params: dict, grads: dict, alpha_a, alpha_c) -> dict:
    """One inner SGD step ``theta - alpha * grad``: the ``"actor"`` subtree with step size
    `alpha_a`, every other subtree (critics, a mixer) with `alpha_c`. Same tree out."""
    return {
        name: jax.tree.map(
            lambda p, g, a=(alpha_a if name == "actor" else alpha_c): p - a * g,
            sub,
            grads[name],
        )
        for name, sub in params.items()
    }


def adapted_objective(
    params,
    task,
    key: jax.Array,
    *,
    loss_fn: Callable,
    sample_fn: Callable,
    logp_fn: Callable,
    alpha_a,
    alpha_c,
    inner_steps: int = 1,
    first_order: bool = False,
):
    """The post-adaptation loss of one task, differentiable in `params`.

    loss_fn(params, exp) -> (loss [], aux dict); sample_fn(params, task, key) ->
    (exp, utility []) collects an experience (called on stop-gradient parameters: it is
    data); logp_fn(params, exp) -> [] the summed log-probability of exp's actions.
    Keys: ``split(key, inner_steps + 1)``, the last for the outer experience.

    Returns (``L(theta'; e')`` [], info) with info = {"aux": the outer loss's aux,
    "logp_inner" []: sum over inner experiences of logp_fn under the parameters that
    sampled them, "G_inner" []: mean utility of the inner experiences, "G_outer" []}.
    """
    keys = jax.random.split(key, inner_steps + 1)
    theta = params
    logp_inner = jnp.zeros(())
    g_inner = jnp.zeros(())
    for s in range(inner_steps):
        exp, util = sample_fn(jax.lax.stop_gradient(theta), task, keys[s])
        exp, util = jax.lax.stop_gradient((exp, util))
        logp_inner = logp_inner + logp_fn(theta, exp)
        g_inner = g_inner + util / inner_steps
        grads = jax.grad(lambda p, e=exp: loss_fn(p, e)[0])(theta)
        if first_order:
            grads = jax.lax.stop_gradient(grads)
        theta = inner_update(theta, grads, alpha_a, alpha_c)
    exp_out, g_outer = jax.lax.stop_gradient(
        sample_fn(jax.lax.stop_gradient(theta), task, keys[-1])
    )
    loss, aux = loss_fn(theta, exp_out)
    info = {"aux": aux, "logp_inner": logp_inner, "G_inner": g_inner, "G_outer": g_outer}
    return loss, info


def meta_objective(params, tasks, keys: jax.Array, *, correction: str = "none", **kwargs):
    """The meta-objective over J tasks (vmapped) and its metrics.

    tasks: a pytree with leading axis J (passed to `sample_fn`), keys [J]; `kwargs` are
    those of `adapted_objective`. Returns (objective [], metrics) where the objective is
    ``sum_j L(theta'_j; e'_j)`` plus, with ``correction="score"``, the score-function
    surrogate of the module docstring (value 0 in expectation; only its gradient
    matters). metrics: meta_loss [] (the sum without the surrogate), G_inner, G_outer
    [J], the outer aux averaged over tasks.
    """
    if correction not in CORRECTIONS:
        raise ValueError(f"meta.correction: unknown value {correction!r}; allowed: none, score")
    one = partial(adapted_objective, **kwargs)
    losses, info = jax.vmap(one, in_axes=(None, 0, 0))(params, tasks, keys)
    meta_loss = jnp.sum(losses)
    total = meta_loss
    if correction == "score":
        g = info["G_outer"]
        n = g.shape[0]
        baseline = (jnp.sum(g) - g) / (n - 1) if n > 1 else jnp.zeros_like(g)
        advantage = jax.lax.stop_gradient(g - baseline)
        total = total - jnp.sum(advantage * info["logp_inner"])
    aux = jax.tree.map(lambda x: jnp.mean(x, axis=0), info["aux"])
    metrics = {
        "meta_loss": meta_loss,
        "G_inner": info["G_inner"],
        "G_outer": info["G_outer"],
        **aux,
    }
    return total, metrics


def meta_update(params, opt_state, optimizer: optax.GradientTransformation, tasks, keys, **kw):
    """One outer step: the gradient of `meta_objective` (keyword arguments `kw`) through
    `optimizer` (step size beta). Returns (params, opt_state, metrics, meta-gradient)."""
    grad_fn = jax.value_and_grad(meta_objective, has_aux=True)
    (_, metrics), grads = grad_fn(params, tasks, keys, **kw)
    updates, opt_state = optimizer.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state, metrics, grads


def bound_loss(algorithm, cfg, spec) -> Callable:
    """``(params, exp) -> (loss, aux)``: the algorithm's loss with the config's options
    (``cfg.algo``: its discount and loss options; ``train.entropy_coef``), exactly as its
    ordinary update calls it (`uavmeta.algos.base.gradient_update`)."""
    options = algorithm.loss_options(cfg.algo)
    gamma, entropy_coef = cfg.algo.gamma, cfg.train.entropy_coef

    def loss(params, exp):
        return algorithm.loss(params, exp, spec, gamma, entropy_coef, **options)

    return loss


def make_sample_fn(cfg, algorithm, layout) -> Callable:
    """``sample_fn(params, task, key) -> (Experience, G [])`` of `adapted_objective`:
    ``train.episodes_per_iteration`` episodes of the algorithm's policy on a `MetaTask`
    of `layout` (its realization, or fresh ones in ``resample`` mode) and their mean G.
    `key` splits into the episodes' uniforms and their realizations."""
    from uavmeta.algos.networks import net_spec
    from uavmeta.algos.train import episode_batch

    spec = net_spec(cfg)
    n_ep = cfg.train.episodes_per_iteration
    policy = algorithm.policy(spec)

    def sample_fn(params, task, key):
        k_roll, k_real = jax.random.split(key)
        world = (layout, task.pattern, task.env)
        pparams = algorithm.policy_params(params, task.env)
        exp = episode_batch(cfg, world, policy, pparams, k_real, k_roll, n_ep, spec).experience
        return exp, jnp.mean(exp.utility)

    return sample_fn


def experience_logp(params, exp, spec) -> jax.Array:
    """``sum_{e,n,k} log pi_n(a_{e,n,k} | s_{e,n,k})`` [] over the valid decisions of an
    `uavmeta.algos.rollout.Experience` under the per-drone actors ``params["actor"]``."""
    from uavmeta.algos.base import action_log_probs

    logp, _ = action_log_probs(params["actor"], exp, spec)
    return jnp.sum(jnp.where(exp.valid, logp, 0.0))


def outer_optimizer(mc) -> optax.GradientTransformation:
    """The outer update of `MetaConfig` `mc`: Adam or SGD with constant step size beta."""
    return optax.adam(mc.beta) if mc.outer_optimizer == "adam" else optax.sgd(mc.beta)


@pytree_dataclass
class MetaState:
    """What meta-training carries from one meta-iteration to the next (plain arrays)."""

    params: Any  # the initialisation theta, parameter tree of the algorithm
    opt_state: Any  # the outer optimiser's state
    key_data: jax.Array  # [2] uint32 raw data of the run key
    iteration: jax.Array  # [] int32 meta-iterations completed


@dataclasses.dataclass(frozen=True)
class MetaTrainer:
    """Meta-training of one run as two pure, jittable functions.

    - ``init(key) -> MetaState`` (meta-iteration 0; theta from ``fold_in(key, 3)``, the
      initialisation an ordinary training seed `key` would start from);
    - ``tasks(key, start, count) -> MetaTask [count, J]``: the training tasks of
      meta-iterations start.., from the one compiled sampler
      (`uavmeta.meta.tasks.sample_training_tasks`); they are data to `run`;
    - ``run(state, layout, tasks, limit=None) -> (state, metrics)``: one meta-iteration per
      row of `tasks` [n, J] (those of meta-iterations ``state.iteration ..``), metrics with
      leaves [n, ...]; iterations whose index is `limit` or more leave the state unchanged
      (their metrics are junk). `layout`: `uavmeta.meta.tasks.sample_run_layout`.

    metrics: meta_loss, G_inner (mean G of the experiences with theta), G_outer (mean G
    with the adapted parameters, the "meta-G"), critic_loss, actor_loss, entropy, v0
    (outer aux, task means), grad_norm (of the meta-gradient) [n]; v0_parts [n, N];
    nonfinite [n] int32 (bit 0 loss, 1 gradient, 2 parameters); task_fingerprint [n, J].
    """

    init: Callable[[jax.Array], MetaState]
    run: Callable[..., tuple[MetaState, dict]]
    tasks: Callable[..., Any]
    iterations: int  # meta.meta_iterations


META_ALGORITHMS = ("vdrl",)
"""Learners that can be meta-trained: per-drone actors under ``params["actor"]``."""


def learning_config(cfg):
    """`cfg` as meta- and pre-training use it: ``train.entropy_coef`` replaced by
    ``meta.entropy_coef`` when that is set (`cfg` itself is not changed)."""
    bonus = cfg.meta.entropy_coef
    if bonus is None or bonus == cfg.train.entropy_coef:
        return cfg
    return cfg.model_copy(update={"train": cfg.train.model_copy(update={"entropy_coef": bonus})})


def make_meta_trainer(cfg) -> MetaTrainer:
    """Build the `MetaTrainer` of config `cfg` (sections ``meta``, ``algo``, ``train``,
    ``tasks``; the VD-RL losses with `learning_config`'s entropy bonus); ``algo.name``
    must be one of `META_ALGORITHMS` (ValueError otherwise)."""
    from uavmeta.algos.networks import net_spec
    from uavmeta.algos.train import configured_algorithm
    from uavmeta.meta.tasks import sample_training_tasks, task_fingerprint

    cfg = learning_config(cfg)
    if cfg.algo.name not in META_ALGORITHMS:
        raise ValueError(
            f"algo.name: meta-training learns {', '.join(META_ALGORITHMS)}; got {cfg.algo.name!r}"
        )
    algorithm = configured_algorithm(cfg)
    mc = cfg.meta
    spec = net_spec(cfg)
    loss_fn = bound_loss(algorithm, cfg, spec)
    outer = outer_optimizer(mc)

    def init(key: jax.Array) -> MetaState:
        params = algorithm.init(jax.random.fold_in(key, 3), spec)
        return MetaState(
            params=params,
            opt_state=outer.init(params),
            key_data=jax.random.key_data(key),
            iteration=jnp.zeros((), jnp.int32),
        )

    def iteration(layout, key, state: MetaState, tasks):
        i = state.iteration
        sample_fn = make_sample_fn(cfg, algorithm, layout)
        k_it = jax.random.fold_in(jax.random.fold_in(key, META_EPISODE_STREAM), i)
        keys = jax.random.split(k_it, mc.tasks)
        params, opt_state, m, grads = meta_update(
            state.params,
            state.opt_state,
            outer,
            tasks,
            keys,
            correction=mc.correction,
            loss_fn=loss_fn,
            sample_fn=sample_fn,
            logp_fn=partial(experience_logp, spec=spec),
            alpha_a=mc.alpha_a,
            alpha_c=mc.alpha_c,
            inner_steps=mc.inner_steps,
            first_order=mc.first_order,
        )
        grad_norm = optax.tree_utils.tree_norm(grads)
        params_ok = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(params)]))
        nonfinite = (
            (~jnp.isfinite(m["meta_loss"])).astype(jnp.int32)
            + 2 * (~jnp.isfinite(grad_norm)).astype(jnp.int32)
            + 4 * (~params_ok).astype(jnp.int32)
        )
        metrics = {
            **m,
            "G_inner": jnp.mean(m["G_inner"]),
            "G_outer": jnp.mean(m["G_outer"]),
            "grad_norm": grad_norm,
            "nonfinite": nonfinite,
            "task_fingerprint": jax.vmap(task_fingerprint)(tasks),
        }
        new = MetaState(
            params=params, opt_state=opt_state, key_data=state.key_data, iteration=i + 1
        )
        return new, metrics

    def run(state: MetaState, layout, tasks, limit=None):
        key = jax.random.wrap_key_data(state.key_data)
        body = partial(iteration, layout, key)
        if limit is not None:

            def body(carry, x, _inner=body):
                new, metrics = _inner(carry, x)
                keep = carry.iteration < limit
                return jax.tree.map(lambda a, b: jnp.where(keep, a, b), new, carry), metrics

        return jax.lax.scan(body, state, tasks)

    def tasks(key: jax.Array, start: int, count: int):
        return sample_training_tasks(cfg, key, start, count)

    return MetaTrainer(init=init, run=run, tasks=tasks, iterations=int(mc.meta_iterations))
