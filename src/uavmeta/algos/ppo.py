"""IPPO and MAPPO (modern baselines, docs/ppo.md): PPO's clipped surrogate on
per-drone actors, several epochs over minibatches of each iteration's experience.

Both learners credit drone n's decision k with ``R_{n,k}``, the team service that
lands in wall time while the decision is in force (`window_team_reward`, the credit of
the default VD-RL): the usual IPPO/MAPPO setup trains every agent of a cooperative team
on the shared team reward, and in this asynchronous team ``R_{n,k}`` is the share of it
that follows decision k. The advantage is GAE(gamma, lambda) over the drone's own
decisions, ``delta_{n,k} = R_{n,k} + gamma V(n, k+1) - V(n, k)`` with V = 0 after the
drone's last decision, and the critic regresses the lambda-return ``A + V_old``.

- **IPPO**: drone n's critic ``V_n(s_{n,k})`` sees only the drone's own state
  (per-drone networks, leaves [N, ...], as VD-RL).
- **MAPPO**: one centralised critic ``V(S_k, n)`` on the global state ``S_k`` (every
  drone's state at its k-th decision and its validity flag:
  `uavmeta.algos.networks.global_state`, as QMIX's mixer sees it) and the acting drone's
  one-hot id, giving one value per drone and decision; the
  actors are IPPO's.

One iteration (`make_ppo_update`): the values and advantages of the collected
experience are computed once with the parameters that collected it, then ``epochs``
passes each shuffle the decisions and take one actor step and one critic step (their
own optimisers, `uavmeta.algos.base.make_optimizer`) per minibatch. A minibatch holds
about ``1/minibatches`` of *every* drone's decisions (episodes x decisions shuffled per
drone, valid ones spread evenly), so the per-drone networks are applied without
gathering weights; for networks that share nothing across drones this is the same as
drawing each drone's minibatches independently.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import optax

from uavmeta.algos.base import Algorithm, Update, make_optimizer
from uavmeta.algos.losses import td_error
from uavmeta.algos.networks import (
    NetSpec,
    actor_policy,
    apply_stacked,
    drone_policy_params,
    global_state,
    init_mlp,
    mlp_apply,
    policy_mask,
    with_drone_id,
)
from uavmeta.algos.ppo_losses import (
    clipped_surrogate_loss,
    gae_advantages,
    masked_mean,
    mean_policy_entropy,
    normalise_advantages,
    value_loss,
    window_team_reward,
)
from uavmeta.algos.vdrl import init_params as vdrl_init_params
from uavmeta.config import FLOAT32_MAX, IPPOConfig, MAPPOConfig, PPOConfig
from uavmeta.env.policies import masked_log_softmax

__all__ = [
    "IPPO",
    "MAPPO",
    "central_critic_input",
    "decision_values",
    "init_ippo",
    "init_mappo",
    "make_ppo_update",
    "minibatch_indices",
    "ppo_algorithm",
    "ppo_loss",
    "ppo_options",
    "ppo_targets",
]

_OPTION_CLASSES = {"ippo": IPPOConfig, "mappo": MAPPOConfig}


def ppo_options(cfg, name: str) -> PPOConfig:
    """The PPO options of config `cfg` for algorithm `name` (``ippo`` or ``mappo``).

    ``cfg.algo``, which must be this algorithm's section (`uavmeta.algos.train.
    resolve_config` gives another algorithm's config its defaults); ValueError otherwise.
    """
    algo = cfg.algo
    if not isinstance(algo, PPOConfig) or algo.name != name:
        found = getattr(algo, "name", algo)
        raise ValueError(f"algo.name: the config is for {found!r}, not {name!r}")
    return algo


def init_ippo(key: jax.Array, spec: NetSpec) -> dict:
    """Per-drone actor (D -> L) and critic (D -> 1) MLPs, leaves [N, ...]: VD-RL's
    networks (`uavmeta.algos.vdrl.init_params`), so the two start from the same weights."""
    return vdrl_init_params(key, spec)


def _central_dim(spec: NetSpec) -> int:
    return spec.n_drones * (spec.obs_dim + 1) + spec.n_drones


def init_mappo(key: jax.Array, spec: NetSpec) -> dict:
    """IPPO's per-drone actors (leaves [N, ...]) and one centralised critic MLP
    (N (D + 1) + N -> 1, no agent axis) on `central_critic_input`."""
    k_a, k_c = jax.random.split(key)
    actor = init_ippo(k_a, spec)["actor"]
    critic = init_mlp(
        k_c, (_central_dim(spec), *spec.critic_hidden, 1), spec.init, spec.critic_out_scale
    )
    return {"actor": actor, "critic": critic}


def central_critic_input(obs: jax.Array, valid: jax.Array, n_drones: int) -> jax.Array:
    """MAPPO's critic input for drone n's decision k: ``[S_k, one_hot(n, N)]``.

    obs [E, N, K, D] (0 where invalid), valid [E, N, K] -> [E, N, K, N (D + 1) + N];
    ``S_k`` is `uavmeta.algos.networks.global_state` (every drone's state at its k-th
    decision and its validity flag).
    """
    e, n, k, _ = obs.shape
    state = global_state(obs, valid)  # [E, K, S]
    state = jnp.broadcast_to(state[:, None], (e, n, k, state.shape[-1]))
    drone = jnp.broadcast_to(jnp.arange(n)[None, :, None], (e, n, k))
    return with_drone_id(state, drone, n_drones)


def _critic_apply(critic, x: jax.Array, spec: NetSpec, central: bool, agent_axis: int):
    """Raw values [...] of critic inputs ``x [..., D_c]`` whose agent axis is `agent_axis`."""
    if central:
        return mlp_apply(critic, x, spec.activation)[..., 0]
    return apply_stacked(critic, x, spec.activation, agent_axis=agent_axis)[..., 0]


def _critic_input(exp, spec: NetSpec, central: bool) -> jax.Array:
    return central_critic_input(exp.obs, exp.valid, spec.n_drones) if central else exp.obs


def decision_values(critic, exp, spec: NetSpec, central: bool) -> jax.Array:
    """Values ``V(n, k)`` [E, N, K] of every decision of an `Experience`, 0 where the
    decision was not made: per-drone critics on the own state (``central`` False,
    IPPO) or the centralised critic on `central_critic_input` (MAPPO)."""
    v = _critic_apply(critic, _critic_input(exp, spec, central), spec, central, agent_axis=1)
    return jnp.where(exp.valid, v, 0.0)


def ppo_targets(values_old: jax.Array, exp, gamma, lam) -> tuple[jax.Array, jax.Array]:
    """(advantages [E, N, K], lambda-returns [E, N, K]) of an `Experience`, 0 where invalid.

    values_old [E, N, K] (0 where invalid) the critic's values at collection time;
    rewards `window_team_reward`; ``delta_{n,k} = R_{n,k} + gamma V(n, k+1) - V(n, k)``;
    advantages `gae_advantages` over each drone's decisions; returns ``A + V_old``.
    """
    reward = window_team_reward(exp.mu, exp.departure, exp.arrival, exp.valid)
    delta = jnp.where(exp.valid, td_error(reward, values_old, gamma), 0.0)
    adv = jnp.where(exp.valid, gae_advantages(delta, gamma, lam), 0.0)
    return adv, jnp.where(exp.valid, adv + values_old, 0.0)


def _by_drone(x: jax.Array) -> jax.Array:
    """[E, N, K, ...] -> [N, E K, ...]: each drone's decisions of every episode."""
    x = jnp.moveaxis(x, 1, 0)
    return x.reshape(x.shape[0], -1, *x.shape[3:])


def _decision_samples(exp, spec: NetSpec, central: bool, values_old, adv, ret, opts) -> dict:
    """Everything one decision's loss needs, leaves [N, M, ...] with M = E K."""
    if opts.advantage_normalisation == "batch":
        adv = normalise_advantages(adv, exp.valid)
    fields = {
        "obs": exp.obs,
        "critic_in": _critic_input(exp, spec, central),
        "mask": exp.mask,
        "location": exp.location,
        "action": exp.action,
        "logp_old": exp.logp,
        "valid": exp.valid,
        "v_old": values_old,
        "adv": adv,
        "ret": ret,
    }
    return {k: _by_drone(v) for k, v in fields.items()}


def _samples_loss(params, batch: dict, weight, spec: NetSpec, central: bool, opts, entropy_coef):
    """PPO loss of a minibatch (leaves [N, B, ...], weight [N, B]) -> (loss [], aux)."""
    logits = apply_stacked(params["actor"], batch["obs"], spec.activation, agent_axis=0)
    support = policy_mask(batch["mask"], batch["location"])
    logp_all = masked_log_softmax(logits, support)
    logp = jnp.take_along_axis(logp_all, batch["action"][..., None], axis=-1)[..., 0]
    adv = batch["adv"]
    if opts.advantage_normalisation == "minibatch":
        adv = normalise_advantages(adv, weight)
    actor_loss = clipped_surrogate_loss(logp, batch["logp_old"], adv, weight, opts.clip)
    entropy = mean_policy_entropy(logits, support, weight)
    v = _critic_apply(params["critic"], batch["critic_in"], spec, central, agent_axis=0)
    critic_loss = value_loss(v, batch["v_old"], batch["ret"], weight, opts.value_clip)
    log_ratio = jnp.where(weight > 0, logp - batch["logp_old"], 0.0)
    ratio = jnp.exp(log_ratio)
    aux = {
        "critic_loss": critic_loss,
        "actor_loss": actor_loss,
        "entropy": entropy,
        "clip_fraction": masked_mean(jnp.abs(ratio - 1.0) > opts.clip, weight),
        "approx_kl": masked_mean(ratio - 1.0 - log_ratio, weight),
    }
    return actor_loss - entropy_coef * entropy + critic_loss, aux


def _v0_aux(values_old) -> dict:
    return {
        "v0": jnp.mean(jnp.sum(values_old[:, :, 0], axis=-1)),
        "v0_parts": jnp.mean(values_old[:, :, 0], axis=0),
    }


def ppo_loss(
    params: dict,
    exp,
    spec: NetSpec,
    gamma,
    entropy_coef=0.0,
    *,
    central: bool = False,
    options: PPOConfig | None = None,
):
    """The PPO loss of one full batch at the parameters that collected it -> (loss [], aux).

    The first minibatch step of `make_ppo_update` with one minibatch: the critic's
    current values (held constant) give the advantages and lambda-returns
    (`ppo_targets`), the old log-probabilities are ``exp.logp``. ``loss = clipped
    surrogate - entropy_coef H + value loss``; `gamma` is the discount, the other PPO
    options (lam, clip, value_clip, advantage_normalisation) come from `options` (defaults
    of `PPOConfig` when None). aux as every learner's (``critic_loss``, ``actor_loss``,
    ``entropy``, ``v0``, ``v0_parts``) plus ``clip_fraction`` and ``approx_kl``.
    """
    opts = options if options is not None else PPOConfig()
    values_old = jax.lax.stop_gradient(decision_values(params["critic"], exp, spec, central))
    adv, ret = ppo_targets(values_old, exp, gamma, opts.lam)
    samples = _decision_samples(exp, spec, central, values_old, adv, ret, opts)
    weight = samples["valid"].astype(jnp.float32)
    loss, aux = _samples_loss(params, samples, weight, spec, central, opts, entropy_coef)
    return loss, {**aux, **_v0_aux(values_old)}


def minibatch_indices(key: jax.Array, valid: jax.Array, n_minibatches: int):
    """One epoch's minibatches over each drone's decisions.

    valid [N, M] bool (the drone's M = E K decision slots) -> (index [B, N, S] int32
    into the M slots, weight [B, N, S] float32) with B = `n_minibatches` and
    S = ceil(M / B). Each drone's valid decisions are shuffled (a random permutation
    from `key`, the invalid slots after them) and dealt round-robin to the minibatches,
    so every valid decision lands in exactly one minibatch and a drone's minibatches
    differ by at most one valid decision. Padding and invalid slots have weight 0.
    """
    n, m = valid.shape
    size = -(-m // n_minibatches)
    pad = n_minibatches * size - m
    u = jax.random.uniform(key, (n, m))
    order = jnp.argsort(jnp.where(valid, u, u + 2.0), axis=1).astype(jnp.int32)
    order = jnp.concatenate([order, jnp.zeros((n, pad), jnp.int32)], axis=1)
    real = jnp.arange(n_minibatches * size) < m
    weight = (jnp.take_along_axis(valid, order, axis=1) & real).astype(jnp.float32)
    # rank r of the shuffled order goes to minibatch r % B, slot r // B
    deal = lambda x: jnp.transpose(x.reshape(n, size, n_minibatches), (2, 0, 1))  # noqa: E731
    return deal(order), deal(weight)


def make_ppo_update(
    algorithm: Algorithm, cfg, spec: NetSpec, *, central: bool, options: PPOConfig | None = None
) -> Update:
    """The `uavmeta.algos.base.Update` of IPPO (``central`` False) or MAPPO.

    Options from `options`, else `ppo_options` of `cfg`. Per iteration: targets once
    from the collecting parameters, then ``epochs`` x B minibatch steps with
    B = min(minibatches, E K) (`minibatch_indices`, one key per epoch split from the
    update's key). The actors take Adam/SGD steps of size ``train.actor_lr``, the critic
    ``train.critic_lr`` (`make_optimizer`); the `inverse` schedule's horizon
    ``train.lr_decay_iterations`` is scaled by the steps per iteration, so the step size
    decays per iteration as for the other learners. aux: the losses, entropy,
    ``clip_fraction`` and ``approx_kl`` averaged over the steps, ``v0``/``v0_parts`` of
    the collecting critic, ``grad_norm`` of the last step.
    """
    opts = options if options is not None else ppo_options(cfg, algorithm.name)
    tc = cfg.train
    slots = tc.episodes_per_iteration * spec.max_steps
    n_mb = min(opts.minibatches, slots)
    steps = opts.epochs * n_mb
    # The decay counts optimiser steps; a horizon past float32's range is no decay at all.
    horizon = min(tc.lr_decay_iterations * steps, FLOAT32_MAX)
    tc_steps = tc.model_copy(update={"lr_decay_iterations": horizon})
    opt_a = make_optimizer(tc.actor_lr, tc_steps)
    opt_c = make_optimizer(tc.critic_lr, tc_steps)
    loss_grad = jax.value_and_grad(_samples_loss, has_aux=True)

    def init(params):
        return (opt_a.init(params["actor"]), opt_c.init(params["critic"]))

    def minibatch_step(samples, carry, idx_weight):
        params, (sa, sc) = carry
        idx, weight = idx_weight  # [N, S]
        batch = jax.tree.map(lambda x: jax.vmap(lambda xi, ii: xi[ii])(x, idx), samples)
        (_, aux), grads = loss_grad(params, batch, weight, spec, central, opts, tc.entropy_coef)
        ua, sa = opt_a.update(grads["actor"], sa, params["actor"])
        uc, sc = opt_c.update(grads["critic"], sc, params["critic"])
        new = {
            **params,
            "actor": optax.apply_updates(params["actor"], ua),
            "critic": optax.apply_updates(params["critic"], uc),
        }
        return (new, (sa, sc)), {**aux, "grad_norm": optax.tree_utils.tree_norm(grads)}

    def apply(params, opt_state, exp, key, iteration):
        del iteration  # the optimisers count their steps
        values_old = decision_values(params["critic"], exp, spec, central)
        adv, ret = ppo_targets(values_old, exp, opts.gamma, opts.lam)
        samples = _decision_samples(exp, spec, central, values_old, adv, ret, opts)

        def epoch(carry, k_epoch):
            idx, weight = minibatch_indices(k_epoch, samples["valid"], n_mb)
            return jax.lax.scan(partial(minibatch_step, samples), carry, (idx, weight))

        keys = jax.random.split(key, opts.epochs)
        (params, opt_state), auxs = jax.lax.scan(epoch, (params, opt_state), keys)
        aux = {k: jnp.mean(v) for k, v in auxs.items() if k != "grad_norm"}
        aux["grad_norm"] = auxs["grad_norm"][-1, -1]
        return params, opt_state, {**aux, **_v0_aux(values_old)}

    return Update(init=init, apply=apply)


def ppo_algorithm(name: str, options: PPOConfig | None = None) -> Algorithm:
    """IPPO (``name="ippo"``) or MAPPO (``"mappo"``) as an `Algorithm`.

    With `options` the update uses them whatever the config says (sweeps, tests);
    without, `ppo_options` reads them from the config.
    """
    if name not in _OPTION_CLASSES:
        raise ValueError(f"algo: unknown PPO learner {name!r}; allowed: ippo, mappo")
    if options is not None and options.name != name:
        raise ValueError(f"algo.name: options for {options.name!r} given to {name!r}")
    central = name == "mappo"
    loss_opts = options if options is not None else _OPTION_CLASSES[name]()
    return Algorithm(
        name=name,
        init=init_mappo if central else init_ippo,
        policy=lambda spec: partial(actor_policy, (spec, False)),
        policy_params=drone_policy_params,
        loss=partial(ppo_loss, central=central, options=loss_opts),
        make_update=partial(make_ppo_update, central=central, options=options),
    )


IPPO = ppo_algorithm("ippo")
"""IPPO as an `uavmeta.algos.base.Algorithm` (options from the config)."""

MAPPO = ppo_algorithm("mappo")
"""MAPPO as an `uavmeta.algos.base.Algorithm` (options from the config)."""
