"""Oracle layer: the team-optimal joint plan of one fixed realization (docs/model.md section 6).

`oracle_utility(inst, time_limit=...)` is the entry point experiments use to draw the
oracle line of a realization: the best joint open-loop plan found, its G, a proven upper
bound on the optimum and whether the two meet (a proof of optimality).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

from uavmeta.oracle.anytime import anytime_search
from uavmeta.oracle.search import (
    OracleResult,
    branch_and_bound,
    greedy_plans,
    plan_served,
    relative_gap,
    root_upper_bound,
)
from uavmeta.scenario.instance import Instance

__all__ = [
    "OracleResult",
    "anytime_search",
    "branch_and_bound",
    "exact_is_practical",
    "greedy_plans",
    "oracle_utility",
    "plan_served",
    "relative_gap",
    "root_upper_bound",
]


def exact_is_practical(inst: Instance) -> bool:
    """Whether branch and bound is worth trying: at most 12 decisions over all drones
    (N * (K-1) <= 12) and at most 8 clusters."""
    return inst.n_drones * max(0, inst.max_steps - 1) <= 12 and inst.n_clusters <= 8


def oracle_utility(
    inst: Instance,
    *,
    time_limit: float = 60.0,
    exact: bool | None = None,
    seed: int = 0,
    node_limit: int | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> OracleResult:
    """The oracle line of one realization: best joint plan, its G, an upper bound, the gap.

    inst: the realization (build one with `uavmeta.scenario.instance.generate_instance` or
    `instance_from_arrays`). time_limit: seconds for the whole call (the first jit
    compilation of the anytime search counts). exact: run branch and bound first (None:
    when `exact_is_practical`). seed: RNG seed of the anytime moves. node_limit: also
    stop each search after this many nodes (branch-and-bound nodes, then plans scored by
    the anytime search; None: time alone). A result whose `stopped_by` is "nodes" or
    "proof" does not depend on the machine's speed or load; give a time limit that the
    node limit reaches first to make a study reproducible. should_stop: asked every few
    tenths of a second; True ends the call with the best plan so far and ``stopped_by``
    "interrupt" (how `uavmeta oracle` answers Ctrl-C).

    With exact search, branch and bound (the compiled kernel) gets 70% of the budget and
    returns at once if it proves the optimum; otherwise the anytime search gets the rest,
    seeded with its plan. Without it, the anytime search gets the whole budget and stops
    early if its plan reaches the bound. Returns an `OracleResult` whose `utility` is the
    reference simulator's G of `plans`, and whose `upper_bound` is proven (equal to
    `utility` when `proven`).
    """
    if not time_limit > 0:
        raise ValueError(f"time_limit: must be positive, got {time_limit!r}")
    if node_limit is not None and not (isinstance(node_limit, int) and node_limit > 0):
        raise ValueError(f"node_limit: must be a positive integer or None, got {node_limit!r}")
    start = time.perf_counter()
    use_exact = exact_is_practical(inst) if exact is None else exact
    if not use_exact:
        best = anytime_search(
            inst, time_limit=time_limit, seed=seed, node_limit=node_limit, should_stop=should_stop
        )
        return _with_seconds(best, time.perf_counter() - start)
    exact_res = branch_and_bound(
        inst, time_limit=0.7 * time_limit, node_limit=node_limit, should_stop=should_stop
    )
    if exact_res.proven or exact_res.stopped_by == "interrupt":
        return _with_seconds(exact_res, time.perf_counter() - start)
    left = max(1e-3, time_limit - (time.perf_counter() - start))
    best = anytime_search(
        inst,
        time_limit=left,
        seed=seed,
        extra_plans=[exact_res.plans],
        node_limit=node_limit,
        should_stop=should_stop,
    )
    # Keep the better plan, and the tighter (both are valid) bound.
    top = exact_res if exact_res.served >= best.served else best
    upper = min(best.upper_bound, exact_res.upper_bound)
    upper = max(upper, top.utility)
    proven = upper <= top.utility
    # A plan that meets the bound is the answer however the searches ended ("proof", as
    # for one search); otherwise reproducible only if neither was cut by the clock.
    stops = {exact_res.stopped_by, best.stopped_by}
    limits = ("interrupt", "time", "nodes")
    stopped_by = "proof" if proven else next((s for s in limits if s in stops), "proof")
    return OracleResult(
        plans=top.plans,
        utility=top.utility,
        served=top.served,
        n_countable=top.n_countable,
        upper_bound=upper,
        gap=0.0 if proven else relative_gap(top.utility, upper),
        proven=proven,
        nodes=best.nodes + exact_res.nodes,
        seconds=time.perf_counter() - start,
        method="branch_and_bound+anytime",
        stopped_by=stopped_by,
    )


def _with_seconds(res: OracleResult, seconds: float) -> OracleResult:
    """`res` with the wall-clock time of the whole call."""
    return dataclasses.replace(res, seconds=seconds)
