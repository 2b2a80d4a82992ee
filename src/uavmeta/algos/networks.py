"""Actor, critic and mixer networks as plain parameter trees and pure functions.

A network is a list of dense layers ``[{"w": [D_in, D_out], "b": [D_out]}, ...]``.
Per-drone networks (VD-RL, QMIX) are the same tree with a leading agent axis on
every leaf, ``w: [N, D_in, D_out]``, applied with `jax.vmap` over that axis
(`apply_stacked`); the shared network of IAC has no agent axis and sees the drone id
appended to its input (`with_drone_id`).

The policy of every learner is `actor_policy`: a masked categorical over the C + 1
actions whose logits come from the drone's own actor and its own state
``[one_hot(l, C+1), tau / T, k / K]`` (docs/learning.md).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp

from uavmeta.env.core import DroneView
from uavmeta.env.core import drone_state as env_drone_state
from uavmeta.env.policies import masked_categorical, masked_log_softmax

__all__ = [
    "NetSpec",
    "actor_logits",
    "actor_policy",
    "actor_policy_reference",
    "apply_stacked",
    "apply_stacked_reference",
    "init_mlp",
    "init_stacked",
    "masked_entropy",
    "mlp_apply",
    "drone_logits",
    "drone_policy_params",
    "drone_table",
    "drone_state",
    "global_state",
    "net_spec",
    "policy_mask",
    "with_drone_id",
]

_ACTIVATIONS = {"tanh": jnp.tanh, "relu": jax.nn.relu, "elu": jax.nn.elu}


@dataclasses.dataclass(frozen=True)
class NetSpec:
    """Static description of the networks of one world (hashable, no arrays)."""

    n_drones: int  # N
    n_locations: int  # L = C + 1 (actions and one-hot width)
    actor_hidden: tuple[int, ...]
    critic_hidden: tuple[int, ...]
    activation: str
    init: str
    actor_out_scale: float
    critic_out_scale: float
    mixer_embed: int
    mixer_hyper_hidden: int
    max_steps: int  # K

    @property
    def obs_dim(self) -> int:
        """D = C + 3, the width of a drone state ``[one_hot(l, C+1), tau/T, k/K]``."""
        return self.n_locations + 2


def net_spec(cfg) -> NetSpec:
    """The `NetSpec` of a `uavmeta.config.Config` (world sizes and its network section)."""
    n = cfg.network
    return NetSpec(
        n_drones=cfg.world.n_drones,
        n_locations=cfg.world.n_clusters + 1,
        actor_hidden=tuple(n.actor_hidden),
        critic_hidden=tuple(n.critic_hidden),
        activation=n.activation,
        init=n.init,
        actor_out_scale=n.actor_out_scale,
        critic_out_scale=n.critic_out_scale,
        mixer_embed=n.mixer_embed,
        mixer_hyper_hidden=n.mixer_hyper_hidden,
        max_steps=cfg.world.max_steps,
    )


def _orthogonal(key: jax.Array, shape: tuple[int, ...], gain: float, dtype) -> jax.Array:
    """Orthogonal matrices [..., D_in, D_out] (batched QR of a Gaussian draw) times gain."""
    *lead, d_in, d_out = shape
    tall = d_in >= d_out
    a = jax.random.normal(key, (*lead, max(d_in, d_out), min(d_in, d_out)), dtype)
    q, r = jnp.linalg.qr(a)
    q = q * jnp.sign(jnp.diagonal(r, axis1=-2, axis2=-1))[..., None, :]
    return gain * (q if tall else jnp.swapaxes(q, -1, -2))


def init_mlp(
    key: jax.Array,
    sizes: Sequence[int],
    init: str = "lecun_normal",
    out_scale: float = 1.0,
    dtype=jnp.float32,
    lead: tuple[int, ...] = (),
) -> list[dict]:
    """Dense layers for widths ``sizes = (D_in, H_1, ..., D_out)``.

    Hidden layers use gain sqrt(2) (orthogonal) or 1, the output layer `out_scale`;
    biases are 0. Returns ``[{"w": [*lead, D_i, D_{i+1}], "b": [*lead, D_{i+1}]}, ...]``;
    a non-empty `lead` (for example ``(N,)``) draws that many independent networks.
    `lecun_normal` and `glorot_uniform` take all weights from one random draw: every
    threefry call costs about a second of XLA compile time on CPU.
    """
    shapes = [(*lead, d_in, d_out) for d_in, d_out in zip(sizes[:-1], sizes[1:], strict=True)]
    gains = [2.0**0.5 if init == "orthogonal" else 1.0] * (len(shapes) - 1) + [out_scale]
    if init == "orthogonal":
        keys = jax.random.split(key, len(shapes))
        ws = [_orthogonal(k, sh, g, dtype) for k, sh, g in zip(keys, shapes, gains, strict=True)]
    elif init in ("lecun_normal", "glorot_uniform"):
        sizes_flat = [math.prod(sh) for sh in shapes]
        if init == "lecun_normal":
            flat = jax.random.normal(key, (sum(sizes_flat),), dtype)
        else:
            flat = jax.random.uniform(key, (sum(sizes_flat),), dtype, -1.0, 1.0)
        parts = jnp.split(flat, list(itertools.accumulate(sizes_flat))[:-1])
        ws = []
        for part, sh, g in zip(parts, shapes, gains, strict=True):
            d_in, d_out = sh[-2:]
            scale = (
                1.0 / math.sqrt(d_in) if init == "lecun_normal" else math.sqrt(6.0 / (d_in + d_out))
            )
            ws.append(g * scale * part.reshape(sh))
    else:
        raise ValueError(f"network.init: unknown initialisation {init!r}")
    return [
        {"w": w, "b": jnp.zeros((*sh[:-2], sh[-1]), dtype)}
        for w, sh in zip(ws, shapes, strict=True)
    ]


def init_stacked(
    key: jax.Array,
    n: int,
    sizes: Sequence[int],
    init: str = "lecun_normal",
    out_scale: float = 1.0,
    dtype=jnp.float32,
) -> list[dict]:
    """`n` independent MLPs stacked on a leading agent axis: every leaf is [n, ...]."""
    return init_mlp(key, sizes, init, out_scale, dtype, lead=(n,))


def mlp_apply(layers: list[dict], x: jax.Array, activation: str = "tanh") -> jax.Array:
    """Apply dense layers to ``x [..., D_in] -> [..., D_out]`` (activation between layers)."""
    act = _ACTIVATIONS[activation]
    for i, layer in enumerate(layers):
        x = x @ layer["w"] + layer["b"]
        if i < len(layers) - 1:
            x = act(x)
    return x


def apply_stacked(
    layers: list[dict], x: jax.Array, activation: str = "tanh", agent_axis: int = 0
) -> jax.Array:
    """Apply per-drone MLPs (leaves [N, ...]) to inputs with the agent axis at
    `agent_axis`: ``x [..., N, ..., D_in] -> [..., N, ..., D_out]`` (same positions).

    Each drone's inputs are flattened to one row axis ``[N, R, D_in]`` first: XLA on CPU
    runs the weight gradients, contractions over the rows, faster over one axis than over
    several (``[E, K]`` of an experience); a VD-RL update at 64 episodes takes about 15%
    less time (docs/learning.md, Throughput). Equal, up to float rounding, to
    `apply_stacked_reference`.
    """
    xs = jnp.moveaxis(x, agent_axis, 0)
    rows = xs.shape[1:-1]
    flat = xs.reshape(xs.shape[0], math.prod(rows), xs.shape[-1])
    out = jax.vmap(lambda p, xi: mlp_apply(p, xi, activation))(layers, flat)
    return jnp.moveaxis(out.reshape(xs.shape[0], *rows, out.shape[-1]), 0, agent_axis)


def apply_stacked_reference(
    layers: list[dict], x: jax.Array, activation: str = "tanh", agent_axis: int = 0
) -> jax.Array:
    """`apply_stacked` written plainly: each drone's MLP vmapped over the agent axis, the
    inputs' row axes as they are. Shapes as `apply_stacked`."""
    xs = jnp.moveaxis(x, agent_axis, 0)
    out = jax.vmap(lambda p, xi: mlp_apply(p, xi, activation))(layers, xs)
    return jnp.moveaxis(out, 0, agent_axis)


def with_drone_id(obs: jax.Array, drone: jax.Array, n_drones: int) -> jax.Array:
    """Append ``one_hot(drone, N)`` to states: obs [..., D], drone [...] int -> [..., D + N]."""
    return jnp.concatenate([obs, jax.nn.one_hot(drone, n_drones, dtype=obs.dtype)], axis=-1)


def drone_state(location, departure, flights, mission_time, spec: NetSpec) -> jax.Array:
    """Network input ``[one_hot(l, C+1), tau/T, k/K]``: `uavmeta.env.core.drone_state`
    with the world's sizes from `spec`. location, flights [...] int, departure [...] s,
    mission_time broadcastable to [...] -> [..., D]."""
    return env_drone_state(
        location, departure, flights, mission_time, spec.n_locations, spec.max_steps
    )


def global_state(obs: jax.Array, valid: jax.Array) -> jax.Array:
    """``S_k`` [E, K, N (D + 1)], the global state of the centralised critics (QMIX's
    mixer, MAPPO): every drone's state and validity flag at step k.
    obs [E, N, K, D], valid [E, N, K]."""
    x = jnp.concatenate([obs, valid[..., None].astype(obs.dtype)], axis=-1)  # [E, N, K, D+1]
    x = jnp.moveaxis(x, 1, 2)  # [E, K, N, D+1]
    return x.reshape(*x.shape[:2], -1)


def policy_mask(mask: jax.Array, location: jax.Array) -> jax.Array:
    """The policy's support: the env's mask [..., L] without the drone's own cluster
    (location [...] int). The amended world rule already refuses a zero-length flight to
    the cluster a drone is at; this keeps every learner on that rule whatever the env
    build, and is the identity where the env applies it. Home (index C) is never
    removed, so at least one action stays allowed."""
    n_loc = mask.shape[-1]
    stay = jax.nn.one_hot(location, n_loc, dtype=bool) & (location < n_loc - 1)[..., None]
    return mask & ~stay


def actor_logits(actor, obs: jax.Array, spec: NetSpec, shared: bool = False) -> jax.Array:
    """Logits [..., N, ..., L] for states ``obs`` whose axis -3 ... is the agent axis.

    ``obs`` is [E, N, K, D] (experience) and the agent axis is 1. Per-drone actors when
    ``shared`` is False (leaves [N, ...]); one shared actor with the drone id otherwise.
    """
    if shared:
        drone = jnp.broadcast_to(jnp.arange(spec.n_drones)[None, :, None], obs.shape[:-1])
        return mlp_apply(actor, with_drone_id(obs, drone, spec.n_drones), spec.activation)
    return apply_stacked(actor, obs, spec.activation, agent_axis=1)


def actor_policy(
    spec_shared: tuple[NetSpec, bool], policy_params, view: DroneView, mask: jax.Array, u: jax.Array
):
    """`uavmeta.env.core.Policy` of a learned actor; bind the first argument with
    `functools.partial`.

    ``policy_params = (actor, mission_time)``: actor is the `drone_table` of the per-drone
    actor (`drone_policy_params`), or the shared network's layers (unbatched, with drone
    id); mission_time [] seconds. Returns
    (action [] int32, logp []) sampled from the masked softmax by inverse CDF.
    Per-drone logits come from `drone_logits`; `actor_policy_reference` is the same
    policy written plainly.
    """
    spec, shared = spec_shared
    actor, mission_time = policy_params
    obs = drone_state(view.location, view.departure, view.flights, mission_time, spec)  # [D]
    if shared:
        logits = mlp_apply(actor, with_drone_id(obs, view.drone, spec.n_drones), spec.activation)
    else:
        logits = drone_logits(actor, obs, view.drone, spec.activation)
    return masked_categorical(logits, policy_mask(mask, view.location), u)


def drone_table(actor) -> list[dict]:
    """Per-drone actor layers (leaves ``w [N, D_in, H]``, ``b [N, H]``) laid out for
    `drone_logits`: ``[{"w": [D_in, N * H], "b": [N, H]}, ...]``, every drone's weights
    side by side, so one plain matmul applies all N networks.

    Built once per iteration (the learners' ``policy_params``), outside the rollout's
    event loop: XLA on CPU runs the equivalent in-loop ``einsum("d,ndh->nh")`` about ten
    times slower once the weights carry a seed axis (``jit(vmap(train))``).
    """
    table = []
    for layer in actor:
        w = layer["w"]
        n, d_in, h = w.shape[-3:]
        w_side = jnp.swapaxes(w, -3, -2).reshape(*w.shape[:-3], d_in, n * h)
        table.append({"w": w_side, "b": layer["b"]})
    return table


def drone_logits(table, obs: jax.Array, drone: jax.Array, activation: str = "tanh"):
    """Output [D_out] of drone `drone`'s network at its state obs [D]; `table` is
    `drone_table` of the per-drone actor.

    The rollout vmaps this over episodes whose deciding drones differ. Indexing the
    weights by a batched drone index would copy that drone's whole network per episode
    and event (about 20 kB). Instead every layer applies all N drones' weights to the
    one input, a single matmul against the side-by-side weights, and keeps the drone's
    row of the result before the activation: N times the arithmetic, no weight copies,
    several times faster on CPU. Equal, up to float rounding, to
    ``mlp_apply(tree.map(lambda p: p[drone], actor), obs)``.
    """
    act = _ACTIVATIONS[activation]
    x = obs
    for i, layer in enumerate(table):
        n, h = layer["b"].shape[-2:]
        x = ((x @ layer["w"]).reshape(n, h) + layer["b"])[drone]  # [N, H] -> [H]
        if i < len(table) - 1:
            x = act(x)
    return x


def drone_policy_params(params: dict, env) -> tuple:
    """``policy_params`` of a learner with per-drone actors (``params["actor"]`` leaves
    [N, ...]) for `actor_policy`: (`drone_table` of the actor, mission time T [] s)."""
    return drone_table(params["actor"]), env.mission_time


def actor_policy_reference(
    spec_shared: tuple[NetSpec, bool], policy_params, view: DroneView, mask: jax.Array, u: jax.Array
):
    """`actor_policy` written plainly: the deciding drone's network is indexed out of
    the stacked weights (leaves [N, ...], not a `drone_table`) and applied. Same
    results; the tests compare the two and `uavmeta bench train` runs it as the previous
    design."""
    spec, shared = spec_shared
    actor, mission_time = policy_params
    obs = drone_state(view.location, view.departure, view.flights, mission_time, spec)  # [D]
    if shared:
        logits = mlp_apply(actor, with_drone_id(obs, view.drone, spec.n_drones), spec.activation)
    else:
        mine = jax.tree.map(lambda p: p[view.drone], actor)
        logits = mlp_apply(mine, obs, spec.activation)
    return masked_categorical(logits, policy_mask(mask, view.location), u)


def masked_entropy(logits: jax.Array, mask: jax.Array) -> jax.Array:
    """Entropy (nats) of the masked softmax: logits, mask [..., L] -> [...]."""
    logp = masked_log_softmax(logits, mask)
    return -jnp.sum(jnp.where(mask, jnp.exp(logp) * logp, 0.0), axis=-1)
