"""Decentralised VD-RL: one learner per drone, each its own process (a Ray actor).

Every drone's learner (`DroneLearner`) holds only its own actor and critic and their
optimiser state, for every seed. The driver plays the world: it holds the simulator
(`uavmeta.algos.decentral.make_world`) and, per iteration,

1. flies the iteration's E episodes with the actors the drones last sent it;
2. sends drone n one message, its `DroneBatch`: its own trajectory (states, masks,
   actions, validity: what it observed and did) and the credit R_{n,k} of each of its
   decisions, the team service that landed between that decision and its next one (a
   share of users, which the world computes from the team's service events and drone
   n's own departure times), plus the team's decision count;
3. gets one reply from each drone, computed from nothing else: its new actor (the
   policy it flies next) and its loss metrics.

No drone ever receives another drone's states, actions, parameters or gradients. The
actor travelling to the simulator stands for the drone flying its own policy; a fielded
drone would not send it. So per iteration there are N calls, 2N messages, and the
learning signal is E K floats (+1 integer) per drone. `comms_formulas` gives these
counts and those QMIX and a centralised critic would need, and every run logs the bytes
it measured (``comms.parquet``).

With the same config and seeds the learning curve equals the vmapped trainer's
(`uavmeta.algos.train.train_seeds`) to float tolerance; the tests check it.
"""

from __future__ import annotations

import functools
import json
import pickle
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from uavmeta._io import parquet_bytes, write_bytes_atomic, write_json_atomic
from uavmeta.runner.jobs import (
    NonFiniteError,
    _mark_failed,
    check_replaceable,
    create_run_dir,
    error_line,
    new_run_doc,
    new_run_files,
    release_run_dir,
)
from uavmeta.runner.ray_session import ray_session, serialized_size

__all__ = [
    "DroneLearner",
    "LearnerLost",
    "actor_param_count",
    "comms_formulas",
    "comms_sizes",
    "train_decentralised",
]


class DroneLearner:
    """One drone's learner, for every seed: its actor and critic (leaves [S, 1, ...])
    and their optimiser state, nothing of the other drones.

    Built from the config (as a plain dict), the seeds and the drone's index: the
    networks start as drone n's slice of the team's initialisation from each seed's key
    (`uavmeta.algos.train.make_trainer` draws all drones from one key), so the numbers
    match the joint trainer. Run in-process or as a Ray actor.
    """

    def __init__(self, cfg_doc: dict, seeds: list[int], drone: int):
        from uavmeta.algos import vdrl
        from uavmeta.algos.decentral import drone_params
        from uavmeta.algos.networks import net_spec
        from uavmeta.algos.train import seed_keys
        from uavmeta.config import config_from_dict

        cfg = config_from_dict(cfg_doc)
        spec = net_spec(cfg)
        keys = seed_keys(seeds)
        team = jax.vmap(lambda k: vdrl.ALGO.init(jax.random.fold_in(k, 3), spec))(keys)
        self.drone = drone
        self.params = drone_params(team, drone, axis=1)
        del team
        init, self._apply = _compiled_update(json.dumps(cfg_doc, sort_keys=True))
        self.opt_state = init(self.params)

    def where(self) -> tuple[str, int]:
        """(host name, process id) of the learner."""
        import os
        import platform

        return platform.node(), os.getpid()

    def policy(self):
        """The actor the drone flies, leaves [S, 1, ...] (numpy)."""
        return jax.tree.map(np.asarray, self.params["actor"])

    def update(self, batch, iteration: int):
        """One learner step on the drone's `DroneBatch` [S, E, 1, K, ...] of iteration
        `iteration` -> (the new actor [S, 1, ...], aux dict of [S] arrays), numpy."""
        it = jnp.asarray(iteration, jnp.int32)
        self.params, self.opt_state, aux = self._apply(self.params, self.opt_state, batch, None, it)
        return self.policy(), jax.tree.map(np.asarray, aux)

    def networks(self):
        """The drone's actor and critic, leaves [S, 1, ...] (numpy), for the run's files."""
        return jax.tree.map(np.asarray, self.params)


@functools.lru_cache(maxsize=8)
def _compiled_update(cfg_json: str):
    """(init, apply) of `uavmeta.algos.decentral.drone_update`, vmapped over seeds and
    jitted, for a config given as JSON: learners of one process share the compiled
    program."""
    from uavmeta.algos.decentral import drone_update
    from uavmeta.algos.networks import net_spec
    from uavmeta.config import config_from_dict

    cfg = config_from_dict(json.loads(cfg_json))
    update = drone_update(cfg, net_spec(cfg))
    apply = jax.jit(jax.vmap(update.apply, in_axes=(0, 0, 0, None, None)))
    return jax.jit(jax.vmap(update.init)), apply


class _InProcess:
    """Drone learners as plain objects in this process. Every argument and result
    crosses a pickle round trip, as it would the wire, so nothing is shared by
    reference."""

    def __init__(self, cfg_doc, seeds, n_drones):
        self.drones = [DroneLearner(cfg_doc, seeds, n) for n in range(n_drones)]

    def call(self, method: str, args_per_drone: list[tuple]) -> list:
        out = []
        for drone, args in zip(self.drones, args_per_drone, strict=True):
            args = pickle.loads(pickle.dumps(args, protocol=5))
            result = getattr(drone, method)(*args)
            out.append(pickle.loads(pickle.dumps(result, protocol=5)))
        return out

    def close(self):
        self.drones = []


class LearnerLost(RuntimeError):
    """A drone's learner actor died or became unreachable (its process was killed, its
    node or the head stopped) or raised: one line naming the drone and Ray's error."""


class _OnRay:
    """Drone learners as Ray actors (no CPU reserved: they wait most of the time)."""

    def __init__(self, ray, cfg_doc, seeds, n_drones):
        self.ray = ray
        remote = ray.remote(num_cpus=0)(DroneLearner)
        self.drones = [remote.remote(cfg_doc, list(seeds), n) for n in range(n_drones)]

    def call(self, method: str, args_per_drone: list[tuple]) -> list:
        refs = [
            getattr(d, method).remote(*args)
            for d, args in zip(self.drones, args_per_drone, strict=True)
        ]
        out = []
        for drone, ref in enumerate(refs):  # one by one, to name the drone that failed
            try:
                out.append(self.ray.get(ref))
            except self.ray.exceptions.RayError as err:
                raise LearnerLost(
                    f"the learner of drone {drone} failed in {method!r} ({error_line(err)})"
                ) from None
        return out

    def close(self):
        for d in self.drones:
            try:
                self.ray.kill(d)
            except Exception:  # noqa: BLE001 - a dead actor or head: nothing left to stop
                pass
        self.drones = []


def comms_sizes(
    n_drones: int,
    episodes: int,
    steps: int,
    obs_dim: int,
    locations: int,
    actor_params: int,
    seeds: int = 1,
) -> dict:
    """Raw array bytes per iteration of this module's protocol (module docstring), by
    part, for S = `seeds` worlds at once: float32 and int32 are 4 bytes, bool 1.

    - ``experience``: world -> drone n, its own trajectory, N S E K (4 D + 4 + L + 4 + 1)
      (states, location, mask, action, validity);
    - ``credit``: world -> drone n, the learning signal, N S (4 E K + 4) (credit of each
      decision, team decision count);
    - ``policy``: drone n -> world, its actor, N S 4 P_actor;
    - ``metrics``: drone n -> driver, N S 4 x 6 (critic, actor, entropy, v0, grad_sq,
      nonfinite: for logging only).
    """
    ek = seeds * episodes * steps
    return {
        "experience": n_drones * ek * (4 * obs_dim + 4 + locations + 4 + 1),
        "credit": n_drones * seeds * (4 * episodes * steps + 4),
        "policy": n_drones * seeds * 4 * actor_params,
        "metrics": n_drones * seeds * 4 * 6,
    }


def comms_formulas(n_drones: int, episodes: int, steps: int, obs_dim: int) -> list[dict]:
    """Learning-signal traffic per iteration (one world) of three ways to train N drone
    learners that act on their own states, beyond what each drone observes itself and
    the simulator's own traffic, which every method shares. Floats of 4 bytes.

    - VD-RL, wall-time credit (this module): the world sends each drone the credit of
      its E K decisions and the team's decision count; nothing goes up.
      Messages N; bytes 4 N (E K + 1).
    - QMIX (monotonic mixer over V_1..V_N and the global state): each drone sends its
      states and validity (D + 1) and its values (1) for E K steps to the mixer; the
      mixer sends back dLoss/dV_n and the actor advantage A_k / N (2 floats per step).
      Messages 2N; bytes 4 N E K (D + 2) up + 8 N E K down.
    - Centralised critic V(S_k) over the joint state: each drone sends its states and
      validity (D + 1 per step) to the critic, which sends back its advantages (1 per
      step). Messages 2N; bytes 4 N E K (D + 1) up + 4 N E K down.

    Returns one dict per method: method, messages, bytes_up, bytes_down, bytes, formula.
    """
    n, ek, d = n_drones, episodes * steps, obs_dim
    rows = [
        ("vdrl (wall-time credit)", n, 0, 4 * n * (ek + 1), "4 N (E K + 1)"),
        ("qmix", 2 * n, 4 * n * ek * (d + 2), 8 * n * ek, "4 N E K (D + 2) + 8 N E K"),
        (
            "centralised critic",
            2 * n,
            4 * n * ek * (d + 1),
            4 * n * ek,
            "4 N E K (D + 1) + 4 N E K",
        ),
    ]
    return [
        {
            "method": m,
            "messages": msg,
            "bytes_up": up,
            "bytes_down": down,
            "bytes": up + down,
            "formula": f,
        }
        for m, msg, up, down, f in rows
    ]


def _nbytes(tree) -> int:
    return int(sum(np.asarray(x).nbytes for x in jax.tree.leaves(tree)))


def _numpy(tree):
    return jax.tree.map(np.asarray, tree)


def train_decentralised(
    cfg,
    seeds,
    out,
    *,
    address: str | None = None,
    in_process: bool = False,
    info: dict | None = None,
    force: bool = False,
    progress: bool = True,
    on_chunk=None,
) -> dict:
    """Train VD-RL with one learner per drone and write a run directory at `out`.

    The directory is the one `uavmeta.runner.runs.train_run` writes (run.json,
    config.yaml, metrics.parquet, params.npz with the drones' networks stacked back,
    curve.png), so ``uavmeta evaluate`` reads it, plus ``comms.parquet``: per iteration,
    the messages and the bytes that crossed between the world and the drones (measured:
    `uavmeta.runner.ray_session.serialized_size` of every argument and result; and the
    raw array bytes of each part, `comms_sizes`). run.json says ``decentralised: true``
    and the comms per iteration.

    The learners run as Ray actors (`address` as in `uavmeta.runner.ray_session`), or
    with ``in_process=True`` as objects in this process, every message still pickled.
    ``on_chunk(metrics, i)`` is called after iteration i (0-based) with its metrics,
    leaves [S, 1, ...], and its comms (``messages``, ``bytes_to_drones``,
    ``bytes_from_drones``, [S, 1] with the iteration's totals), e.g.
    `uavmeta.runner.tensorboard.TensorBoardLog.log`.
    The run directory is created once the learners are up, so a cluster that cannot be
    reached (`uavmeta.runner.ray_session.RayUnavailable`) leaves nothing; an `out` that
    `--force` may not replace raises `uavmeta.runner.jobs.RunError` before Ray starts.
    Needs VD-RL's wall-time credit (ValueError naming the field otherwise). A NaN or inf
    raises `NonFiniteError`; Ctrl-C leaves run.json ``interrupted`` (no resume: rerun
    with --force); a learner that dies or a head that stops raises `LearnerLost`, and
    any error leaves run.json ``failed``. Returns the run.json document.
    """
    from uavmeta.algos.decentral import check_decomposable, combine_drone_aux, make_world
    from uavmeta.algos.networks import net_spec
    from uavmeta.algos.train import seed_keys
    from uavmeta.runner.metrics import metrics_table
    from uavmeta.runner.runs import _final_files, _first_nonfinite, run_summary

    check_decomposable(cfg)
    out = Path(out)
    seeds = [int(s) for s in seeds]
    total = int(cfg.train.iterations)
    spec = net_spec(cfg)
    n_drones = spec.n_drones
    cfg_doc = cfg.model_dump(mode="json")
    identity = {
        "kind": "train",
        "algo": "vdrl",
        "seeds": seeds,
        "config": {k: v for k, v in cfg_doc.items() if k != "run"},
    }
    doc = new_run_doc(
        identity,
        info,
        iterations=total,
        episodes_per_iteration=cfg.train.episodes_per_iteration,
        mode=cfg.tasks.mode,
        metrics="metrics.parquet",
        decentralised=True,
        learners=n_drones,
    )
    check_replaceable(out, force)  # before Ray starts; create_run_dir comes after it
    doc, files = new_run_files(cfg, doc)

    world = make_world(cfg)
    keys = seed_keys(seeds)
    state = jax.jit(jax.vmap(world.init))(keys)
    step = jax.jit(jax.vmap(world.step, in_axes=(0, 0, None, 0)))
    t_start = time.perf_counter()
    rows, comms = [], []
    bar = None
    created = False
    try:
        with _learners(address, in_process, cfg_doc, seeds, n_drones) as learners:
            # Only now, with the learners up: a cluster that does not answer, or a stop
            # while Ray starts, leaves no run directory marked running.
            create_run_dir(out, files, force)  # and holds its lock until the run ends
            created = True
            placed = learners.call("where", [()] * n_drones)
            actors = learners.call("policy", [()] * n_drones)
            setup_bytes = sum(serialized_size(a) for a in actors)
            if progress:
                from uavmeta._terminal import progress_bar

                bar = progress_bar(total=total, desc="train vdrl (decentralised)", unit="it")
            for i in range(total):
                team_actor = jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *actors)
                batches, world_m = step(state, keys, jnp.asarray(i, jnp.int32), team_actor)
                requests = [(_numpy(b), i) for b in batches]
                replies = learners.call("update", requests)
                actors = [r[0] for r in replies]
                aux = combine_drone_aux([r[1] for r in replies])
                row = {**_numpy(world_m), **_numpy(aux)}
                problem = _first_nonfinite(np.asarray(row["nonfinite"])[:, None], seeds, i)
                if problem is not None:
                    write_json_atomic(
                        {**doc, "status": "diverged", "iteration": i}, out / "run.json"
                    )
                    raise NonFiniteError(f"train (decentralised): {problem}")
                rows.append(row)
                comms.append(
                    {
                        "iteration": i + 1,
                        "messages": 2 * n_drones,
                        "bytes_to_drones": sum(serialized_size(r) for r in requests),
                        "bytes_from_drones": sum(serialized_size(r) for r in replies),
                        "experience_bytes": sum(
                            _nbytes([b.obs, b.location, b.mask, b.action, b.valid])
                            for b, _ in requests
                        ),
                        "credit_bytes": sum(
                            _nbytes([b.credit, b.team_decisions]) for b, _ in requests
                        ),
                        "policy_bytes": sum(_nbytes(r[0]) for r in replies),
                        "metrics_bytes": sum(_nbytes(r[1]) for r in replies),
                    }
                )
                if on_chunk is not None:
                    wire = {
                        k: comms[-1][k]
                        for k in ("messages", "bytes_to_drones", "bytes_from_drones")
                    }
                    on_chunk(
                        {
                            **{k: np.asarray(v)[:, None] for k, v in row.items()},
                            **{k: np.full((len(seeds), 1), float(v)) for k, v in wire.items()},
                        },
                        i,
                    )
                if bar is not None:
                    bar.update(1)
            nets = learners.call("networks", [()] * n_drones)
    except KeyboardInterrupt:
        if created:
            write_json_atomic({**doc, "status": "interrupted"}, out / "run.json")
        raise
    except NonFiniteError:
        raise  # run.json says diverged already
    except Exception as err:  # a lost learner, a full disk: never left "running" ever after
        if created:
            _mark_failed(doc, out, err, 0)
        raise
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t_start

    metrics = {k: np.stack([r[k] for r in rows], axis=1) for k in rows[0]}
    table = metrics_table(metrics, seeds)
    params = jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *nets)
    _final_files(out, "vdrl", seeds, params, table)
    comms_table = pd.DataFrame(comms)

    write_bytes_atomic(parquet_bytes(comms_table), out / "comms.parquet")
    per_it = {k: float(comms_table[k].mean()) for k in comms_table.columns if k != "iteration"}
    final = {
        **doc,
        "status": "complete",
        "summary": run_summary(table),
        "comms_per_iteration": per_it,
        "comms_setup_bytes": int(setup_bytes),
        "transport": "in-process" if in_process else "ray",
        "learners_at": [[host, pid] for host, pid in placed],
        "wall_s": wall,
    }
    write_json_atomic(final, out / "run.json")
    release_run_dir(out)
    return final


def _learners(address, in_process, cfg_doc, seeds, n_drones):
    """Context manager yielding the N learners on the chosen transport."""
    import contextlib

    @contextlib.contextmanager
    def manage():
        if in_process:
            learners = _InProcess(cfg_doc, seeds, n_drones)
            try:
                yield learners
            finally:
                learners.close()
            return
        with ray_session(address) as ray:
            learners = _OnRay(ray, cfg_doc, seeds, n_drones)
            try:
                yield learners
            finally:
                learners.close()

    return manage()


def actor_param_count(cfg) -> int:
    """P_actor, the number of parameters of one drone's actor network."""
    from uavmeta.algos.networks import net_spec

    spec = net_spec(cfg)
    sizes = (spec.obs_dim, *spec.actor_hidden, spec.n_locations)
    return int(sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:], strict=True)))
