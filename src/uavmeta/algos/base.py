"""The shape every algorithm module exposes to the training loop (`Algorithm`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import optax

from uavmeta.algos.networks import NetSpec, actor_logits, masked_entropy, policy_mask
from uavmeta.config import ALGO_CONFIGS
from uavmeta.env.policies import masked_log_softmax

__all__ = [
    "Algorithm",
    "Update",
    "action_log_probs",
    "gradient_update",
    "loss_with_aux",
    "make_optimizer",
    "mean_entropy",
    "step_size",
]


@dataclasses.dataclass(frozen=True)
class Algorithm:
    """An algorithm as data: pure functions, no state.

    - ``init(key, spec) -> params`` (``{}`` for heuristics)
    - ``policy(spec) -> Policy`` (a static callable for `uavmeta.env.core.rollout`)
    - ``policy_params(params, env) -> Any`` (what that policy takes as its parameters)
    - ``loss(params, exp, spec, gamma, entropy_coef, **options) -> (loss [], aux)``, None
      when the algorithm does not learn; aux has ``critic_loss``, ``actor_loss``,
      ``entropy`` [] and ``v0`` [] (V(S_0)), ``v0_parts`` [N] (V_n(s_{n,0})), episode
      means; ``options`` come from ``loss_options(cfg.algo)``.
    - ``make_update(algorithm, cfg, spec) -> Update``: how an experience becomes new
      parameters. The default, `gradient_update`, takes one optimiser step on the
      gradient of `loss`; algorithms with several epochs over minibatches (PPO) bring
      their own.
    - ``configure(algorithm, opts) -> Algorithm``: the variant that the options section
      `opts` (``cfg.algo``) selects, when an option changes the networks themselves
      (IAC's ``shared_network``); None: the options change only the loss.
    """

    name: str
    init: Callable[[jax.Array, NetSpec], Any]
    policy: Callable[[NetSpec], Callable]
    policy_params: Callable[[Any, Any], Any]
    loss: Callable | None = None
    loss_options: Callable[[Any], dict] = lambda algo_cfg: {}
    """``cfg.algo -> dict`` of extra keyword arguments of `loss` (algorithm options)."""
    make_update: Callable[..., Update] | None = None
    """``(algorithm, cfg, spec) -> Update``; None: `gradient_update`."""
    configure: Callable[..., Algorithm] | None = None
    """``(algorithm, cfg.algo) -> Algorithm``; None: the options select no other networks."""

    def __post_init__(self) -> None:
        # A learner of the user's own is built in their file: a wrong field is named
        # there, when the file is imported, not met as "object is not callable" later.
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"Algorithm.name: expected a non-empty string, got {self.name!r}")
        for field in ("init", "policy", "policy_params", "loss_options"):
            if not callable(getattr(self, field)):
                raise TypeError(
                    f"Algorithm {self.name!r}: {field} must be a function, got "
                    f"{type(getattr(self, field)).__name__}"
                )
        for field in ("loss", "make_update", "configure"):
            value = getattr(self, field)
            if value is not None and not callable(value):
                raise TypeError(
                    f"Algorithm {self.name!r}: {field} must be a function or None, got "
                    f"{type(value).__name__}"
                )

    @property
    def learns(self) -> bool:
        """True when the algorithm has a loss to descend."""
        return self.loss is not None

    def configured(self, opts) -> Algorithm:
        """This algorithm as its options section `opts` (``cfg.algo``) configures it;
        TypeError when `configure` returns something other than an `Algorithm`."""
        if self.configure is None:
            return self
        variant = self.configure(self, opts)
        if not isinstance(variant, Algorithm):
            raise TypeError(
                f"Algorithm {self.name!r}: configure must return an Algorithm, got "
                f"{type(variant).__name__}"
            )
        return variant

    def updater(self, cfg, spec: NetSpec) -> Update:
        """The `Update` of this algorithm under config `cfg` (see `make_update`)."""
        make = self.make_update if self.make_update is not None else gradient_update
        return make(self, cfg, spec)


@dataclasses.dataclass(frozen=True)
class Update:
    """How a learner turns experience into new parameters, as two pure functions.

    - ``init(params) -> opt_state``
    - ``apply(params, opt_state, exp, key, iteration) -> (params, opt_state, aux)``:
      `exp` an `uavmeta.algos.rollout.Experience` [E, N, K, ...], `key` a PRNG key for
      minibatch shuffling and the like, `iteration` [] int32 the update's index. `aux`
      holds the loss's aux dict plus ``grad_norm`` [] (global L2 norm of the gradient of
      the update's last step), which the training loop's non-finite guard reads.
    """

    init: Callable[[Any], Any]
    apply: Callable[..., tuple[Any, Any, dict]]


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


def gradient_update(algorithm: Algorithm, cfg, spec: NetSpec) -> Update:
    """One optimiser step per experience on the gradient of ``algorithm.loss``: the
    actors with step size ``train.actor_lr``, the critics (and any mixer) with
    ``train.critic_lr``; the schedule of `step_size` counts updates. The discount and
    the loss options come from ``cfg.algo``, which must be this algorithm's section when
    the algorithm has one (`uavmeta.config.ALGO_CONFIGS`). A learner of the user's own,
    with no section of its own, reads them from whichever learner's section the config
    holds (VD-RL's by default; docs/extending.md)."""
    tc = cfg.train
    if algorithm.name in ALGO_CONFIGS and cfg.algo.name != algorithm.name:
        # A learner of the user's own named like a library learner lands here too.
        raise ValueError(
            f"algo.name: the config's options section is {cfg.algo.name!r}'s, but the "
            f"learner is named {algorithm.name!r}, a library learner's name, and reads "
            f"that learner's section: set algo.name={algorithm.name}, or give a learner "
            "of your own a name of its own"
        )
    if not hasattr(cfg.algo, "gamma"):
        raise ValueError(
            f"algo.name={cfg.algo.name!r}: {algorithm.name!r} takes its discount from the "
            "config's algo section, and this one has no gamma; use a learner's section "
            "(for example algo.name=vdrl)"
        )
    opt_a, opt_c = make_optimizer(tc.actor_lr, tc), make_optimizer(tc.critic_lr, tc)
    options = algorithm.loss_options(cfg.algo)
    gamma = cfg.algo.gamma

    def init(params):
        if not (isinstance(params, dict) and {"actor", "critic"} <= params.keys()):
            have = sorted(params) if isinstance(params, dict) else type(params).__name__
            raise TypeError(
                f"algo {algorithm.name!r}: init must return a dict with 'actor' and 'critic' "
                f"(each has its own step size), got {have}"
            )
        return (opt_a.init(params["actor"]), opt_c.init(params["critic"]))

    def checked_loss(*args, **kwargs):
        out = algorithm.loss(*args, **kwargs)
        if not (isinstance(out, tuple) and len(out) == 2 and isinstance(out[1], dict)):
            raise TypeError(
                f"algo {algorithm.name!r}: loss must return (loss [], aux dict), got "
                + (
                    f"one array of shape {out.shape}"
                    if hasattr(out, "shape")
                    else type(out).__name__
                )
            )
        return out

    def apply(params, opt_state, exp, key, iteration):
        del key, iteration  # one deterministic full-batch step
        grad_fn = jax.value_and_grad(checked_loss, has_aux=True)
        (_, aux), grads = grad_fn(params, exp, spec, gamma, tc.entropy_coef, **options)
        ua, sa = opt_a.update(grads["actor"], opt_state[0], params["actor"])
        uc, sc = opt_c.update(grads["critic"], opt_state[1], params["critic"])
        new = {
            **params,
            "actor": optax.apply_updates(params["actor"], ua),
            "critic": optax.apply_updates(params["critic"], uc),
        }
        return new, (sa, sc), {**aux, "grad_norm": optax.tree_utils.tree_norm(grads)}

    return Update(init=init, apply=apply)


def action_log_probs(actor, exp, spec: NetSpec, shared: bool = False):
    """Differentiable ``log pi(a_{n,k} | s_{n,k})`` [E, N, K] and logits [E, N, K, L],
    recomputed from the recorded states, masks and actions of an `Experience` (under the
    policy's support `policy_mask`, as in the rollout)."""
    logits = actor_logits(actor, exp.obs, spec, shared)
    logp_all = masked_log_softmax(logits, policy_mask(exp.mask, exp.location))
    logp = jnp.take_along_axis(logp_all, exp.action[..., None], axis=-1)[..., 0]
    return jnp.where(exp.valid, logp, 0.0), logits


def mean_entropy(logits, exp, spec: NetSpec) -> jax.Array:
    """Mean policy entropy (nats) over the valid decisions of an `Experience` -> []."""
    ent = masked_entropy(logits, policy_mask(exp.mask, exp.location))
    n = jnp.maximum(jnp.sum(exp.valid), 1)
    return jnp.sum(jnp.where(exp.valid, ent, 0.0)) / n


def loss_with_aux(critic_loss, actor_loss, entropy, values, entropy_coef=0.0, team_v0=None):
    """The total loss ``critic + actor - c H`` and the aux dict every learner reports.

    critic_loss, actor_loss, entropy []; values [E, N, K] per-drone values;
    team_v0 [E] the team value V(S_0) when it is not ``sum_n V_n(s_{n,0})`` (QMIX's mixer).
    """
    if team_v0 is None:
        team_v0 = jnp.sum(values[:, :, 0], axis=-1)
    aux = {
        "critic_loss": critic_loss,
        "actor_loss": actor_loss,
        "entropy": entropy,
        "v0": jnp.mean(team_v0),
        "v0_parts": jnp.mean(values[:, :, 0], axis=0),
    }
    return critic_loss + actor_loss - entropy_coef * entropy, aux
