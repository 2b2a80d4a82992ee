"""Oracle layer: the team-optimal joint plan of one fixed realization (SPEC section 6)."""

from uavmeta.oracle.search import (
    OracleResult,
    branch_and_bound,
    greedy_plans,
    plan_served,
    relative_gap,
    root_upper_bound,
)

__all__ = [
    "OracleResult",
    "branch_and_bound",
    "greedy_plans",
    "plan_served",
    "relative_gap",
    "root_upper_bound",
]
