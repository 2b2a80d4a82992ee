"""Spreading independent seeds over the local devices (one XLA host device per core).

A jitted program runs on one device, and on CPU one device is one core: training S
seeds as ``jit(vmap(train))`` leaves every other core idle. `over_devices` splits the
leading seed axis across the local devices with `jax.shard_map`; the seeds never talk
to each other, so each device runs the same vmapped program on its share, with no
communication, and every seed's numbers are those of the one-device run.

On CPU the devices exist only if XLA was asked for them before its first use:
`host_devices` (the `uavmeta` command line calls it at start-up) sets one per CPU the
process may use (`uavmeta._host.cpu_count`).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from uavmeta._host import host_devices

__all__ = ["host_devices", "over_devices"]

_AXIS = "seeds"


def _leading(tree) -> int:
    sizes = {x.shape[0] for x in jax.tree.leaves(tree)}
    if len(sizes) != 1:
        raise ValueError(f"over_devices: inputs need one common leading axis, got {sorted(sizes)}")
    return sizes.pop()


def over_devices(fn: Callable, devices: int | None = None) -> Callable:
    """Jit `fn` with its leading (seed) axis split across local devices.

    `fn` maps arrays (any pytrees) whose leaves share a leading axis S to outputs whose
    leaves have that axis S too, seed i of the output depending only on seed i of the
    inputs (a vmapped per-seed function). The returned function computes the same
    thing, with ceil(S / D) seeds on each of D devices (``devices``: at most that many;
    default all local ones): S is padded by repeating the first seed and the padding
    is dropped from the outputs. With one device it is ``jax.jit(fn)``.
    """
    devs = jax.local_devices()[: devices or None]
    if len(devs) <= 1:
        return jax.jit(fn)
    mesh = jax.sharding.Mesh(np.asarray(devs), (_AXIS,))
    spec = jax.sharding.PartitionSpec(_AXIS)
    # No collectives inside, so the varying-axis bookkeeping (which would ask every
    # scan carry built from constants to be cast) checks nothing here.
    sharded = jax.jit(jax.shard_map(fn, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False))
    n_dev = len(devs)

    def call(*args):
        size = _leading(args)
        pad = -size % n_dev
        if pad:
            args = jax.tree.map(
                lambda x: jnp.concatenate([x, jnp.repeat(x[:1], pad, axis=0)]), args
            )
        out = sharded(*args)
        return jax.tree.map(lambda x: x[:size], out) if pad else out

    return call
