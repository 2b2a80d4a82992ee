"""Exact branch and bound over joint open-loop plans (docs/model.md section 6).

In `fixed` mode a realization is deterministic, so the best joint open-loop plan (one
cluster list per drone) is team-optimal. This module finds it by a depth-first search
over the event-driven simulation of docs/model.md section 4 itself: the search replays the
rules of `uavmeta.env.reference.simulate` (same float64 arithmetic, same event order:
arrivals in increasing time, ties by drone index) and branches on a drone's decision
at the moment the simulator asks for it. Every leaf is therefore one feasible joint
plan, and every feasible plan is a leaf.

Pruning:

- Bound (admissible, `_World.bound`): users served so far plus every unserved
  countable user ``u`` of cluster ``c`` that some drone could still serve, relaxing the
  drones' future to "any arrival time after the earliest possible one" (detours and
  hovers can only delay a drone). With earliest arrival ``e`` of drone ``n`` at ``c``,
  ``u`` is servable iff ``max(e, t_u) <= tau_un`` and ``t_u`` is no later than the
  latest arrival of ``n`` at ``c`` within its remaining flights (drones cannot wait:
  every arrival is a sum of flights and hovers, each hover at most the cluster's
  largest delay minus the pass time, and the mask forbids re-picking the cluster a
  drone is at, so consecutive visits are distinct), where ``tau_un`` is the latest
  arrival time at which ``u`` still fits in the return slack (``D_un <= 2 d_r / V +
  max(0, T - t - dist(c, O) / V)``) and in the mask. A cluster no drone is flying to
  needs a fresh visit, and drones have only so many visits left, so only the best
  ``R`` such clusters count (``R`` = free visits left over all drones).
- Incumbent: the greedy nearest-unvisited plan (and any plan the caller passes, e.g.
  from the anytime search) before the search starts; children are tried in order of
  the users they would find pending, most first.

Times are seconds, counts are users; G = served / A (A = countable users).
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from uavmeta.env.reference import plan_decider, simulate, time_tolerance
from uavmeta.scenario.instance import Instance

__all__ = [
    "OracleResult",
    "branch_and_bound",
    "greedy_plans",
    "plan_served",
    "relative_gap",
    "root_upper_bound",
]


@dataclasses.dataclass(frozen=True)
class OracleResult:
    """The outcome of an oracle search on one realization.

    plans: one cluster list per drone (the drone flies home after its list).
    utility: G of `plans` by `uavmeta.env.reference.simulate`, in [0, 1].
    served, n_countable: users the plan serves, and A.
    upper_bound: a proven upper bound on the optimal G (equal to `utility` when proven).
    gap: (upper_bound - utility) / upper_bound, 0 when the bound is 0.
    proven: True iff `utility` is the proven optimum.
    nodes: search nodes explored (decisions branched on, or plans evaluated).
    seconds: wall-clock time of the search.
    method: "branch_and_bound" or "anytime".
    stopped_by: why the search ended: "proof" (it ran to the end, or its plan met the
    bound), "nodes" (the node limit), "time" (the time limit) or "interrupt" (its
    `should_stop` said so: Ctrl-C in `uavmeta oracle`). A search that ends by
    "proof" or "nodes" gives the same result however fast or loaded the machine (the
    same software on the same kind of CPU: another XLA version or CPU may round the
    anytime search's float32 scores differently); one that ends by "time" depends on
    the machine's speed and load.
    """

    plans: tuple[tuple[int, ...], ...]
    utility: float
    served: int
    n_countable: int
    upper_bound: float
    gap: float
    proven: bool
    nodes: int
    seconds: float
    method: str
    stopped_by: str

    def to_dict(self) -> dict:
        """The JSON object of the `uavmeta oracle --json` command."""
        return {
            "plans": [list(p) for p in self.plans],
            "G": self.utility,
            "upper_bound": self.upper_bound,
            "gap": self.gap,
            "proven": self.proven,
            "seconds": self.seconds,
            "nodes": self.nodes,
            "served": self.served,
            "n_countable": self.n_countable,
            "method": self.method,
            "stopped_by": self.stopped_by,
        }


def relative_gap(utility: float, upper_bound: float) -> float:
    """(upper_bound - utility) / upper_bound, clipped at 0; 0 when upper_bound <= 0."""
    if upper_bound <= 0.0:
        return 0.0
    return max(0.0, (upper_bound - utility) / upper_bound)


class _World:
    """Per-realization tables for the search, in the reference's float64 arithmetic.

    Countable users of each cluster are sorted by request time; bit ``i`` of a cluster's
    user mask (a Python int) is its ``i``-th user in that order.
    """

    def __init__(self, inst: Instance):
        self.inst = inst
        n_c, n_d = inst.n_clusters, inst.n_drones
        self.n_clusters, self.n_drones = n_c, n_d
        self.depot = n_c
        self.T = float(inst.mission_time)
        self.K = int(inst.max_steps)
        speed = float(inst.speed)
        self.pass_time = 2.0 * inst.service_radius / speed
        self.tol = time_tolerance(self.T)
        pts = [tuple(map(float, p)) for p in inst.clusters] + [tuple(map(float, inst.origin))]
        self.flight = [
            [math.sqrt((xa - xb) ** 2 + (ya - yb) ** 2) / speed for (xb, yb) in pts]
            for (xa, ya) in pts
        ]
        self.home = [self.flight[c][n_c] for c in range(n_c)]
        countable = [
            bool(inst.active[u]) and float(inst.request_time[u]) <= self.T
            for u in range(inst.n_users)
        ]
        self.n_countable = sum(countable)
        self.users: list[list[int]] = []  # [C][m] instance user index, by request time
        self.req: list[list[float]] = []  # [C][m] t_u, ascending
        self.delay: list[list[list[float]]] = []  # [C][N][m] D_un, s
        # Bound tables: per (c, n), users sorted by tau descending (as -tau ascending),
        # with the cumulative masks of the first i of them.
        self.neg_tau: list[list[list[float]]] = []
        self.tau_masks: list[list[list[int]]] = []
        for c in range(n_c):
            us = [u for u in range(inst.n_users) if countable[u] and inst.user_cluster[u] == c]
            us.sort(key=lambda u: (float(inst.request_time[u]), u))
            self.users.append(us)
            self.req.append([float(inst.request_time[u]) for u in us])
            per_drone, neg_rows, mask_rows = [], [], []
            for n in range(n_d):
                dl = [inst.bits[u] / inst.rate[u, n] for u in us]
                per_drone.append([float(x) for x in dl])
                latest = self.T + self.tol - self.home[c]  # arrivals the mask allows
                taus = []
                for i, d in enumerate(dl):
                    tau = (
                        latest
                        if d <= self.pass_time
                        else min(latest, self.T - self.home[c] - (d - self.pass_time))
                    )
                    if self.req[c][i] <= tau:
                        taus.append((tau, i))
                taus.sort(key=lambda x: -x[0])
                neg, masks, acc = [], [0], 0
                for tau, i in taus:
                    neg.append(-tau)
                    acc |= 1 << i
                    masks.append(acc)
                neg_rows.append(neg)
                mask_rows.append(masks)
            self.delay.append(per_drone)
            self.neg_tau.append(neg_rows)
            self.tau_masks.append(mask_rows)
        # Latest end of a visit to c that is the j-th last visit of its drone: the drone
        # must still fly on through j - 1 other clusters (consecutive ones distinct) and
        # home by T (+ tolerance). by_rank[j][c] masks the users requesting by then.
        path = [list(self.home)]
        for _ in range(2, self.K):
            prev = path[-1]
            path.append(
                [
                    min(
                        (self.flight[c][o] + prev[o] for o in range(n_c) if o != c),
                        default=math.inf,
                    )
                    for c in range(n_c)
                ]
            )
        self.by_rank: list[list[int]] = [[0] * n_c]
        for j in range(1, self.K):
            self.by_rank.append(
                [self.requested_by(c, self.T + self.tol - path[j - 1][c]) for c in range(n_c)]
            )
        if len(self.by_rank) < 2:  # K = 1: no visits at all; `bound` reads by_rank[1]
            self.by_rank.append([0] * n_c)
        # Drones cannot wait: an arrival is the sum of the flights and hovers before it,
        # and a hover at c by drone n lasts at most max_hover[n][c] (the largest delay of
        # c minus the pass time). latest_offset[n][r][d][c]: the most seconds after
        # landing at d (hover at d included) at which drone n can land at c, by this
        # landing (offset 0, when c = d) or within r more flights, each to a cluster other
        # than the one it leaves (the mask); a user requesting later than that cannot be
        # served by n there.
        self.latest_offset: list[list[list[list[float]]]] = []
        # In NumPy, in the order of the float64 sums written out above: a Python loop over
        # (from, via, to) took minutes on a 50-drone, 100-cluster world.
        flight = np.asarray(self.flight, np.float64)  # [C+1, C+1], O last
        to_c = flight[:, :n_c]  # [C+1, C]: flight[d][c]
        other = ~np.eye(n_c, dtype=bool)  # via o != c: a flight leaves its cluster
        for n in range(n_d):
            hover = np.array(
                [max([0.0] + [x - self.pass_time for x in self.delay[c][n]]) for c in range(n_c)]
                + [0.0]  # no hover at O
            )
            reach_r = hover[:, None] + to_c  # [d, c]: hover at d, then the flight to c
            reach_r[np.arange(n_c), np.arange(n_c)] = 0.0  # c = d: this landing
            tables = [np.full((n_c + 1, n_c), -np.inf), reach_r]
            step = reach_r.copy()  # exactly r flights
            step[np.arange(n_c), np.arange(n_c)] = -np.inf
            for _ in range(2, self.K):
                # step[d][o] + hover[o] + flight[o][c], summed left to right, max over o != c.
                # An o not reachable (-inf) stays so where its hover is endless (a user of
                # rate 0: inf), not -inf + inf = NaN, which would poison the max.
                with np.errstate(invalid="ignore"):  # the NaN made here is masked out
                    at_o = np.where(np.isneginf(step), -np.inf, step + hover[None, :n_c])
                via = at_o[:, :, None] + to_c[None, :n_c, :]
                step = np.where(other[None], via, -np.inf).max(axis=1)
                tables.append(np.maximum(tables[-1], step))
            self.latest_offset.append([t.tolist() for t in tables])
        self._service_cache: dict[tuple[int, int, int], float] = {}

    # -- the rules of docs/model.md section 4.4 on bit masks ------------------------

    def requested_by(self, c: int, t: float) -> int:
        """Mask of the countable users of cluster c with t_u <= t."""
        return (1 << bisect.bisect_right(self.req[c], t)) - 1

    def serve(self, c: int, n: int, t: float, pending: int) -> tuple[float, int]:
        """Drone n arrives at cluster c at time t with `pending` users waiting:
        returns (hover seconds, mask of the users served), as `reference.simulate`."""
        slack = max(0.0, self.T - t - self.home[c])
        if not pending:
            return 0.0, 0
        key = (c, n, pending)
        needed = self._service_cache.get(key)
        if needed is None:
            dl = self.delay[c][n]
            m, i, worst = pending, 0, -math.inf
            while m:
                if m & 1 and dl[i] > worst:
                    worst = dl[i]
                m >>= 1
                i += 1
            needed = max(0.0, worst - self.pass_time)
            self._service_cache[key] = needed
        if needed <= slack:
            return needed, pending
        dl, done, m, i = self.delay[c][n], 0, pending, 0
        limit = slack + self.pass_time
        while m:
            if m & 1 and dl[i] <= limit:
                done |= 1 << i
            m >>= 1
            i += 1
        return slack, done

    def allowed(self, here: int, departure: float, flights: int) -> list[int]:
        """Clusters the mask allows (docs/rules.md): not `here`, a flight left before the
        K-th, and the flight there and home within T; home is always allowed besides."""
        if flights >= self.K - 1:
            return []
        row, limit = self.flight[here], self.T + self.tol
        return [
            c
            for c in range(self.n_clusters)
            if c != here and departure + row[c] + self.home[c] <= limit
        ]

    def root_bound(self) -> int:
        """The bound (users) before any decision: every drone at O at time 0."""
        n_d = self.n_drones
        idle = [self.depot] * n_d
        return self.bound(
            [0] * self.n_clusters, idle, [math.inf] * n_d, [0] * n_d, fresh=range(n_d)
        )

    def reach_mask(self, c: int, n: int, earliest: float) -> int:
        """Users of c that drone n could serve arriving at c no earlier than `earliest`."""
        k = bisect.bisect_right(self.neg_tau[c][n], -earliest)
        return self.tau_masks[c][n][k]

    def bound(
        self,
        served: list[int],
        target: list[int],
        arrival: list[float],
        flights: list[int],
        fresh: Sequence[int] = (),
    ) -> int:
        """Upper bound on the users still to be served (admissible, see module doc).

        served [C] masks; per drone: target location of its pending flight (C = home),
        its arrival time and the flights it will have made on arrival. `fresh` lists the
        drones still at O at time 0 before their first decision (their `target` etc. are
        ignored).
        """
        n_c, depot, kmax = self.n_clusters, self.depot, self.K - 1
        reach = [0] * n_c
        visits_left = [0] * (kmax + 2)  # visits_left[j]: drones with exactly j visits to come
        committed = [False] * n_c  # some drone is flying there now
        free_visits = 0  # visits not yet chosen, over all drones
        for n in fresh:
            if kmax >= 1:
                visits_left[kmax] += 1
                free_visits += kmax
                row, late = self.flight[depot], self.latest_offset[n][kmax][depot]
                for c in range(n_c):
                    reach[c] |= self.reach_mask(c, n, row[c]) & self.requested_by(c, late[c])
        for n in range(self.n_drones):
            d = target[n]
            if d == depot or n in fresh:
                continue
            t_a = arrival[n]
            committed[d] = True
            if flights[n] >= kmax:  # this arrival is its last visit
                reach[d] |= self.reach_mask(d, n, t_a) & self.requested_by(d, t_a)
                visits_left[1] += 1
                continue
            visits_left[1 + kmax - flights[n]] += 1
            free_visits += kmax - flights[n]
            row, late = self.flight[d], self.latest_offset[n][kmax - flights[n]][d]
            for c in range(n_c):
                reach[c] |= self.reach_mask(c, n, t_a + row[c]) & self.requested_by(
                    c, t_a + late[c]
                )
        # Every user a cluster still gets is served by the cluster's last visit at the
        # latest, and a visit that is the j-th last of its drone among the clusters it
        # visits for the last time ends by late[c][j] (`by_rank[j][c]` masks the users
        # requesting by then). With v_c(j) the open users of c requesting by then and
        # S_j = drones' visits of rank <= j, sum_c v_c(rank_c) <= sum_j top_{S_j} of
        # v_c(j) - v_c(j + 1).
        open_users = [reach[c] & ~served[c] for c in range(n_c)]
        total, slots = 0, 0
        values = [(open_users[c] & self.by_rank[1][c]).bit_count() for c in range(n_c)]
        for j in range(1, kmax + 1):
            slots += sum(visits_left[j:])
            if j < kmax:
                rank = self.by_rank[j + 1]
                after = [(open_users[c] & rank[c]).bit_count() for c in range(n_c)]
            else:
                after = [0] * n_c
            if slots >= n_c:
                total += sum(values) - sum(after)
            elif slots > 0:
                deltas = sorted((v - w for v, w in zip(values, after, strict=True)), reverse=True)
                total += sum(deltas[:slots])
            values = after
        # A cluster nobody is flying to needs one of the free visits.
        fixed, extra = 0, []
        for c in range(n_c):
            v = open_users[c].bit_count()
            if committed[c]:
                fixed += v
            elif v:
                extra.append(v)
        if len(extra) > free_visits:
            extra.sort(reverse=True)
            extra = extra[:free_visits]
        return min(total, fixed + sum(extra))


def root_upper_bound(inst: Instance) -> float:
    """An upper bound on the optimal G of `inst` (the search's bound at time 0), in [0, 1].

    Cheap: no search, just the bound of the module docstring with every drone at O.
    """
    w = _World(inst)
    return w.root_bound() / max(1, w.n_countable)


def plan_served(inst: Instance, plans: Sequence[Sequence[int]]) -> tuple[float, int]:
    """(G, users served) of joint `plans` by the reference simulator."""
    out = simulate(inst, plan_decider([list(p) for p in plans]))
    served = sum(len(v.served) for d in out.drones for v in d.visits)
    return out.utility, served


def greedy_plans(inst: Instance, world: _World | None = None) -> tuple[tuple[int, ...], ...]:
    """The plans the greedy heuristic flies (nearest allowed unvisited cluster, ties to the
    smaller index, home when none), as cluster lists per drone. world: `inst`'s tables,
    when the caller has them (seconds to build in a big world)."""
    n_c = inst.n_clusters
    w = world if world is not None else _World(inst)
    taken: list[list[int]] = [[] for _ in range(inst.n_drones)]

    def decide(n, location, departure, flights, visited, mask):
        options = [c for c in range(n_c) if mask[c] and c not in visited]
        if not options:
            return n_c
        best = min(options, key=lambda c: (w.flight[location][c], c))
        taken[n].append(best)
        return best

    simulate(inst, decide)
    return tuple(tuple(p) for p in taken)


class _Search:
    """Depth-first branch and bound; state is mutated in place and undone on return."""

    def __init__(
        self,
        world: _World,
        deadline: float,
        node_limit: int | None,
        should_stop: Callable[[], bool] | None = None,
    ):
        w = world
        self.w = w
        self.deadline = deadline
        self.node_limit = node_limit
        self.should_stop = should_stop
        self.interrupted = False
        n_d = w.n_drones
        self.served = [0] * w.n_clusters
        self.n_served = 0
        self.target = [w.depot] * n_d
        self.arrival = [math.inf] * n_d
        self.flights = [0] * n_d  # flights made once the pending one lands
        self.location = [w.depot] * n_d
        self.undecided = list(range(n_d))  # drones still to make their time-0 decision
        self.plan: list[list[int]] = [[] for _ in range(n_d)]
        self.best = -1
        self.best_plans: tuple[tuple[int, ...], ...] = tuple(() for _ in range(n_d))
        self.nodes = 0
        self.aborted = False

    def run(self) -> None:
        self._advance()

    def _out_of_budget(self) -> bool:
        if self.node_limit is not None and self.nodes >= self.node_limit:
            return True
        if (self.nodes & 1023) != 0:
            return False
        if self.should_stop is not None and self.should_stop():
            self.interrupted = True
            return True
        return time.perf_counter() > self.deadline

    def _advance(self) -> None:
        """Process events until some drone must decide, then branch on its decision."""
        w = self.w
        if self.undecided:
            n = self.undecided.pop(0)
            self._decide(n, w.depot, 0.0, 0)
            self.undecided.insert(0, n)
            return
        # The earliest pending arrival, ties by drone index.
        n, t = -1, math.inf
        for i, a in enumerate(self.arrival):
            if a < t:
                n, t = i, a
        if n < 0:  # every drone is home: a leaf
            if self.n_served > self.best:
                self.best = self.n_served
                self.best_plans = tuple(tuple(p) for p in self.plan)
            return
        c = self.target[n]
        if c == w.depot:  # landing at O
            self.arrival[n] = math.inf
            self._advance()
            self.arrival[n] = t
            return
        pending = w.requested_by(c, t) & ~self.served[c]
        hover, done = w.serve(c, n, t, pending)
        old_served, old_loc = self.served[c], self.location[n]
        self.served[c] = old_served | done
        gain = done.bit_count()
        self.n_served += gain
        self.location[n] = c
        self._decide(n, c, t + hover, self.flights[n])
        self.location[n] = old_loc
        self.n_served -= gain
        self.served[c] = old_served
        self.target[n], self.arrival[n] = c, t

    def _decide(self, n: int, here: int, departure: float, flights: int) -> None:
        """Branch on drone n's next action at `here`, time `departure`, after `flights`."""
        w = self.w
        options = w.allowed(here, departure, flights)
        row = w.flight[here]
        children = []
        for c in options:
            pend = w.requested_by(c, departure + row[c]) & ~self.served[c]
            children.append((-pend.bit_count(), row[c], c))
        children.sort()
        saved = (self.target[n], self.arrival[n], self.flights[n])
        for _, _, c in children:
            self._child(n, c, departure + row[c], flights + 1)
            if self.aborted:
                break
        if not self.aborted:
            self._child(n, w.depot, departure + row[w.depot], flights + 1)
        self.target[n], self.arrival[n], self.flights[n] = saved

    def _child(self, n: int, action: int, arrival: float, flights: int) -> None:
        w = self.w
        self.nodes += 1
        self.target[n], self.arrival[n], self.flights[n] = action, arrival, flights
        # Drones yet to make their time-0 choice are still at O with every option open.
        ub = self.n_served + w.bound(
            self.served, self.target, self.arrival, self.flights, self.undecided
        )
        if ub <= self.best:
            return
        if self._out_of_budget():
            self.aborted = True
            return
        if action != w.depot:
            self.plan[n].append(action)
        self._advance()
        if action != w.depot:
            self.plan[n].pop()


def branch_and_bound(
    inst: Instance,
    *,
    time_limit: float | None = 60.0,
    node_limit: int | None = None,
    incumbents: Sequence[Sequence[Sequence[int]]] = (),
    compiled: bool = True,
    should_stop: Callable[[], bool] | None = None,
) -> OracleResult:
    """The team-optimal joint open-loop plan of `inst` by exact branch and bound.

    time_limit: seconds (None: no limit); node_limit: cap on nodes (None: none).
    incumbents: joint plans (one cluster list per drone) to start from; the greedy
    plan is always added. If the search finishes it proves optimality (`proven`);
    if a limit stops it, the result carries the best plan found and an upper bound
    (compiled: the largest bound of the subtrees left open, if above the incumbent;
    pure Python: the root bound).
    compiled: run the numba kernel (`uavmeta.oracle.kernel`, the same search about 30x
    faster); False, or a cluster with more than `kernel.MAX_USERS` countable users, runs
    the pure-Python `_Search`. should_stop: asked every few tenths of a second; True
    ends the search as a limit would, with the best plan so far (``stopped_by`` is
    "interrupt").
    """
    start = time.perf_counter()
    w = _World(inst)
    deadline = math.inf if time_limit is None else start + time_limit
    search = _Search(w, deadline, node_limit, should_stop)
    # Incumbents, scored by the reference simulator (the ground truth).
    candidates = [greedy_plans(inst, w), *(tuple(tuple(p) for p in x) for x in incumbents)]
    for plans in candidates:
        _, served = plan_served(inst, plans)
        if served > search.best:
            search.best, search.best_plans = served, tuple(tuple(p) for p in plans)
    tables = _kernel_tables(w) if compiled else None
    if tables is None:  # a cluster with more users than an int64 mask holds
        search.run()
        best_plans, nodes, aborted = search.best_plans, search.nodes, search.aborted
        open_bound, interrupted = w.root_bound(), search.interrupted
    else:
        best_plans, nodes, aborted, open_bound, interrupted = _run_kernel(
            w, tables, search.best, search.best_plans, deadline, node_limit, should_stop
        )
    plans = best_plans
    utility, served = plan_served(inst, plans)
    a = max(1, w.n_countable)
    if aborted:
        # Python search: the unexplored siblings of the DFS stack are only bounded by
        # their ancestors' bounds, the root's among them. Kernel: the largest bound of
        # the children left open on its stack (never above the root bound's).
        ub_count = max(served, min(open_bound, w.root_bound()))
        upper = ub_count / a
        proven = ub_count <= served
    else:
        upper, proven = utility, True
    if not aborted:
        stopped_by = "proof"
    elif interrupted:
        stopped_by = "interrupt"
    else:
        stopped_by = "nodes" if node_limit is not None and nodes >= node_limit else "time"
    return OracleResult(
        plans=plans,
        utility=utility,
        served=served,
        n_countable=w.n_countable,
        upper_bound=upper,
        gap=0.0 if proven else relative_gap(utility, upper),
        proven=proven,
        nodes=nodes,
        seconds=time.perf_counter() - start,
        method="branch_and_bound",
        stopped_by=stopped_by,
    )


def _kernel_tables(w: _World) -> dict | None:
    """The world tables of `w` as the arrays `kernel.dfs` reads (None: a cluster has more
    countable users than `kernel.MAX_USERS`, so the pure-Python search must run)."""
    from uavmeta.oracle import kernel

    n_c, n_d = w.n_clusters, w.n_drones
    m = max([len(u) for u in w.users] + [1])
    if m > kernel.MAX_USERS:
        return None
    req = np.full((n_c, m), np.inf)
    delay = np.zeros((n_c, n_d, m))
    neg_tau = np.full((n_c, n_d, m), np.inf)
    tau_len = np.zeros((n_c, n_d), np.int64)
    tau_masks = np.zeros((n_c, n_d, m + 1), np.int64)
    for c in range(n_c):
        req[c, : len(w.req[c])] = w.req[c]
        for n in range(n_d):
            delay[c, n, : len(w.delay[c][n])] = w.delay[c][n]
            neg = w.neg_tau[c][n]
            neg_tau[c, n, : len(neg)] = neg
            tau_len[c, n] = len(neg)
            tau_masks[c, n, : len(neg) + 1] = w.tau_masks[c][n]
    return {
        "n_c": n_c,
        "n_d": n_d,
        "big_k": w.K,
        "big_t": w.T,
        "tol": w.tol,
        "pass_time": w.pass_time,
        "flight": np.array(w.flight, np.float64),
        "home": np.array(w.home + [0.0], np.float64),
        "req": req,
        "count": np.array([len(u) for u in w.users], np.int64),
        "delay": delay,
        "neg_tau": neg_tau,
        "tau_len": tau_len,
        "tau_masks": tau_masks,
        "by_rank": np.array(w.by_rank, np.int64).reshape(len(w.by_rank), n_c),
        "latest_offset": np.array(w.latest_offset, np.float64).reshape(n_d, -1, n_c + 1, n_c),
        "pop16": kernel._POP16,
    }


def _run_kernel(
    w: _World,
    tables: dict,
    best: int,
    best_plans: tuple[tuple[int, ...], ...],
    deadline: float,
    node_limit: int | None,
    should_stop: Callable[[], bool] | None = None,
) -> tuple[tuple[tuple[int, ...], ...], int, bool, int, bool]:
    """Run the compiled search from incumbent `best` users (`best_plans`) until it ends,
    `deadline` (perf_counter s), `node_limit` nodes or `should_stop()`: (best plans,
    nodes, aborted, upper bound in users on the optimum: the best of the open children's
    bounds if aborted, interrupted: whether `should_stop` ended it)."""
    from uavmeta.oracle import kernel

    n_c, n_d, big_k = w.n_clusters, w.n_drones, w.K
    levels = n_d * big_k + 2  # each drone decides at most K times
    served = np.zeros((levels, n_c), np.int64)
    target = np.full((levels, n_d), n_c, np.int64)
    arrival = np.full((levels, n_d), np.inf)
    flights = np.zeros((levels, n_d), np.int64)
    nserved = np.zeros(levels, np.int64)
    fresh = np.zeros(levels, np.int64)
    fresh[0] = n_d
    dec = np.zeros((levels, 3), np.int64)
    dec_t = np.zeros(levels)
    children = np.zeros((levels, n_c + 1), np.int64)
    child_ub = np.zeros((levels, n_c + 1), np.int64)
    n_children = np.full(levels, -1, np.int64)
    next_child = np.zeros(levels, np.int64)
    plan = np.full((n_d, big_k), -1, np.int64)
    stats = np.array([0, 0, best, 0], np.int64)
    best_plan = np.full((n_d, big_k), -1, np.int64)
    width = max(n_c, big_k + 2)
    scratch_i = np.zeros((5, width), np.int64)
    scratch_b = np.zeros(n_c, np.bool_)
    limit = -1 if node_limit is None else int(node_limit)
    chunk, status, interrupted, started = 1 << 14, kernel.PAUSED, False, False
    t = tables
    while True:
        if should_stop is not None and should_stop():
            interrupted = True
            break
        tick, started = time.perf_counter(), True
        status = kernel.dfs(
            t["n_c"], t["n_d"], t["big_k"], t["big_t"], t["tol"], t["pass_time"],
            t["flight"], t["home"], t["req"], t["count"], t["delay"], t["neg_tau"],
            t["tau_len"], t["tau_masks"], t["by_rank"], t["latest_offset"], t["pop16"],
            served, target, arrival, flights, nserved, fresh, dec, dec_t, children,
            child_ub, n_children, next_child, plan, stats, best_plan, chunk, limit,
            scratch_i, scratch_b,
        )  # fmt: skip
        now = time.perf_counter()
        if status == kernel.DONE:
            break
        if (limit >= 0 and stats[1] >= limit) or now > deadline:
            break
        if now - tick < 0.1:  # aim at chunks of ~0.2 s between clock checks
            chunk = min(chunk * 2, 1 << 26)
    if stats[2] > best:
        best_plans = tuple(tuple(int(c) for c in row if c >= 0) for row in best_plan)
    # Every unexplored node lies under a child still open on the stack (children past
    # next_child at each level; earlier ones are done or on the current path), and
    # each open child's bound was computed when it was generated.
    open_bound = int(stats[2])
    if status != kernel.DONE:
        for lv in range(int(stats[0]) + 1):
            for j in range(int(next_child[lv]), int(n_children[lv])):
                open_bound = max(open_bound, int(child_ub[lv, j]))
    if not started:  # stopped before the first chunk: the root's bound is all there is
        open_bound = max(open_bound, w.root_bound())
    return best_plans, int(stats[1]), status != kernel.DONE, open_bound, interrupted
