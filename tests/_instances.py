"""Random small worlds for the engine tests, and the tools to compare engines on them.

Plain numpy and the public API only, so any test module (or a subprocess script) can
import it: ``import _instances`` works from tests/ because pytest puts that folder on
``sys.path``.

How the generator keeps float32 runs comparable with the float64 reference:

- exact ties are built, never approximated: two drones with identical plans (identical
  arithmetic, so equal arrival times in every precision) and mirrored cluster pairs
  ``(x, y)`` / ``(x, -y)`` (identical flight times from O, bit for bit);
- every other quantity is drawn from a continuous distribution, so a decision boundary
  (``t_u <= t``, the mask against ``T + tol``, ``D* <= S``, ``D_un <= S + 2 d_r / V``, two
  drones reaching one cluster at almost the same time) lands within float32 precision
  of its threshold only by rare chance; `analyse` measures the smallest such distance on
  the reference trace, and float32 comparisons skip the few instances where it is too
  small (the tests assert that those are few);
- the uniforms of the random policy sit on the grid ``(q + 1/2) / 60``: with at most 5
  allowed clusters, ``u * m`` stays at least 1/120 away from an integer, so the choice
  ``floor(u * m)`` is the same in every precision.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from uavmeta.env.reference import time_tolerance
from uavmeta.scenario.instance import Instance

# (N drones, C clusters, K steps, M users per cluster): one jit compilation each.
BUCKETS: tuple[tuple[int, int, int, int], ...] = (
    (1, 1, 1, 2),
    (1, 3, 6, 3),
    (2, 1, 4, 3),
    (2, 4, 5, 3),
    (3, 2, 6, 3),
    (3, 5, 3, 3),
    (4, 3, 6, 3),
    (4, 5, 6, 4),
)

UNIFORM_GRID = 60  # lcm(1..5): see the module docstring


@dataclasses.dataclass(frozen=True)
class Case:
    """One generated world, its open-loop plans and the uniforms of the random policy."""

    seed: int
    inst: Instance  # with plans attached
    uniforms: np.ndarray  # [N, K] float64 on the grid (q + 1/2) / UNIFORM_GRID


def random_instance(
    rng: np.random.Generator,
    n_drones: int,
    n_clusters: int,
    max_steps: int,
    users_per_cluster: int,
) -> Instance:
    """A random small world with plans; users stored cluster by cluster.

    The draws are mixed so that every situation of docs/model.md section 4 shows up often:
    reachable and unreachable clusters, mirrored clusters, inactive users, requests
    at 0 and after T, delays from well below the pass time 2 d_r / V to several T
    (hover > 0 and partial service), plans that are empty, longer than K - 1, revisit
    a cluster after another one, name the current cluster again (which the mask
    refuses: the drone goes home) or are shared by two drones.
    """
    big_t = float(rng.uniform(300.0, 1500.0))
    speed = float(rng.uniform(10.0, 40.0))
    d_r = float(rng.uniform(30.0, 300.0))
    reach = speed * big_t / 2.0  # a centre farther than this can never be visited
    radius = np.where(
        rng.random(n_clusters) < 0.15,
        rng.uniform(0.6, 1.3, n_clusters) * reach,  # often unreachable or nearly so
        rng.uniform(0.02, 0.45, n_clusters) * reach,
    )
    angle = rng.uniform(0.0, 2.0 * np.pi, n_clusters)
    clusters = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=-1)
    if n_clusters >= 2 and rng.random() < 0.3:
        clusters[1] = [clusters[0, 0], -clusters[0, 1]]  # equal flight times from O
    altitudes = 200.0 + 20.0 * np.arange(n_drones, dtype=np.float64)

    n_users = n_clusters * users_per_cluster
    user_cluster = np.repeat(np.arange(n_clusters), users_per_cluster)
    r = d_r * np.sqrt(rng.random(n_users))
    a = rng.uniform(0.0, 2.0 * np.pi, n_users)
    user_xy = clusters[user_cluster] + np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
    active = rng.random(n_users) < 0.8
    kind = rng.random(n_users)
    request_time = np.where(
        kind < 0.15,
        rng.uniform(1.0, 1.3, n_users) * big_t,  # requests after T: never counted
        np.where(kind < 0.25, 0.0, rng.uniform(0.0, big_t, n_users)),
    )
    bits = rng.uniform(2e8, 2e9, n_users)
    pass_time = 2.0 * d_r / speed
    lo, hi = (0.5 * big_t, 3.0 * big_t) if rng.random() < 0.3 else (0.05 * pass_time, big_t)
    delay = np.exp(rng.uniform(math.log(lo), math.log(hi), (n_users, n_drones)))
    rate = bits[:, None] / delay

    plans = []
    for _ in range(n_drones):
        if rng.random() < 0.15:
            plans.append(())  # stays home
            continue
        plan: list[int] = []
        for _ in range(int(rng.integers(1, max_steps + 2))):  # up to K + 1: cut short by K
            draw = rng.random()
            if len(plan) >= 2 and draw < 0.25:
                plan.append(plan[-2])  # back to the cluster before this one: a revisit
            elif plan and draw < 0.33:
                plan.append(plan[-1])  # the current cluster again: refused, home
            else:
                plan.append(int(rng.integers(n_clusters)))
        plans.append(tuple(plan))
    if n_drones >= 2 and rng.random() < 0.35:
        plans[1] = plans[0]  # equal arrivals at the same cluster
    return Instance(
        mission_time=big_t,
        max_steps=max_steps,
        speed=speed,
        service_radius=d_r,
        origin=np.zeros(2),
        clusters=clusters,
        altitudes=altitudes,
        user_cluster=user_cluster,
        user_xy=user_xy,
        active=active,
        request_time=request_time,
        bits=bits,
        rate=rate,
        plans=tuple(plans),
    )


def grid_uniforms(rng: np.random.Generator, n_drones: int, max_steps: int) -> np.ndarray:
    """[N, K] uniforms on the grid (q + 1/2) / UNIFORM_GRID (far from floor boundaries)."""
    q = rng.integers(0, UNIFORM_GRID, (n_drones, max_steps))
    return (q + 0.5) / UNIFORM_GRID


def make_cases(bucket, count: int, base_seed: int = 0) -> list[Case]:
    """`count` reproducible cases of one shape bucket (N, C, K, M)."""
    n, c, k, m = bucket
    cases = []
    for i in range(count):
        seed = _seed(base_seed, bucket, i)
        rng = np.random.default_rng(seed)
        inst = random_instance(rng, n, c, k, m)
        cases.append(Case(seed, inst, grid_uniforms(rng, n, k)))
    return cases


def _seed(base_seed: int, bucket, i: int) -> int:
    # Stable across processes and Python versions, unlike hash() of a tuple in general.
    n, c, k, m = bucket
    return ((((base_seed * 7 + n) * 11 + c) * 13 + k) * 17 + m) * 100_003 + i


# ----------------------------------------------------------------------------- batching


def stack_env_params(insts: list[Instance], dtype):
    """Batched `EnvParams` of same-shape instances, built by a vmapped
    `env_params_from_arrays` (one call instead of one per instance)."""
    import jax
    import jax.numpy as jnp

    from uavmeta.env.core import env_params_from_arrays
    from uavmeta.scenario.layout import cluster_slots

    first = insts[0]
    slots = cluster_slots(first.user_cluster, first.n_clusters)
    for inst in insts:
        assert np.array_equal(inst.user_cluster, first.user_cluster)
        assert inst.max_steps == first.max_steps

    def stack(name):
        return jnp.asarray(np.stack([getattr(i, name) for i in insts]), dtype)

    def one(clusters, active, request_time, bits, rate, speed, d_r, big_t):
        return env_params_from_arrays(
            clusters,
            active,
            request_time,
            bits,
            rate,
            slots=slots,
            speed=speed,
            service_radius=d_r,
            mission_time=big_t,
            max_steps=first.max_steps,
        )

    scal = lambda name: jnp.asarray([getattr(i, name) for i in insts], dtype)  # noqa: E731
    return jax.jit(jax.vmap(one))(
        stack("clusters"),
        jnp.asarray(np.stack([i.active for i in insts])),
        stack("request_time"),
        stack("bits"),
        stack("rate"),
        scal("speed"),
        scal("service_radius"),
        scal("mission_time"),
    )


def plan_or_random_policy(params, view, mask, u):
    """`plan_policy` when ``params[1]`` is true, else `random_feasible_policy`.

    One traced policy for both kinds of runs halves the compilations of a bucket.
    params = (plans [N, P] int32, use_plan [] bool).
    """
    import jax.numpy as jnp

    from uavmeta.env.policies import plan_policy, random_feasible_policy

    plans, use_plan = params
    a_plan, lp_plan = plan_policy(plans, view, mask, u)
    a_rand, lp_rand = random_feasible_policy(None, view, mask, u)
    return (
        jnp.where(use_plan, a_plan, a_rand).astype(jnp.int32),
        jnp.where(use_plan, lp_plan.astype(lp_rand.dtype), lp_rand),
    )


_ROLLOUTS: dict = {}


def batched_rollout():
    """The jitted ``vmap(rollout)`` over (policy params, env, uniforms), cached."""
    import functools

    import jax

    from uavmeta.env.core import rollout

    if "f" not in _ROLLOUTS:
        _ROLLOUTS["f"] = jax.jit(
            jax.vmap(functools.partial(rollout, plan_or_random_policy), in_axes=(0, 0, 0))
        )
    return _ROLLOUTS["f"]


def run_core(cases: list[Case], dtype, use_plan: bool):
    """Run the core on same-bucket cases; returns (episode numpy tree, env numpy tree)."""
    import jax
    import jax.numpy as jnp

    from uavmeta.env.core import plans_array

    insts = [c.inst for c in cases]
    n, k = insts[0].n_drones, insts[0].max_steps
    env = stack_env_params(insts, dtype)
    plans = jnp.asarray(np.stack([plans_array(i.plans, n, k + 2) for i in insts]))
    flag = jnp.full((len(cases),), use_plan)
    uniforms = jnp.asarray(np.stack([c.uniforms for c in cases]), dtype)
    ep = batched_rollout()((plans, flag), env, uniforms)
    return jax.tree.map(np.asarray, ep), jax.tree.map(np.asarray, env)


def index_tree(tree, i: int):
    import jax

    return jax.tree.map(lambda x: x[i], tree)


def run_reference(case: Case, use_plan: bool):
    from uavmeta.env.reference import plan_decider, simulate, uniform_feasible_decider

    decide = (
        plan_decider(case.inst.plans)
        if use_plan
        else uniform_feasible_decider(case.uniforms.tolist())
    )
    return simulate(case.inst, decide)


# ----------------------------------------------------------------------------- comparing


def compare(ep, env, outcome, *, time_atol: float, g_atol: float, decisions: bool = True):
    """Differences between one core `Episode` (numpy) and a reference `Outcome`.

    Returns a list of human-readable mismatches (empty when the engines agree):
    clusters and served sets per visit exactly, arrival, hover and home times to
    `time_atol`, every r_k and G to `g_atol`, and (with `decisions`) every decision's
    location, flights count, mask and action exactly and its departure to `time_atol`.
    """
    from uavmeta.env.core import episode_to_dict
    from uavmeta.env.reference import outcome_to_dict

    got = episode_to_dict(ep, env)
    want = outcome_to_dict(outcome)
    bad = []
    if abs(got["G"] - want["G"]) > g_atol:
        bad.append(f"G {got['G']} != {want['G']}")
    if len(got["r"]) != len(want["r"]) or any(
        abs(a - b) > g_atol for a, b in zip(got["r"], want["r"], strict=True)
    ):
        bad.append(f"r {got['r']} != {want['r']}")
    for n, (gd, wd) in enumerate(zip(got["drones"], want["drones"], strict=True)):
        if abs(gd["home"] - wd["home"]) > time_atol:
            bad.append(f"drone {n} home {gd['home']} != {wd['home']}")
        if len(gd["visits"]) != len(wd["visits"]):
            bad.append(f"drone {n} visits {gd['visits']} != {wd['visits']}")
            continue
        for j, (gv, wv) in enumerate(zip(gd["visits"], wd["visits"], strict=True)):
            if gv["cluster"] != wv["cluster"] or gv["served"] != wv["served"]:
                bad.append(f"drone {n} visit {j}: {gv} != {wv}")
            for key in ("arrival", "hover"):
                if abs(gv[key] - wv[key]) > time_atol:
                    bad.append(f"drone {n} visit {j} {key}: {gv[key]} != {wv[key]}")
    if decisions:
        n_steps = ep.action.shape[1]
        for n, d in enumerate(outcome.drones):
            n_made = int(ep.valid[n].sum())
            if n_made != len(d.decisions) or not ep.valid[n, :n_made].all():
                bad.append(f"drone {n}: {n_made} decisions, want {len(d.decisions)}")
                continue
            for j, dec in enumerate(d.decisions[:n_steps]):
                if (
                    int(ep.location[n, j]) != dec.location
                    or int(ep.action[n, j]) != dec.action
                    or list(map(bool, ep.mask[n, j])) != dec.mask
                    or abs(float(ep.departure[n, j]) - dec.departure) > time_atol
                ):
                    bad.append(
                        f"drone {n} decision {j}: core (loc {ep.location[n, j]}, dep "
                        f"{ep.departure[n, j]}, mask {ep.mask[n, j].tolist()}, action "
                        f"{ep.action[n, j]}) != reference {dec}"
                    )
    return bad


# ----------------------------------------------------------------------------- analysis

SITUATIONS = (
    "equal_arrival_same_cluster",  # two drones reach one cluster at exactly the same time
    "second_finds_nothing",  # ... and the second (higher index) serves nobody there
    "equal_arrival_elsewhere",  # two drones land at different clusters at the same time
    "hover",  # some visit hovers > 0
    "partial_service",  # D* > S: some pending users left unserved
    "cut_by_mask",  # a planned cluster refused by the time mask (k < K - 1)
    "cut_by_k",  # a planned cluster refused because k = K - 1
    "cut_current",  # a planned cluster refused because the drone is at it (k < K - 1)
    "revisit",  # a drone visits a cluster it visited before (after another one)
    "stays_home",  # a drone's first action is home
    "no_cluster_allowed",  # a decision with k < K - 1 where the mask allows only home
    "inactive_user_skipped",  # an inactive user with t_u <= t at a visited cluster
    "late_request_skipped",  # an active user with t_u > T at a visited cluster
)


def _margin(a: float, b: float) -> float:
    """Distance of a from b in units of float32 noise on times of size max(|a|, |b|)."""
    return abs(a - b) / (5e-4 + 2e-7 * max(abs(a), abs(b)))


def analyse(inst: Instance, outcome, use_plan: bool) -> tuple[set[str], float]:
    """Situations of one reference episode and its float32 robustness margin.

    Replays the episode in event order from the reference `Outcome` (it recomputes
    pending sets and slacks from the instance); the margin is the smallest distance,
    in units of float32 noise, of any comparison the rules made to its threshold
    (>= 1 means a float32 run decides every comparison the same way).
    """
    big_t, big_k, speed = inst.mission_time, inst.max_steps, inst.speed
    n_c = inst.n_clusters
    tol = time_tolerance(big_t)
    pass_time = 2.0 * inst.service_radius / speed
    pts = np.concatenate([inst.clusters, inst.origin[None]], axis=0)

    def fl(a, b):
        return math.dist(pts[a], pts[b]) / speed

    countable = inst.active & (inst.request_time <= big_t)
    found: set[str] = set()
    margin = math.inf

    visits = []  # (arrival, drone, visit index, Visit)
    for n, d in enumerate(outcome.drones):
        seq = [v.cluster for v in d.visits]
        for j, v in enumerate(d.visits):
            visits.append((v.arrival, n, j, v))
            if v.cluster in seq[:j]:
                found.add("revisit")
            assert not j or seq[j - 1] != v.cluster, "a zero-length flight was flown"
        if d.decisions and d.decisions[0].action == n_c:
            found.add("stays_home")
        for dec in d.decisions:
            if dec.flights < big_k - 1:
                if not any(dec.mask[:n_c]):
                    found.add("no_cluster_allowed")
                for c in range(n_c):
                    if c == dec.location:
                        continue  # refused whatever the time
                    lhs = dec.departure + fl(dec.location, c) + fl(c, n_c)
                    margin = min(margin, _margin(lhs, big_t + tol))
            if use_plan:
                plan = inst.plans[n]
                if dec.flights < len(plan) and dec.action == n_c:
                    if dec.flights >= big_k - 1:
                        found.add("cut_by_k")
                    elif plan[dec.flights] == dec.location:
                        found.add("cut_current")
                    else:
                        found.add("cut_by_mask")
    visits.sort(key=lambda x: (x[0], x[1]))

    served: set[int] = set()
    slack_bound: set[tuple[int, int]] = set()  # (drone, visit) whose hover is the slack S
    for t, n, j, v in visits:
        c = v.cluster
        members = np.flatnonzero(inst.user_cluster == c)
        for u in members:
            if not inst.active[u] and inst.request_time[u] <= t:
                found.add("inactive_user_skipped")
            if inst.active[u] and inst.request_time[u] > big_t:
                found.add("late_request_skipped")
            if countable[u] and u not in served:
                margin = min(margin, _margin(float(inst.request_time[u]), t))
        pending = [
            u for u in members if countable[u] and inst.request_time[u] <= t and u not in served
        ]
        slack = max(0.0, big_t - t - fl(c, n_c))
        if pending:
            delays = [inst.bits[u] / inst.rate[u, n] for u in pending]
            margin = min(margin, _margin(max(delays), pass_time))
            needed = max(0.0, max(delays) - pass_time)
            if max(delays) > pass_time:
                margin = min(margin, _margin(needed, slack))
            if needed > slack:
                found.add("partial_service")
                slack_bound.add((n, j))
                for dl in delays:
                    margin = min(margin, _margin(dl, slack + pass_time))
        if v.hover > 0:
            found.add("hover")
        served.update(v.served)

    def signature(n: int, j: int) -> tuple:
        """The arithmetic that produced drone n's arrival at visit j, exact zeros dropped."""
        terms, prev = [], n_c
        for k, v in enumerate(outcome.drones[n].visits[: j + 1]):
            if v.cluster != prev:
                terms.append(("fly", prev, v.cluster))
            if k < j and v.hover > 0:
                # A slack-bound hover T - t - f(c, O) is the same arithmetic for every
                # drone with the same history; any other hover depends on the drone.
                terms.append(("slack", v.cluster) if (n, k) in slack_bound else ("need", n, k))
            prev = v.cluster
        return tuple(terms)

    for i, (t1, n1, j1, v1) in enumerate(visits):
        for t2, n2, j2, v2 in visits[i + 1 :]:
            if n1 == n2:
                continue
            if t1 == t2 and v1.cluster != v2.cluster:
                found.add("equal_arrival_elsewhere")
            if v1.cluster != v2.cluster:
                continue
            if t1 == t2:
                found.add("equal_arrival_same_cluster")
                if v1.served and not v2.served:
                    found.add("second_finds_nothing")
                if signature(n1, j1) != signature(n2, j2):
                    margin = 0.0  # an exact tie that float32 need not reproduce
            else:
                margin = min(margin, _margin(t1, t2))
    return found, margin


# ------------------------------------------------------------------------ seed worlds


def seed_env(key, cfg):
    """`uavmeta.algos.train.seed_env(key, cfg)` as the trainer runs it: jitted (one
    program per config, cached here and in the persistent compilation cache). Called
    eagerly, its sampling runs op by op, and compiling those ops took longer than the
    whole program (about 16 s against 5 s for a tiny world)."""
    return _jitted_seed_env(cfg)(key)


@functools.cache
def _jitted_seed_env(cfg):
    import jax

    from uavmeta.algos.train import seed_env as world_of

    return jax.jit(lambda key: world_of(key, cfg))


def experience(policy, policy_params, env, key, n_episodes: int, spec):
    """The `Experience` of `uavmeta.algos.rollout.collect(policy, policy_params, env, key,
    n_episodes, spec)`, jitted as training runs it (one program per policy, episode count
    and spec, cached here). Called eagerly, `collect` compiles op by op, two to three
    times slower."""
    return _jitted_collect(policy, n_episodes, spec)(policy_params, env, key)


@functools.cache
def _jitted_collect(policy, n_episodes: int, spec):
    import jax

    from uavmeta.algos.rollout import collect

    return jax.jit(lambda pp, env, key: collect(policy, pp, env, key, n_episodes, spec)[0])
