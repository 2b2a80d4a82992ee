"""How much computation `uavmeta reproduce` spends: the quick (CI) and full budgets.

A budget fixes every size the figures use. The world is the ``paper`` preset (quick: a
small version of it), the seeds are ``0 .. seeds-1`` (``--seeds`` changes them), and
each figure takes its iterations from here; docs/reproduce.md says why these values.
The oracle's searches stop at their node limits, well inside their time limits on this
project's machine, so that its lines do not depend on the machine's speed or load.
"""

from __future__ import annotations

import dataclasses

__all__ = ["BUDGETS", "Budget", "FULL", "QUICK"]


@dataclasses.dataclass(frozen=True)
class Budget:
    """The sizes of one reproduction (every count is per seed unless said otherwise)."""

    name: str  # "quick" or "full"
    seeds: int  # training seeds (worlds) of every trained part; unseen tasks of the meta parts
    world: tuple[str, ...]  # overrides of the `paper` preset applied to every part
    main_drones: int  # N of the convergence and meta-learning figures (the paper: 5)
    iterations: int  # training iterations of the convergence, ablation and 2-drone runs
    value_start: int  # value-within-iterations: iterations trained before the 5 recorded
    meta_iterations: int  # M, meta-iterations of every meta-training (and pre-training)
    meta_tasks: int  # J, tasks per meta-iteration
    adapt_iterations: int  # VD-RL iterations of each adaptation to an unseen task
    early_iteration: int  # trajectories: the early snapshot (the paper: iteration 100)
    sweep_drones: tuple[int, ...]  # N of iterations-vs-drones and service-vs-drones
    oracle_seconds: float  # oracle time limit per world of the convergence / meta figures
    oracle_nodes: int  # ... and its node limit (reached first: the same plan however loaded)
    sweep_oracle_seconds: float  # oracle time limit per unseen task of the other N
    sweep_oracle_nodes: int  # ... and its node limit
    chunk: int  # run.chunk_iterations (a Ctrl-C loses at most one chunk's work)

    def overrides(self) -> list[str]:
        """The preset overrides every part starts from (world and chunking)."""
        return [*self.world, f"run.chunk_iterations={self.chunk}"]


QUICK = Budget(
    name="quick",
    seeds=2,
    world=(
        "world.n_drones=2",
        "world.n_clusters=4",
        "world.users_per_cluster=6",
        "world.max_steps=3",
    ),
    main_drones=2,
    iterations=100,
    value_start=20,
    meta_iterations=20,
    meta_tasks=2,
    adapt_iterations=100,
    early_iteration=20,
    sweep_drones=(1, 2),
    oracle_seconds=10.0,
    oracle_nodes=20_000,
    sweep_oracle_seconds=5.0,
    sweep_oracle_nodes=5_000,
    chunk=50,
)
"""Tiny budgets for CI: every figure and REPORT.md in a few minutes; numbers mean nothing."""

FULL = Budget(
    name="full",
    seeds=10,
    world=(),
    main_drones=5,
    iterations=2000,
    value_start=100,
    meta_iterations=1000,
    meta_tasks=8,
    adapt_iterations=1500,
    early_iteration=100,
    sweep_drones=(1, 2, 3, 4, 5, 6),
    oracle_seconds=60.0,
    oracle_nodes=150_000,
    sweep_oracle_seconds=10.0,
    sweep_oracle_nodes=25_000,
    chunk=100,
)
"""The full reproduction: 10 seeds, the paper's world; docs/reproduce.md gives the measured
wall time and why these sizes."""

BUDGETS = {"quick": QUICK, "full": FULL}
