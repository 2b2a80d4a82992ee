"""The parts the figures are built from, each defined once so that figures share them.

A recipe turns (context, a few parameters) into a part of the `Store`: its name, its
configuration and the function that computes it. Two figures that ask for the same
recipe with the same parameters get the same part (computed once).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from uavmeta._io import write_json_atomic
from uavmeta.reproduce.budget import Budget
from uavmeta.reproduce.parts import Store
from uavmeta.reproduce.studies import (
    ABLATION_ROWS,
    ABLATION_STEP_SIZES,
    learner_overrides,
)

__all__ = [
    "CONVERGENCE_ALGOS",
    "Context",
    "META_INITS",
    "ablation_run",
    "adaptation",
    "meta_config",
    "oracle_of_seeds",
    "training",
]

CONVERGENCE_ALGOS: dict[str, list[str]] = {
    "vdrl": learner_overrides("vdrl"),
    "qmix": learner_overrides("qmix"),
    "iac": learner_overrides("iac"),
    "as_written": [*learner_overrides("vdrl"), "algo.credit=step"],
    "ippo": learner_overrides("ippo"),
    "mappo": learner_overrides("mappo"),
    "random": ["algo.name=random"],
    "greedy": ["algo.name=greedy"],
}
"""Label -> overrides of the `paper` preset for the convergence figure; ``as_written`` is
the `paper_as_written` preset (VD-RL with the paper's step credit, eq. 8-12)."""

META_INITS = ("meta", "pre", "random", "iac")
"""The learners of the meta-learning figures: VD-RL from the meta-trained, the
pre-trained and a random initialisation ("original VD-RL"), and IAC from random."""


@dataclasses.dataclass(frozen=True)
class Context:
    """What every figure needs: the parts store, the budget and the seeds."""

    store: Store
    budget: Budget
    seeds: tuple[int, ...]

    def config(self, extra: list[str]):
        """``load_config("paper", budget overrides + extra)``."""
        from uavmeta.config import load_config

        return load_config("paper", [*self.budget.overrides(), *extra])


def training(ctx: Context, label: str, n_drones: int, overrides: list[str] | None = None):
    """Part ``LABEL-N{n}``: the run of a `CONVERGENCE_ALGOS` label (or `overrides`) on
    the seeds, ``budget.iterations`` iterations, N drones -> `uavmeta.runner.runs.Run`."""
    ov = CONVERGENCE_ALGOS[label] if overrides is None else overrides
    cfg = ctx.config(
        [f"world.n_drones={n_drones}", f"train.iterations={ctx.budget.iterations}", *ov]
    )
    return ctx.store.train(f"{label}-N{n_drones}", cfg, ctx.seeds)


def ablation_run(ctx: Context, row: str):
    """The run of ablation row `row` (`uavmeta.reproduce.studies.ABLATION_ROWS`) with the
    common step sizes; row A is the convergence figure's IAC run when the settings agree."""
    ov = [*ABLATION_ROWS[row][1], *ABLATION_STEP_SIZES]
    n = ctx.budget.main_drones
    if sorted(ov) == sorted(CONVERGENCE_ALGOS["iac"]):
        return training(ctx, "iac", n)
    return training(ctx, f"ablation_{row}", n, ov)


def oracle_of_seeds(ctx: Context, n_drones: int) -> list[dict]:
    """Part ``oracle-N{n}``: the oracle (`uavmeta.oracle.oracle_utility`, the budget's
    time and node limits) of every seed's world -> one dict per seed: seed, G,
    upper_bound, proven, seconds, stopped_by."""
    from uavmeta.oracle import oracle_utility
    from uavmeta.scenario.instance import generate_instance

    cfg = ctx.config([f"world.n_drones={n_drones}"])
    limit, nodes = ctx.budget.oracle_seconds, ctx.budget.oracle_nodes

    def compute(folder: Path) -> None:
        rows = []
        for s in ctx.store.bar(ctx.seeds, f"oracle N={n_drones}"):
            inst = generate_instance(cfg, int(s))
            res = oracle_utility(inst, time_limit=limit, node_limit=nodes)
            rows.append(
                {
                    "seed": int(s),
                    "G": float(res.utility),
                    "upper_bound": float(res.upper_bound),
                    "proven": bool(res.proven),
                    "seconds": float(res.seconds),
                    "stopped_by": res.stopped_by,
                }
            )
        write_json_atomic(rows, folder / "oracle.json")

    ident = {
        "kind": "oracle",
        "seeds": list(ctx.seeds),
        "time_limit": limit,
        "node_limit": nodes,
        "config": {k: v for k, v in cfg.model_dump(mode="json").items() if k != "run"},
    }
    path = ctx.store.compute(f"oracle-N{n_drones}", ident, compute)
    return json.loads((path / "oracle.json").read_text())


def meta_config(ctx: Context, n_drones: int, extra: list[str] | None = None):
    """The config of the meta-learning parts with N drones: the budget's meta-iterations,
    tasks and adaptation iterations (VD-RL's step sizes unless `extra` says otherwise)."""
    b = ctx.budget
    return ctx.config(
        [
            f"world.n_drones={n_drones}",
            f"meta.meta_iterations={b.meta_iterations}",
            f"meta.tasks={b.meta_tasks}",
            f"train.iterations={b.adapt_iterations}",
            *(extra or []),
        ]
    )


META_SEED = 0
"""The run seed of every meta-learning part: it names the layout and the task streams."""


def meta_inits(ctx: Context, n_drones: int) -> dict:
    """Parts ``meta-N{n}`` and ``pre-N{n}`` -> {"meta": folder, "pre": folder}."""
    cfg = meta_config(ctx, n_drones)
    return {
        "meta": ctx.store.meta_train(f"meta-N{n_drones}", cfg, META_SEED),
        "pre": ctx.store.pretrain(f"pre-N{n_drones}", cfg, META_SEED),
    }


def adaptation(ctx: Context, n_drones: int, init: str):
    """Part ``adapt-INIT-N{n}``: VD-RL (IAC for ``iac``) adapting from `init` (one of
    `META_INITS`) to ``len(seeds)`` unseen tasks, one run each -> (run.json, metrics,
    oracle per task) as `Store.adapt`."""
    from uavmeta.meta.runs import load_init

    inits = meta_inits(ctx, n_drones)
    _, _, _, trained = load_init(inits["meta"])
    params = None
    if init in ("meta", "pre"):
        _, _, params, trained = load_init(inits[init])
    cfg = meta_config(ctx, n_drones, learner_overrides("iac") if init == "iac" else None)
    b = ctx.budget
    main = n_drones == b.main_drones
    seconds = b.oracle_seconds if main else b.sweep_oracle_seconds
    nodes = b.oracle_nodes if main else b.sweep_oracle_nodes
    return ctx.store.adapt(
        f"adapt-{init}-N{n_drones}",
        cfg,
        META_SEED,
        init="random" if init == "iac" else init,
        init_params=params,
        trained_tasks=trained,
        n_tasks=len(ctx.seeds),
        n_seeds=1,
        oracle_seconds=seconds,
        oracle_nodes=nodes,
        oracle_cache=ctx.store.path("oracle-cache"),
    )
