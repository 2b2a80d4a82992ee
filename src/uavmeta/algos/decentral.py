"""VD-RL with one learner per drone: the per-drone pieces as pure functions.

With the wall-time credit (docs/learning.md), VD-RL's loss is a sum over drones of terms
each of which depends on one drone's networks only: drone n's critic and actor losses
read its own states, masks and actions, and the credit R_{n,k} of its own decisions,
the team service that lands between its decision k and its next one, which the world
computes from the team's service events and drone n's own departure times. So N learners,
each holding only its own actor and critic, that each descend their own term, make
exactly the updates of the joint (vmapped) trainer. This module holds the pieces;
`uavmeta.runner.decentral` runs them as separate processes (Ray actors).

- `make_world`: the shared simulator. Given every drone's actor it rolls out the
  iteration's episodes exactly as `uavmeta.algos.train.make_trainer` does (same keys)
  and cuts the experience into one `DroneBatch` per drone.
- `drone_loss` and `drone_update`: one drone's loss and optimiser step on its batch.
- `drone_params` / `stack_drones`: a drone's slice of the stacked parameter tree, and
  back.
- `combine_drone_aux`: the per-drone losses summed into the trainer's metrics.

A `DroneBatch` keeps a drone axis of size 1, so the stacked-network helpers of
`uavmeta.algos.networks` apply unchanged.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import optax

from uavmeta._pytree import pytree_dataclass
from uavmeta.algos import vdrl
from uavmeta.algos.base import Update, action_log_probs, make_optimizer
from uavmeta.algos.losses import gae, lambda_return_loss, policy_gradient_loss, window_return
from uavmeta.algos.networks import NetSpec, masked_entropy, net_spec, policy_mask
from uavmeta.algos.rollout import Experience
from uavmeta.algos.train import episode_batch, iteration_keys, seed_env

__all__ = [
    "DroneBatch",
    "World",
    "check_decomposable",
    "combine_drone_aux",
    "drone_batch",
    "drone_loss",
    "drone_params",
    "drone_update",
    "make_world",
    "stack_drones",
    "world_credit",
]


@pytree_dataclass
class DroneBatch:
    """What drone n receives from the world after an iteration's E episodes.

    Its own trajectory (what it observed and did: states, masks, actions, whether it
    had landed) and the credit of its decisions. Nothing in it belongs to another drone
    except the two team quantities, `credit` (team service) and `team_decisions`.
    Fields [E, 1, K, ...] (a drone axis of size 1); with seeds a leading axis S.
    """

    obs: jax.Array  # [E, 1, K, D] float32 own state s_{n,k} (0 where invalid)
    location: jax.Array  # [E, 1, K] int32 own location at decision k
    mask: jax.Array  # [E, 1, K, L] bool own allowed actions at decision k
    action: jax.Array  # [E, 1, K] int32 own action of decision k
    valid: jax.Array  # [E, 1, K] bool decision k was made (not home yet)
    credit: jax.Array  # [E, 1, K] float32 R_{n,k}: team service landing in decision k's window
    team_decisions: jax.Array  # [] int32 decisions made by the whole team over the E episodes


def check_decomposable(cfg) -> None:
    """ValueError (naming the field) unless the config's algorithm is VD-RL with a loss
    that splits by drone.

    The step credit's team TD error ``sum_k (N r_k + sum_n V_n' - sum_n V_n)^2`` couples
    every drone's critic, so only the wall-time credit runs decentralised.
    """
    if cfg.algo.name != "vdrl":
        raise ValueError(
            f"algo.name={cfg.algo.name!r}: decentralised learners are VD-RL's "
            "(its loss splits by drone)"
        )
    if cfg.algo.credit != "wall_time":
        raise ValueError(
            f"algo.credit={cfg.algo.credit!r}: decentralised learners need the wall-time "
            "credit 'wall_time' (the step credit's team TD error couples every drone's critic)"
        )


def world_credit(exp: Experience, cfg) -> jax.Array:
    """The credit R [E, N, K] of every decision that the world tells each drone: the
    team service (share of users served, by any drone) landing between the decision and
    the drone's next one (`uavmeta.algos.losses.window_return`, as `vdrl_loss` computes
    it). Drone n's row depends only on the team's service events (arrival time and
    amount) and drone n's own departure times; 0 for decisions not made."""
    check_decomposable(cfg)
    return window_return(exp.mu, exp.arrival, exp.departure, exp.valid)


def drone_batch(exp: Experience, credit: jax.Array, drone: int) -> DroneBatch:
    """Drone `drone`'s `DroneBatch` from the team's experience [E, N, K, ...] and the
    credit [E, N, K] of `world_credit`."""
    cut = slice(drone, drone + 1)
    return DroneBatch(
        obs=exp.obs[:, cut],
        location=exp.location[:, cut],
        mask=exp.mask[:, cut],
        action=exp.action[:, cut],
        valid=exp.valid[:, cut],
        credit=credit[:, cut],
        team_decisions=jnp.sum(exp.valid).astype(jnp.int32),
    )


def drone_params(params, drone: int, axis: int = 0):
    """Drone `drone`'s networks: every leaf of a stacked tree cut to size 1 on its agent
    axis `axis` (0 for one seed, 1 with a leading seed axis)."""
    return jax.tree.map(lambda x: jax.lax.slice_in_dim(x, drone, drone + 1, axis=axis), params)


def stack_drones(trees: list, axis: int = 0):
    """Inverse of `drone_params`: per-drone trees (agent axis of size 1) joined into one
    stacked tree along `axis`."""
    return jax.tree.map(lambda *xs: jnp.concatenate(xs, axis=axis), *trees)


def drone_loss(params: dict, batch: DroneBatch, spec: NetSpec, gamma, lam, entropy_coef=0.0):
    """Drone n's share of the VD-RL loss (wall-time credit) -> (loss [], aux).

    params: drone n's ``{"actor", "critic"}`` with leaves [1, ...]; batch: its
    `DroneBatch` [E, 1, K]. ``A~_{n,k}`` = GAE(gamma, lam) of
    ``R_{n,k} + gamma V_n(s_{n,k+1}) - V_n(s_{n,k})`` over the drone's own decisions;
    ``loss = mean_E sum_k (stop_grad(A~ + V_n) - V_n)^2 - mean_E sum_k stop_grad(A~)
    log pi_n - c H_n / (team decisions)``, where H_n sums the entropies of drone n's
    decisions. Summed over drones this is `uavmeta.algos.vdrl.vdrl_loss`, term by term.
    aux: critic_loss, actor_loss, entropy (drone n's share of the team's mean entropy),
    v0 (mean over episodes of V_n(s_{n,0})), all [].
    """
    v = vdrl.drone_values(params["critic"], batch.obs, batch.valid, spec)  # [E, 1, K]
    adv = gae(batch.credit, v, gamma, lam)
    critic_loss = lambda_return_loss(adv, v, batch.valid)
    logp, logits = action_log_probs(params["actor"], batch, spec)
    actor_loss = policy_gradient_loss(adv, logp, batch.valid)
    ent = masked_entropy(logits, policy_mask(batch.mask, batch.location))
    entropy = jnp.sum(jnp.where(batch.valid, ent, 0.0)) / jnp.maximum(batch.team_decisions, 1)
    aux = {
        "critic_loss": critic_loss,
        "actor_loss": actor_loss,
        "entropy": entropy,
        "v0": jnp.mean(v[:, 0, 0]),
    }
    return critic_loss + actor_loss - entropy_coef * entropy, aux


def _all_finite(tree) -> jax.Array:
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.asarray(True)


def drone_update(cfg, spec: NetSpec) -> Update:
    """One drone's learner: the optimiser step of `uavmeta.algos.base.gradient_update`
    (actor with ``train.actor_lr``, critic with ``train.critic_lr``, Adam or SGD, the same
    schedule) on the gradient of `drone_loss` with ``algo.gamma`` and ``algo.lam``. Adam
    is element-wise, so N of these make exactly the step of one Adam over the stacked
    networks.

    ``apply(params, opt_state, batch, key, iteration) -> (params, opt_state, aux)``; aux
    adds to `drone_loss`'s: ``grad_sq`` [] (squared L2 norm of drone n's gradient) and
    ``nonfinite`` [] int32 (bit 0 loss, 1 gradient, 2 parameters, as the trainer's).
    """
    check_decomposable(cfg)
    tc = cfg.train
    gamma, lam = cfg.algo.gamma, cfg.algo.lam
    opt_a, opt_c = make_optimizer(tc.actor_lr, tc), make_optimizer(tc.critic_lr, tc)

    def init(params):
        return (opt_a.init(params["actor"]), opt_c.init(params["critic"]))

    def apply(params, opt_state, batch, key, iteration):
        del key, iteration  # one deterministic full-batch step, as gradient_update
        grad_fn = jax.value_and_grad(drone_loss, has_aux=True)
        (_, aux), grads = grad_fn(params, batch, spec, gamma, lam, tc.entropy_coef)
        ua, sa = opt_a.update(grads["actor"], opt_state[0], params["actor"])
        uc, sc = opt_c.update(grads["critic"], opt_state[1], params["critic"])
        new = {
            "actor": optax.apply_updates(params["actor"], ua),
            "critic": optax.apply_updates(params["critic"], uc),
        }
        grad_sq = jnp.square(optax.tree_utils.tree_norm(grads))
        loss_bad = ~(jnp.isfinite(aux["critic_loss"]) & jnp.isfinite(aux["actor_loss"]))
        nonfinite = (
            loss_bad.astype(jnp.int32)
            + 2 * (~jnp.isfinite(grad_sq)).astype(jnp.int32)
            + 4 * (~_all_finite(new)).astype(jnp.int32)
        )
        return new, (sa, sc), {**aux, "grad_sq": grad_sq, "nonfinite": nonfinite}

    return Update(init=init, apply=apply)


def combine_drone_aux(auxes: list[dict]) -> dict:
    """The trainer's loss metrics from N drones' aux dicts (leaves [...], e.g. [S]):
    critic_loss, actor_loss, entropy and v0 summed over drones, v0_parts [..., N],
    grad_norm = sqrt(sum of the squared per-drone norms), nonfinite = bitwise or."""
    total = {k: sum(a[k] for a in auxes) for k in ("critic_loss", "actor_loss", "entropy", "v0")}
    nonfinite = auxes[0]["nonfinite"]
    for a in auxes[1:]:
        nonfinite = nonfinite | a["nonfinite"]
    return {
        **total,
        "v0_parts": jnp.stack([a["v0"] for a in auxes], axis=-1),
        "grad_norm": jnp.sqrt(sum(a["grad_sq"] for a in auxes)),
        "nonfinite": nonfinite,
    }


@dataclasses.dataclass(frozen=True)
class World:
    """The shared simulator of decentralised training, for one seed (vmap over seeds).

    - ``init(key) -> state``: the seed's world (layout, task, fixed realization), drawn
      from its key exactly as the trainer draws it;
    - ``step(state, key, iteration, actor) -> (batches, metrics)``: the iteration's E
      episodes flown with every drone's actor (leaves [N, ...]), with the trainer's keys
      for that iteration; ``batches`` is a tuple of N `DroneBatch`, ``metrics`` has G []
      and served [N] as the trainer reports them.
    """

    init: Callable
    step: Callable
    n_drones: int


def make_world(cfg) -> World:
    """Build the `World` of config `cfg` (VD-RL policy, wall-time credit)."""
    check_decomposable(cfg)
    spec = net_spec(cfg)
    policy = vdrl.ALGO.policy(spec)
    n_ep = cfg.train.episodes_per_iteration

    def init(key):
        return seed_env(key, cfg)

    def step(state, key, iteration, actor):
        # The trainer's keys and episodes for iteration i (uavmeta.algos.train.make_trainer).
        k_roll, k_real, _ = iteration_keys(key, iteration)
        pparams = vdrl.ALGO.policy_params({"actor": actor}, state[2])
        batch = episode_batch(cfg, state, policy, pparams, k_real, k_roll, n_ep, spec)
        exp = batch.experience
        credit = world_credit(exp, cfg)
        batches = tuple(drone_batch(exp, credit, n) for n in range(spec.n_drones))
        metrics = {
            "G": jnp.mean(exp.utility),
            "served": jnp.mean(jnp.sum(exp.mu, axis=-1), axis=0),
        }
        return batches, metrics

    return World(init=init, step=step, n_drones=spec.n_drones)
