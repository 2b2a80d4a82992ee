"""The rules of docs/model.md section 4 in plain Python (float64), one episode at a time.

This module is the ground truth: it is written to be read, not to be fast, and the
jitted core (`uavmeta.env.core`) is tested against it. Read it from top to bottom
with docs/model.md section 4 beside it; docs/rules.md lists the choices the model leaves open.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

from uavmeta.scenario.instance import Instance

__all__ = [
    "Decider",
    "Decision",
    "DroneOutcome",
    "Outcome",
    "Visit",
    "outcome_to_dict",
    "plan_decider",
    "simulate",
    "time_tolerance",
    "uniform_feasible_decider",
]


@dataclasses.dataclass
class Visit:
    """One cluster visit: arrival time (s), hover time (s), users served (indices)."""

    cluster: int
    arrival: float
    hover: float
    served: list[int]


@dataclasses.dataclass
class Decision:
    """One decision: where and when the drone stood, what it was allowed, what it chose."""

    location: int  # C means the depot O
    departure: float
    flights: int
    mask: list[bool]  # C + 1 entries, the last one "return home"
    action: int


@dataclasses.dataclass
class DroneOutcome:
    """One drone's episode in the reference engine: its hovers, landing time at the
    depot (s), decisions, and the service rate each of its K flights earned."""

    visits: list[Visit]
    home: float  # landing time at O, s
    decisions: list[Decision]
    mu: list[float]  # K entries: service rate earned by each flight (0 for unflown ones)


@dataclasses.dataclass
class Outcome:
    """A whole episode in the reference engine: the utility G (served requests over all
    requests, 0..1), the K team rewards r_k, and every drone's `DroneOutcome`."""

    utility: float  # G
    reward: list[float]  # K team rewards r_k
    drones: list[DroneOutcome]


Decider = Callable[[int, int, float, int, frozenset, list], int]
"""``decide(drone, location, departure, flights, visited, mask) -> action``."""


def time_tolerance(mission_time: float) -> float:
    """Slack allowed when comparing a flight plan with T: 1 ms, or 1e-6 T if larger."""
    return max(1e-3, 1e-6 * mission_time)


def simulate(inst: Instance, decide: Decider) -> Outcome:
    """Run one episode of `inst`, asking `decide` for every drone's next location."""
    n_clusters, n_drones = inst.n_clusters, inst.n_drones
    depot = n_clusters
    big_t, big_k, speed = inst.mission_time, inst.max_steps, inst.speed
    pass_time = 2.0 * inst.service_radius / speed  # SLF time inside a service area
    tol = time_tolerance(big_t)
    points = [tuple(map(float, p)) for p in inst.clusters] + [tuple(map(float, inst.origin))]

    def flight(a: int, b: int) -> float:
        (xa, ya), (xb, yb) = points[a], points[b]
        return math.sqrt((xa - xb) ** 2 + (ya - yb) ** 2) / speed

    # Users that count: active and requesting within the mission (docs/model.md section 4.4).
    countable = [
        bool(inst.active[u]) and float(inst.request_time[u]) <= big_t for u in range(inst.n_users)
    ]
    n_countable = sum(countable)
    members = [
        [u for u in range(inst.n_users) if inst.user_cluster[u] == c] for c in range(n_clusters)
    ]
    served = [False] * inst.n_users

    drones = [
        DroneOutcome(visits=[], home=0.0, decisions=[], mu=[0.0] * big_k) for _ in range(n_drones)
    ]
    location = [depot] * n_drones
    flights = [0] * n_drones
    visited: list[set[int]] = [set() for _ in range(n_drones)]
    pending: dict[int, tuple[float, int]] = {}  # drone -> (arrival time, destination)

    def decision(n: int, departure: float) -> None:
        here, k = location[n], flights[n]
        # Cluster c is allowed iff it is not where the drone stands (no zero-length
        # "flights"), a flight is left before the K-th, and c then home fits in T.
        mask = [
            c != here
            and k < big_k - 1
            and departure + flight(here, c) + flight(c, depot) <= big_t + tol
            for c in range(n_clusters)
        ] + [True]
        action = int(decide(n, here, departure, k, frozenset(visited[n]), list(mask)))
        if not (0 <= action <= depot and mask[action]):
            action = depot  # a masked or unknown choice sends the drone home
        drones[n].decisions.append(Decision(here, departure, k, mask, action))
        pending[n] = (departure + flight(here, action), action)

    for n in range(n_drones):  # every drone decides at O at time 0
        decision(n, 0.0)

    while pending:
        # The earliest arrival; equal times go in increasing drone index.
        n = min(pending, key=lambda d: (pending[d][0], d))
        t, c = pending.pop(n)
        j = flights[n]  # this arrival ends flight j (0-based): step k = j + 1
        flights[n] += 1
        location[n] = c
        if c == depot:
            drones[n].home = t
            continue
        visited[n].add(c)
        waiting = [
            u for u in members[c] if countable[u] and inst.request_time[u] <= t and not served[u]
        ]
        delay = {u: inst.bits[u] / inst.rate[u, n] for u in waiting}
        needed = max(0.0, max((delay[u] for u in waiting), default=0.0) - pass_time)
        slack = max(0.0, big_t - t - flight(c, depot))
        if needed <= slack:
            hover, done = needed, waiting
        else:  # the return slack binds: hover all of it, serve whoever fits
            hover = slack
            done = [u for u in waiting if delay[u] <= slack + pass_time]
        for u in done:
            served[u] = True
        drones[n].visits.append(Visit(c, t, hover, sorted(done)))
        drones[n].mu[j] = len(done) / max(1, n_countable)
        decision(n, t + hover)

    reward = [sum(d.mu[k] for d in drones) for k in range(big_k)]
    return Outcome(utility=sum(reward), reward=reward, drones=drones)


def plan_decider(plans: Sequence[Sequence[int]]) -> Decider:
    """Open-loop plans: drone n's k-th flight goes to ``plans[n][k]``, home after the
    list ends (a masked planned cluster also sends it home, in `simulate`)."""

    def decide(n, location, departure, flights, visited, mask):
        plan = plans[n]
        return plan[flights] if flights < len(plan) else len(mask) - 1

    return decide


def uniform_feasible_decider(uniforms: Sequence[Sequence[float]]) -> Decider:
    """The random feasible heuristic with given uniforms ``uniforms[n][k]`` in [0, 1):
    the floor(u * m)-th of the m allowed clusters, home when none is allowed (the same
    rule as `uavmeta.env.policies.random_feasible_policy`)."""

    def decide(n, location, departure, flights, visited, mask):
        allowed = [c for c in range(len(mask) - 1) if mask[c]]
        if not allowed:
            return len(mask) - 1
        return allowed[min(int(uniforms[n][flights] * len(allowed)), len(allowed) - 1)]

    return decide


def outcome_to_dict(outcome: Outcome) -> dict:
    """The outcome document of docs/model.md section 7.2."""
    return {
        "G": outcome.utility,
        "r": list(outcome.reward),
        "drones": [
            {
                "visits": [
                    {
                        "cluster": v.cluster,
                        "arrival": v.arrival,
                        "hover": v.hover,
                        "served": list(v.served),
                    }
                    for v in d.visits
                ],
                "home": d.home,
            }
            for d in outcome.drones
        ],
    }
