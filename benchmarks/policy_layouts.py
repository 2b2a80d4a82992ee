"""How the rollout applies the per-drone actors, three ways, in one process.

The rollout asks the deciding drone's actor for logits at every event, and training
runs ``jit(vmap(train))`` over seeds, so the actor weights carry a seed axis inside the
event loop. Three layouts of the same arithmetic:

- ``table`` (the current design, `uavmeta.algos.networks.drone_table`): every drone's
  weights side by side ``[D_in, N * H]``, built once per iteration; one plain matmul
  per layer, then the drone's row.
- ``einsum`` (the design before it, written out here as the baseline): the stacked
  weights ``[N, D_in, H]`` contracted in the loop, ``einsum("d,ndh->nh")``.
- ``gather`` (`uavmeta.algos.networks.actor_policy_reference`): the drone's network
  indexed out of the stacked weights, then applied.

Each is a full VD-RL training iteration (rollout and update) of the ``paper`` preset,
timed at S seeds x E episodes per iteration. Run: ``python benchmarks/policy_layouts.py
[--quick]``; prints a table, then one JSON line with iterations/s and the ratios of
``table`` against ``einsum``.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from functools import partial

import jax
import jax.numpy as jnp
from _script import run_script

from uavmeta.algos import vdrl
from uavmeta.algos.networks import actor_policy_reference, drone_state, policy_mask
from uavmeta.config import load_config
from uavmeta.env.policies import masked_categorical
from uavmeta.runner.bench import time_train


def _einsum_policy(spec_shared, policy_params, view, mask, u):
    """The previous design: stacked weights contracted inside the event loop."""
    spec, _ = spec_shared
    actor, mission_time = policy_params
    x = drone_state(view.location, view.departure, view.flights, mission_time, spec)
    act = {"tanh": jnp.tanh, "relu": jax.nn.relu, "elu": jax.nn.elu}[spec.activation]
    for i, layer in enumerate(actor):
        x = (jnp.einsum("d,ndh->nh", x, layer["w"]) + layer["b"])[view.drone]
        if i < len(actor) - 1:
            x = act(x)
    return masked_categorical(x, policy_mask(mask, view.location), u)


def _variant(policy) -> object:
    return dataclasses.replace(
        vdrl.ALGO,
        policy=lambda spec: partial(policy, (spec, False)),
        policy_params=lambda params, env: (params["actor"], env.mission_time),
    )


def main(quick: bool) -> dict:
    cfg = load_config("paper")
    layouts = {
        "table": "vdrl",
        "einsum": _variant(_einsum_policy),
        "gather": _variant(actor_policy_reference),
    }
    shapes = [(10, 1, 100 if quick else 400), (32, 64, 2 if quick else 6)]
    rows = []
    for seeds, episodes, iterations in shapes:
        for name, algo in layouts.items():
            r = time_train(
                cfg, algo, n_seeds=seeds, iterations=iterations, episodes=episodes, calls=1
            )
            rows.append({"layout": name, **r})
            print(
                f"{name:7s} S={seeds:3d} E={episodes:3d}: {r['it_per_s']:8.1f} it/s "
                f"{r['episodes_per_s']:10,.0f} episodes/s (first call {r['first_call_s']:.1f} s)",
                flush=True,
            )
    doc = {"bench": "policy_layouts", "quick": quick, "device": str(jax.devices()[0])}
    for seeds, episodes, _ in shapes:
        at = {r["layout"]: r for r in rows if r["seeds"] == seeds and r["episodes"] == episodes}
        tag = f"{seeds}seeds_{episodes}ep"
        for name in layouts:
            doc[f"{name}_{tag}_it_per_s"] = at[name]["it_per_s"]
        doc[f"table_vs_einsum_{tag}"] = at["table"]["it_per_s"] / at["einsum"]["it_per_s"]
    print(json.dumps(doc))
    return doc


if __name__ == "__main__":
    run_script(lambda: main("--quick" in sys.argv[1:]), "policy_layouts")
