"""``uavmeta train`` and ``uavmeta evaluate``."""

from __future__ import annotations

import os
import shlex
import signal
import sys
from pathlib import Path
from typing import Annotated

import typer

from uavmeta._io import to_json
from uavmeta._terminal import say
from uavmeta.cli._app import (
    PresetOpt,
    SetOpt,
    TensorBoardOpt,
    app,
    check_fits,
    check_run_out,
    check_seed,
    ci_text,
    fail,
    load_cfg,
    output_path,
    plural,
    recorded_command,
    tensorboard_log,
)
from uavmeta.config import ALGO_CONFIGS, EVAL_SEED_LIMIT, MAX_EPISODES

ALGO_NAMES = tuple(ALGO_CONFIGS)
"""The library's algorithms, read from the config's registry of option sections so that
the CLI needs no JAX to list them (`uavmeta.algos.train.ALGORITHMS` has the same keys)."""


@app.command("train")
def train_cmd(
    out: Annotated[Path, typer.Option("--out", help="Run directory to create (runs/NAME).")],
    algo: Annotated[
        str | None,
        typer.Option(
            "--algo",
            help="vdrl, iac, qmix, ippo, mappo, random, greedy or stay_home: sets algo.name "
            "(default: the preset's algo.name); or FILE.py:NAME / package.module:NAME, a "
            "learner of your own (docs/extending.md).",
        ),
    ] = None,
    preset: PresetOpt = "paper",
    overrides: SetOpt = None,
    seeds: Annotated[int, typer.Option("--seeds", help="Number of seeds (worlds), vmapped.")] = 10,
    seed_base: Annotated[int, typer.Option("--seed-base", help="First seed.")] = 0,
    iterations: Annotated[
        int | None,
        typer.Option("--iterations", help="Updates per seed (default: train.iterations)."),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing run.")] = False,
    resume: Annotated[
        bool,
        typer.Option("--resume", help="Continue the run in --out from its last checkpoint."),
    ] = False,
    quiet: Annotated[
        bool, typer.Option("--quiet", help="No progress bar, and no note on step sizes.")
    ] = False,
    tensorboard: TensorBoardOpt = None,
    decentralised: Annotated[
        bool,
        typer.Option(
            "--decentralised",
            help="VD-RL only: each drone's learner in its own Ray actor (docs/scale.md).",
        ),
    ] = False,
    address: Annotated[
        str | None,
        typer.Option(
            "--address", metavar="HOST:PORT", help="With --decentralised: a running Ray cluster."
        ),
    ] = None,
) -> None:
    """Train an algorithm on every seed at once and write a run directory.

    Training runs in chunks (run.chunk_iterations) with a checkpoint at most every
    run.checkpoint_seconds; Ctrl-C saves one and prints the command that resumes.
    """
    from uavmeta.algos.plugins import canonical_spec, is_spec, load_algorithm

    own = None  # a learner of the user's own, FILE.py:NAME or package.module:NAME
    if is_spec(algo):
        try:
            own = canonical_spec(algo)
            load_algorithm(own)
        except ValueError as err:
            fail(f"--{err}")
    elif algo is not None and algo not in ALGO_NAMES:
        fail(
            f"--algo: unknown algorithm {algo!r}; allowed: {', '.join(ALGO_NAMES)}, or "
            "FILE.py:NAME for a learner of your own (docs/extending.md)"
        )
    if seeds < 1:
        fail(f"--seeds: must be at least 1, got {seeds}")
    check_seed("--seed-base", seed_base, seeds)
    if iterations is not None and iterations < 1:
        fail(f"--iterations: must be at least 1, got {iterations}")
    if address is not None and not decentralised:
        fail(f"--address {address}: only with --decentralised (a Ray cluster for its learners)")
    check_run_out(out, force, resume)
    named = algo is not None and own is None
    ov = ([f"algo.name={algo}"] if named else []) + list(overrides or [])
    if iterations is not None:
        ov.append(f"train.iterations={iterations}")
    cfg = load_cfg(preset, ov)
    algo = own or cfg.algo.name  # your own learner reads the preset's algo section
    check_learner(cfg, algo)
    check_fits(cfg, seeds, algo=algo)
    if decentralised:
        return _train_decentralised(
            cfg,
            algo,
            seeds,
            seed_base,
            out,
            force,
            resume,
            quiet,
            address,
            preset,
            ov,
            tensorboard,
        )
    if not resume:
        output_path(out, "dir", "--out", force)
    from uavmeta.runner.runs import NonFiniteError, RunError, train_run

    command = recorded_command()
    info = {"preset": preset, "overrides": ov, "command": command}
    note = step_size_note(cfg, preset, ov)  # after every refusal: those stay one line
    if note is not None and not quiet:
        print(note, file=sys.stderr)
    with tensorboard_log(tensorboard, resume, out=out) as tb:
        try:
            doc = train_run(
                cfg,
                algo,
                range(seed_base, seed_base + seeds),
                out,
                info=info,
                force=force,
                resume=resume,
                progress=not quiet,
                resume_command=command + " --resume",
                on_chunk=tb.log if tb is not None else None,
            )
        except RunError as err:
            fail(str(err))
        except NonFiniteError as err:
            print(f"error: {err}", file=sys.stderr)
            raise typer.Exit(code=1) from None
    s = doc["summary"]
    lo, hi = s["final_G_ci95"]
    print(
        f"{algo}: final G {s['final_G_mean']:.4f} {ci_text(lo, hi, seeds)} over "
        f"{plural(seeds, 'seed')}; converged {s['converged_seeds']}/{seeds}; "
        f"{doc['wall_s']:.1f} s; wrote {out}"
    )
    if all(g == 0.0 for g in s["final_G"]) and algo != "stay_home":
        # a world where nothing can be served (a mission too short to reach any cluster,
        # say) trains to G = 0 without a fault; `info` says why
        where = "" if preset == "paper" else f" --preset {shlex.quote(preset)}"
        sets = "".join(f" --set {shlex.quote(o)}" for o in overrides or [])
        print(
            "warning: no seed served a single request over its last 10% of iterations "
            f"(final G 0); `uavmeta info{where}{sets}` tells whether the world lets any drone "
            "serve",
            file=sys.stderr,
        )


def check_learner(cfg, algo: str) -> None:
    """`fail` when learner `algo` cannot train under `cfg`, before anything is written.

    Building its trainer is cheap (no compilation), and any ValueError it raises names
    the config field at fault (your own learner under a heuristic's algo section has no
    discount, for example). A learner of the user's own is also traced through one
    training iteration (about a second, no compilation): a function that returns the
    wrong thing is named in one line, with the line of the user's file it came from.
    """
    from uavmeta.algos.plugins import is_spec
    from uavmeta.algos.train import make_trainer
    from uavmeta.runner.jobs import error_line

    try:
        trainer = make_trainer(cfg, algo)
    except ValueError as err:
        fail(str(err))
    except Exception as err:  # a learner's own configure or loss_options may raise anything
        if not is_spec(algo):
            raise
        where = _user_frame(err, algo)
        fail(f"--algo {algo}: building the learner fails: {error_line(err)}{where}")
    if not is_spec(algo):
        return
    import jax

    try:
        jax.eval_shape(lambda k: trainer.run(trainer.init(k), 1), jax.random.key(0))
    except Exception as err:  # the user's code may raise anything while it is traced
        where = _user_frame(err, algo)
        fail(f"--algo {algo}: one training iteration fails: {error_line(err)}{where}")


def _user_frame(err: BaseException, algo: str) -> str:
    """`` (at FILE:LINE in FUNC)`` for the innermost frame of the learner's own file."""
    import traceback

    file = algo.rpartition(":")[0]
    if not file.endswith(".py"):
        return ""
    from pathlib import Path

    own = Path(file).resolve()
    mine = [f for f in traceback.extract_tb(err.__traceback__) if Path(f.filename).resolve() == own]
    return f" (at {mine[-1].filename}:{mine[-1].lineno} in {mine[-1].name})" if mine else ""


def step_size_note(cfg, preset: str, overrides: list[str]) -> str | None:
    """One line for a learner about to train at VD-RL's pick of the step-size sweep
    rather than its own, as ``--preset paper --algo ippo`` does, or a world of one's own
    that ``extends: paper`` (the `paper` preset carries VD-RL's pick; the bundled preset
    ``paper_<algo>`` carries each other learner's). None when there is nothing to say:
    no ``paper_<algo>`` preset, step sizes set on the command line or in the preset to
    other values, or already the learner's pick."""
    from uavmeta.config import list_presets, load_config

    own = f"paper_{cfg.algo.name}"
    if own not in list_presets():
        return None
    if any(o.startswith(("train.actor_lr=", "train.critic_lr=")) for o in overrides):
        return None
    pick, vdrl, have = load_config(own).train, load_config("paper").train, cfg.train
    steps = (have.actor_lr, have.critic_lr)
    if steps != (vdrl.actor_lr, vdrl.critic_lr) or steps == (pick.actor_lr, pick.critic_lr):
        return None
    use = (
        f"--preset {own}"
        if preset == "paper"
        else f"--set train.actor_lr={pick.actor_lr:g} --set train.critic_lr={pick.critic_lr:g}"
    )
    return (
        f"note: {cfg.algo.name} trains at VD-RL's step sizes (train.actor_lr={have.actor_lr:g}, "
        f"train.critic_lr={have.critic_lr:g}); its own pick of the step-size sweep is "
        f"{use} (actor {pick.actor_lr:g}, critic {pick.critic_lr:g}; docs/learning.md)"
    )


def _train_decentralised(
    cfg, algo, seeds, seed_base, out, force, resume, quiet, address, preset, ov, tensorboard
) -> None:
    """`uavmeta train --decentralised`: one Ray actor per drone (docs/scale.md)."""
    if algo != "vdrl":
        fail(f"--decentralised: needs --algo vdrl (its loss splits by drone), got {algo!r}")
    if resume:
        fail("--resume: decentralised runs keep no checkpoint; rerun with --force")
    from uavmeta.algos.decentral import check_decomposable
    from uavmeta.runner.decentral import LearnerLost, train_decentralised
    from uavmeta.runner.jobs import NonFiniteError, RunError, read_run_json, signal_name
    from uavmeta.runner.ray_session import RayUnavailable, check_address

    try:
        check_decomposable(cfg)
        check_address(address)  # Ray itself would retry for minutes
    except (ValueError, RayUnavailable) as err:
        fail(str(err))
    output_path(out, "dir", "--out", force)
    command = recorded_command(drop=("--force",))
    info = {"preset": preset, "overrides": ov, "command": command}
    from uavmeta.runner.loop import stop_raises

    with tensorboard_log(tensorboard, out=out) as tb:
        try:
            with stop_raises() as stop:  # a signal unwinds: run.json marked, Ray shut down
                doc = train_decentralised(
                    cfg,
                    range(seed_base, seed_base + seeds),
                    out,
                    address=address,
                    info=info,
                    force=force,
                    progress=not quiet,
                    on_chunk=tb.log if tb is not None else None,
                )
        except (RayUnavailable, RunError) as err:
            fail(str(err))
        except KeyboardInterrupt:
            signum = stop.signum or signal.SIGINT
            try:
                marked = read_run_json(out).get("status") == "interrupted"
            except RunError:
                marked = False
            where = f"{out} is marked interrupted" if marked else "no run directory yet"
            print(
                f"{signal_name(signum)}: stopped, {where}; decentralised runs keep no "
                f"checkpoint, so start it again with: {command} --force",
                file=sys.stderr,
            )
            raise typer.Exit(code=128 + signum) from None
        except NonFiniteError as err:
            print(f"error: {err}", file=sys.stderr)
            raise typer.Exit(code=1) from None
        except LearnerLost as err:
            print(
                f"error: {err}; {out} is marked failed; decentralised runs keep no "
                f"checkpoint, so start it again with: {command} --force",
                file=sys.stderr,
            )
            raise typer.Exit(code=1) from None
    s, c = doc["summary"], doc["comms_per_iteration"]
    lo, hi = s["final_G_ci95"]
    print(
        f"{algo} (decentralised, {doc['learners']} learners): final G {s['final_G_mean']:.4f} "
        f"{ci_text(lo, hi, seeds)} over {plural(seeds, 'seed')}; {c['messages']:.0f} "
        f"messages and {c['bytes_to_drones'] + c['bytes_from_drones']:,.0f} bytes per "
        f"iteration; {doc['wall_s']:.1f} s; wrote {out}"
    )


@app.command("evaluate")
def evaluate_cmd(
    run_dir: Annotated[Path, typer.Argument(help="A run directory written by uavmeta train.")],
    episodes: Annotated[
        int | None,
        typer.Option(
            "--episodes",
            help="Fresh episodes per seed (default: train.eval_episodes); the CI is over "
            "seeds, so more episodes refine each seed's G, not the interval's width.",
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    eval_seed: Annotated[
        int, typer.Option("--eval-seed", help="Seed of the episodes, 0..4293967295.")
    ] = 0,
    map_png: Annotated[
        Path | None,
        typer.Option(
            "--map",
            help="Trajectory map PNG (default: RUN/trajectories.png; with --set, "
            "RUN/trajectories-other-world.png).",
        ),
    ] = None,
    world: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            metavar="SECTION.FIELD=VALUE",
            help="Evaluate in another world: change a world, channel or tasks field "
            "(repeatable; the parameters stay as trained; docs/runs.md, Evaluating in "
            "another world).",
        ),
    ] = None,
) -> None:
    """G of the trained policies over fresh episodes (mean, 95% CI over seeds) and a map."""
    from uavmeta.config import ConfigError
    from uavmeta.runner.runs import MapNotWritten, evaluate_run, in_other_world, load_run

    if not (run_dir / "run.json").is_file():
        fail(f"RUN_DIR: {str(run_dir)!r} is not a run directory (no run.json)")
    if episodes is not None and not 1 <= episodes <= MAX_EPISODES:
        fail(f"--episodes: must be in 1..{MAX_EPISODES:,}, got {episodes}")
    check_seed("--eval-seed", eval_seed, limit=EVAL_SEED_LIMIT)
    from uavmeta.runner.runs import RunError

    try:
        run = load_run(run_dir)
    except RunError as err:
        fail(f"RUN_DIR: {err}")
    except (ValueError, KeyError, OSError) as err:
        fail(f"RUN_DIR: cannot load {str(run_dir)!r}: {err}")
    if world:
        try:
            run = in_other_world(run, world)
        except ConfigError as err:
            fail(str(err))
        except ValueError as err:  # RunError too: the world needs other networks
            fail(f"--set {err}")
    n = episodes if episodes is not None else run.cfg.train.eval_episodes
    # the run fixes its seeds: the episodes are what the user can lower
    check_fits(run.cfg, len(run.seeds), run.algo, None, "--episodes", eval_episodes=n)
    # the map of another world does not replace the run's own
    default_map = "trajectories-other-world.png" if world else "trajectories.png"
    if map_png is None and not os.access(run_dir, os.W_OK):
        # a colleague's run, a shared folder: the numbers need no map beside them
        say(f"note: {str(run_dir)!r} is not writable: no map (--map PATH draws one elsewhere)")
        map_path = None
    else:
        map_path = output_path(map_png or run_dir / default_map, "file", "--map", force=True)
    try:
        doc = evaluate_run(run, n, eval_seed=eval_seed, map_path=map_path)
    except RunError as err:  # the run directory was replaced meanwhile
        fail(f"RUN_DIR: {err}")
    except MapNotWritten as err:  # a full disk: the result first, then why no map
        _print_evaluation(err.result, run, n, None, as_json)
        where = f"--map {str(map_path)!r}" if map_png is not None else f"map {str(map_path)!r}"
        say(f"error: {where}: {err.strerror or err}; no map written")
        raise typer.Exit(code=1) from None
    _print_evaluation(doc, run, n, map_path, as_json)


def _print_evaluation(doc: dict, run, episodes: int, map_path, as_json: bool) -> None:
    """`evaluate`'s result on stdout: one JSON object, or one line naming the map."""
    if as_json:
        print(to_json(doc))
        return
    lo, hi = doc["G_ci95"]
    where = f" in the world with {' '.join(run.world_overrides)}" if run.world_overrides else ""
    print(
        f"{doc['algo']}{where}: G {doc['G_mean']:.4f} {ci_text(lo, hi, doc['seeds'])} "
        f"({plural(doc['seeds'], 'seed')} x {plural(episodes, 'episode')})"
        + (f"; map {map_path}" if map_path is not None else "")
    )
