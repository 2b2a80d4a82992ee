"""Compiled (numba) kernel of the exact branch and bound of `uavmeta.oracle.search`.

The same search as `search._Search` (same event order, same float64 arithmetic, same
admissible bound, same children), written as an iterative depth-first search over
fixed-size arrays so that numba compiles it to machine code (``cache=True``: the first
call in a fresh environment compiles for a few seconds, later processes load it).

State of level ``L`` of the DFS stack (one level per decision on the current path):
``served[L, C]`` int64 user masks, ``target[L, N]`` (C = home), ``arrival[L, N]`` s
(inf: none pending), ``flights[L, N]`` (flights made once the pending one lands),
``nserved[L]`` users, ``fresh[L]`` drones still to make their time-0 decision (the last
``fresh`` indices). Each level is a copy of its parent with one decision applied and the
events up to the next decision processed, so backtracking is just ``L -= 1``.

The search is resumable: `dfs` returns after at most `chunk` nodes with the whole stack
in its arrays, so the Python driver can check the clock between chunks.

User masks are int64, so a cluster may hold at most `MAX_USERS` countable users; the
driver falls back to the pure-Python search beyond that.
"""

from __future__ import annotations

import math

import numba
import numpy as np

MAX_USERS = 62

_POP16 = np.array([bin(i).count("1") for i in range(1 << 16)], dtype=np.int64)

# Status codes of `dfs`.
DONE, PAUSED = 0, 1


@numba.njit(cache=True, inline="always")
def _popcount(x, pop16):
    """Set bits of a non-negative int64 mask (< 2**62)."""
    return (
        pop16[x & 0xFFFF]
        + pop16[(x >> 16) & 0xFFFF]
        + pop16[(x >> 32) & 0xFFFF]
        + pop16[(x >> 48) & 0xFFFF]
    )


@numba.njit(cache=True, inline="always")
def _requested_by(req, count, c, t):
    """Mask of the countable users of cluster c with t_u <= t (req[c] ascending)."""
    lo, hi = 0, count[c]
    while lo < hi:
        mid = (lo + hi) // 2
        if req[c, mid] <= t:
            lo = mid + 1
        else:
            hi = mid
    return (np.int64(1) << lo) - 1


@numba.njit(cache=True, inline="always")
def _reach_mask(neg_tau, tau_len, tau_masks, c, n, earliest):
    """Users of c that drone n could serve arriving no earlier than `earliest`:
    bisect_right(neg_tau[c, n], -earliest) indexes the cumulative masks."""
    x = -earliest
    lo, hi = 0, tau_len[c, n]
    while lo < hi:
        mid = (lo + hi) // 2
        if neg_tau[c, n, mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    return tau_masks[c, n, lo]


@numba.njit(cache=True)
def bound(
    served,
    target,
    arrival,
    flights,
    fresh,
    n_c,
    n_d,
    kmax,
    flight,
    req,
    count,
    neg_tau,
    tau_len,
    tau_masks,
    by_rank,
    latest_offset,
    pop16,
    reach,
    visits_left,
    committed,
    values,
    after,
    deltas,
):
    """Upper bound on the users still to be served: `search._World.bound` on arrays.

    served [C] int64 masks; target [N] (C = home), arrival [N] s, flights [N]; fresh:
    drones still at O before their time-0 decision (the last `fresh` indices). The last
    six arguments are scratch arrays: reach [C] int64, visits_left [K+1] int64,
    committed [C] bool, values/after/deltas [C] int64.
    """
    depot = n_c
    for c in range(n_c):
        reach[c] = 0
        committed[c] = False
    for j in range(kmax + 2):
        visits_left[j] = 0
    free_visits = 0
    first_fresh = n_d - fresh
    for n in range(first_fresh, n_d):
        if kmax >= 1:
            visits_left[kmax] += 1
            free_visits += kmax
            for c in range(n_c):
                reach[c] |= _reach_mask(
                    neg_tau, tau_len, tau_masks, c, n, flight[depot, c]
                ) & _requested_by(req, count, c, latest_offset[n, kmax, depot, c])
    for n in range(first_fresh):
        d = target[n]
        if d == depot:
            continue
        t_a = arrival[n]
        committed[d] = True
        if flights[n] >= kmax:
            reach[d] |= _reach_mask(neg_tau, tau_len, tau_masks, d, n, t_a) & _requested_by(
                req, count, d, t_a
            )
            visits_left[1] += 1
            continue
        r = kmax - flights[n]
        visits_left[1 + r] += 1
        free_visits += r
        for c in range(n_c):
            reach[c] |= _reach_mask(
                neg_tau, tau_len, tau_masks, c, n, t_a + flight[d, c]
            ) & _requested_by(req, count, c, t_a + latest_offset[n, r, d, c])
    for c in range(n_c):
        reach[c] &= ~served[c]  # the open users
    total, slots = 0, 0
    for c in range(n_c):
        values[c] = _popcount(reach[c] & by_rank[1, c], pop16)
    for j in range(1, kmax + 1):
        for i in range(j, kmax + 2):
            slots += visits_left[i]
        for c in range(n_c):
            after[c] = _popcount(reach[c] & by_rank[j + 1, c], pop16) if j < kmax else 0
        if slots >= n_c:
            for c in range(n_c):
                total += values[c] - after[c]
        elif slots > 0:
            for c in range(n_c):  # insertion sort, descending
                v = values[c] - after[c]
                i = c
                while i > 0 and deltas[i - 1] < v:
                    deltas[i] = deltas[i - 1]
                    i -= 1
                deltas[i] = v
            for i in range(slots):
                total += deltas[i]
        for c in range(n_c):
            values[c] = after[c]
    # A cluster nobody is flying to needs one of the free visits.
    fixed, n_extra = 0, 0
    for c in range(n_c):
        v = _popcount(reach[c], pop16)
        if committed[c]:
            fixed += v
        elif v > 0:
            i = n_extra
            while i > 0 and deltas[i - 1] < v:
                deltas[i] = deltas[i - 1]
                i -= 1
            deltas[i] = v
            n_extra += 1
    for i in range(min(n_extra, free_visits)):
        fixed += deltas[i]
    return min(total, fixed)


@numba.njit(cache=True)
def _advance(
    lv,
    served,
    target,
    arrival,
    flights,
    nserved,
    fresh,
    n_c,
    n_d,
    big_t,
    pass_time,
    home,
    req,
    count,
    delay,
    pop16,
    dec,
    dec_t,
):
    """Process the events of level `lv` in place until a drone must decide.

    Returns True at a decision (dec[lv] = (drone, location, flights) and dec_t[lv] its
    departure time, s), False at a leaf (every drone home).
    """
    depot = n_c
    while True:
        if fresh[lv] > 0:
            dec[lv, 0] = n_d - fresh[lv]
            dec[lv, 1] = depot
            dec[lv, 2] = 0
            dec_t[lv] = 0.0
            return True
        n, t = -1, math.inf
        for i in range(n_d):  # the earliest pending arrival, ties by drone index
            if arrival[lv, i] < t:
                n, t = i, arrival[lv, i]
        if n < 0:
            return False
        c = target[lv, n]
        if c == depot:  # landing at O
            arrival[lv, n] = math.inf
            continue
        pending = _requested_by(req, count, c, t) & ~served[lv, c]
        slack = max(0.0, big_t - t - home[c])
        hover, done = 0.0, np.int64(0)
        if pending != 0:
            worst = -math.inf
            for i in range(count[c]):
                if (pending >> i) & 1 and delay[c, n, i] > worst:
                    worst = delay[c, n, i]
            needed = max(0.0, worst - pass_time)
            if needed <= slack:
                hover, done = needed, pending
            else:
                hover = slack
                limit = slack + pass_time
                for i in range(count[c]):
                    if (pending >> i) & 1 and delay[c, n, i] <= limit:
                        done |= np.int64(1) << i
        served[lv, c] |= done
        nserved[lv] += _popcount(done, pop16)
        dec[lv, 0] = n
        dec[lv, 1] = c
        dec[lv, 2] = flights[lv, n]
        dec_t[lv] = t + hover
        return True


@numba.njit(cache=True)
def dfs(
    # world tables
    n_c,
    n_d,
    big_k,
    big_t,
    tol,
    pass_time,
    flight,
    home,
    req,
    count,
    delay,
    neg_tau,
    tau_len,
    tau_masks,
    by_rank,
    latest_offset,
    pop16,
    # DFS stack (levels), resumable
    served,
    target,
    arrival,
    flights,
    nserved,
    fresh,
    dec,
    dec_t,
    children,
    child_ub,
    n_children,
    next_child,
    plan,
    # search status: stats[0] = level, stats[1] = nodes, stats[2] = best, stats[3] = started
    stats,
    best_plan,
    chunk,
    node_limit,
    scratch_i,
    scratch_b,
):
    """Run the depth-first branch and bound for at most `chunk` more nodes.

    Children of a decision are scored by their bound when generated and tried best
    bound first (ties: home last, then the order of `search._Search`); a child is
    pruned when its bound is no more than the best plan found (`stats[2]` users), which
    is re-checked when the child's turn comes. The best plan is written into
    best_plan [N, K] (-1 padded). Returns DONE when the tree is exhausted, PAUSED when
    `chunk` or `node_limit` (negative: none) stopped it.
    """
    depot = n_c
    kmax = big_k - 1
    limit_t = big_t + tol
    reach = scratch_i[0]
    visits_left = scratch_i[1]
    values = scratch_i[2]
    after = scratch_i[3]
    deltas = scratch_i[4]
    committed = scratch_b
    start_nodes = stats[1]
    if stats[3] == 0:  # fresh start: level 0 is the initial state
        stats[3] = 1
        lv = 0
        if not _advance(
            0,
            served,
            target,
            arrival,
            flights,
            nserved,
            fresh,
            n_c,
            n_d,
            big_t,
            pass_time,
            home,
            req,
            count,
            delay,
            pop16,
            dec,
            dec_t,
        ):
            stats[0] = -1
            return DONE
        n_children[0] = -1  # children not generated yet
        stats[0] = 0
    lv = stats[0]
    while lv >= 0:
        if n_children[lv] < 0:
            # Generate and score the children of the decision at level lv.
            n = dec[lv, 0]
            here = dec[lv, 1]
            f = dec[lv, 2]
            dep = dec_t[lv]
            nxt = lv + 1
            m = 0
            for k in range(n_c + 1):
                a = k
                if a < n_c:  # the mask: not here, a flight left, there and home by T
                    if a == here or f >= kmax:
                        continue
                    if not (dep + flight[here, a] + home[a] <= limit_t):
                        continue
                for c in range(n_c):
                    served[nxt, c] = served[lv, c]
                for i in range(n_d):
                    target[nxt, i] = target[lv, i]
                    arrival[nxt, i] = arrival[lv, i]
                    flights[nxt, i] = flights[lv, i]
                target[nxt, n] = a
                arrival[nxt, n] = dep + flight[here, a]
                flights[nxt, n] = f + 1
                fr = fresh[lv] - 1 if fresh[lv] > 0 else 0
                ub = nserved[lv] + bound(
                    served[nxt],
                    target[nxt],
                    arrival[nxt],
                    flights[nxt],
                    fr,
                    n_c,
                    n_d,
                    kmax,
                    flight,
                    req,
                    count,
                    neg_tau,
                    tau_len,
                    tau_masks,
                    by_rank,
                    latest_offset,
                    pop16,
                    reach,
                    visits_left,
                    committed,
                    values,
                    after,
                    deltas,
                )
                stats[1] += 1
                if ub <= stats[2]:
                    continue
                # insert by bound, descending (stable: earlier generated first)
                i = m
                while i > 0 and child_ub[lv, i - 1] < ub:
                    children[lv, i] = children[lv, i - 1]
                    child_ub[lv, i] = child_ub[lv, i - 1]
                    i -= 1
                children[lv, i] = a
                child_ub[lv, i] = ub
                m += 1
            n_children[lv] = m
            next_child[lv] = 0
        if next_child[lv] >= n_children[lv]:
            lv -= 1
            continue
        if stats[1] - start_nodes >= chunk or (node_limit >= 0 and stats[1] >= node_limit):
            stats[0] = lv
            return PAUSED
        j = next_child[lv]
        next_child[lv] = j + 1
        if child_ub[lv, j] <= stats[2]:
            continue  # the best plan improved since the child was scored
        a = children[lv, j]
        n = dec[lv, 0]
        here = dec[lv, 1]
        f = dec[lv, 2]
        dep = dec_t[lv]
        nxt = lv + 1
        for c in range(n_c):
            served[nxt, c] = served[lv, c]
        for i in range(n_d):
            target[nxt, i] = target[lv, i]
            arrival[nxt, i] = arrival[lv, i]
            flights[nxt, i] = flights[lv, i]
        target[nxt, n] = a
        arrival[nxt, n] = dep + flight[here, a]
        flights[nxt, n] = f + 1
        fresh[nxt] = fresh[lv] - 1 if fresh[lv] > 0 else 0
        nserved[nxt] = nserved[lv]
        plan[n, f] = a if a != depot else -1
        if _advance(
            nxt,
            served,
            target,
            arrival,
            flights,
            nserved,
            fresh,
            n_c,
            n_d,
            big_t,
            pass_time,
            home,
            req,
            count,
            delay,
            pop16,
            dec,
            dec_t,
        ):
            n_children[nxt] = -1
            lv = nxt
        elif nserved[nxt] > stats[2]:  # a leaf: every drone home
            stats[2] = nserved[nxt]
            for i in range(n_d):
                for k in range(big_k):
                    best_plan[i, k] = -1
                for k in range(flights[nxt, i] - 1):
                    best_plan[i, k] = plan[i, k]
    stats[0] = -1
    return DONE
