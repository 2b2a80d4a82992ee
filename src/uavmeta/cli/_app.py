"""The Typer application, shared options and the error convention of the CLI.

Nothing here imports jax: ``uavmeta --version`` and ``--help`` answer at once.
"""

from __future__ import annotations

import contextlib
import errno
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Literal, NoReturn

import typer

from uavmeta.config import SEED_LIMIT, list_presets

# Plain (click-style) help: Typer's rich help prints a `<bool>` type beside every flag,
# even --help, which reads as if `--force true` were the way to pass it.
_HELP_STYLE = {"rich_markup_mode": None, "add_completion": False}

app = typer.Typer(
    name="uavmeta",
    help="Drone base-station trajectories by multi-agent RL and meta-learning (Hu et al. 2021)."
    "\n\nCommands that build a world take --preset and repeatable --set section.field=value;"
    " `uavmeta config fields` lists the fields. Bad input exits with code 2 and a one-line"
    " `error:` message; docs/cli.md describes the conventions. `uavmeta docs` lists the"
    " pages of docs/ that help texts name, and prints them.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    **_HELP_STYLE,
)
bench_app = typer.Typer(
    help="Throughput benchmarks (a table, then one JSON line).", no_args_is_help=True, **_HELP_STYLE
)
app.add_typer(bench_app, name="bench")
config_app = typer.Typer(
    help="The configuration: resolved values of a preset, and every field with its range.",
    no_args_is_help=True,
    **_HELP_STYLE,
)
app.add_typer(config_app, name="config")


def _version_callback(value: bool) -> None:
    if value:
        from uavmeta import __version__

        typer.echo(f"uavmeta {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            help="Print the version and exit.",
            is_eager=True,
            callback=_version_callback,
        ),
    ] = False,
) -> None:
    """Options of `uavmeta` itself (the help text is the app's)."""


def preset_help(extra: str = "") -> str:
    """Help of a --preset option: every bundled preset by name, or a YAML file."""
    return f"Preset: {', '.join(list_presets())}, or a YAML file{extra}."


PRESET_METAVAR = "NAME|FILE.yaml"
PresetOpt = Annotated[str, typer.Option("--preset", help=preset_help(), metavar=PRESET_METAVAR)]
SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="SECTION.FIELD=VALUE",
        help="Override a config field: section.field=value (repeatable; "
        "`uavmeta config fields` lists them).",
    ),
]


def fail(message: str) -> NoReturn:
    """Print a one-line error to stderr and exit with code 2 (bad input)."""
    print(f"error: {' '.join(str(message).splitlines())}", file=sys.stderr)
    raise typer.Exit(code=2)


PATH_OPTIONS = (
    "--out",
    "--preset",
    "--algo",
    "--init",
    "--meta",
    "--like",
    "--oracle-cache",
    "--tensorboard",
    "--map",
    "--png",
    "-o",
    "--output",
)
"""Options whose value may be a file or folder: made absolute in a recorded command, and
a leading ``~`` the home folder (`uavmeta._entry`)."""


def _absolute_value(option: str, value: str) -> str:
    """`value` of `option` with its path made absolute; a name stays as it is."""
    if option == "--algo":  # FILE.py:NAME, or a library name or package.module:NAME
        where, _, name = value.rpartition(":")
        return f"{Path(where).expanduser().resolve()}:{name}" if where.endswith(".py") else value
    if option == "--preset" and not value.endswith((".yaml", ".yml")):
        return value  # a bundled preset's name
    if option in ("--init", "--like") and value == "random":
        return value
    if value == "-":  # stdin or stdout (`instance -o -`), not a file named "-"
        return value
    return str(Path(value).expanduser().resolve())


def recorded_command(drop=("--resume", "--force"), files=()) -> str:
    """This command line as run.json records it and resume hints print it: ``uavmeta``
    and `sys.argv` without the flags in `drop`, each path given to one of `PATH_OPTIONS`
    made absolute (a preset or learner file, a run directory), and so each argument that
    is one of `files` and names an existing file (``sweep GRID``), so that the command
    works when pasted from another folder. Names (``paper``, ``vdrl``, ``random``,
    ``tiny``) stay."""
    import shlex

    out = []
    wanted = {Path(f).resolve() for f in files}  # `./grid.yaml` is the argument `grid.yaml`
    it = iter(a for a in sys.argv[1:] if a not in drop)
    for arg in it:
        option, eq, value = arg.partition("=")
        if eq and option in PATH_OPTIONS:
            out.append(f"{option}={_absolute_value(option, value)}")
        elif arg in PATH_OPTIONS and (nxt := next(it, None)) is not None:
            out += [arg, _absolute_value(arg, nxt)]
        elif wanted and Path(arg).is_file() and Path(arg).resolve() in wanted:
            out.append(str(Path(arg).resolve()))
        else:
            out.append(arg)
    return "uavmeta " + shlex.join(out)


def check_seed(option: str, seed: int, count: int = 1, limit: int = SEED_LIMIT) -> int:
    """`fail` unless seeds ``seed .. seed + count - 1`` all lie in 0..limit-1 (0..2**32-1
    by default: `uavmeta.config.SEED_LIMIT`); return `seed`. option: the flag named in
    the message (``--seed``, ``--seed-base``)."""
    last = "2**32-1" if limit == SEED_LIMIT else str(limit - 1)
    if not 0 <= seed < limit:
        fail(f"{option}: must be in 0..{last}, got {seed}")
    if seed + count > limit:
        fail(f"{option}: {seed} with {count} seeds runs past the last seed, {last}")
    return seed


def check_run_out(out: Path, force: bool, resume: bool) -> None:
    """`fail` unless --out suits the run: a new run needs a path that does not exist
    (or --force), --resume an existing run directory; never both flags."""
    if resume and force:
        fail("--resume and --force: choose one (continue the run, or replace it)")
    try:
        out.stat()
    except FileNotFoundError:
        pass
    except OSError as err:  # a path the system cannot look up (a name too long); not
        # exists(), which from Python 3.12 on answers False for it
        if err.errno != errno.ENOTDIR:
            fail(f"--out: {str(out)!r}: {err.strerror or err}")
    if out.exists() and not out.is_dir():
        fail(f"--out: {str(out)!r} is a file, not a run directory")
    if resume and not out.is_dir():
        fail(f"--out: {str(out)!r} does not exist; nothing to resume")
    if resume:  # it writes checkpoints and run.json there: refused now, not mid-run
        from uavmeta._io import OutputPathError, check_writable

        try:
            check_writable(out, f"--out {str(out)!r}", "checkpoint.npz")
        except OutputPathError as err:
            fail(str(err))
    if out.exists() and not force and not resume:
        fail(f"--out: {str(out)!r} exists; {_existing_out_advice(out)}")


def _existing_out_advice(out: Path) -> str:
    """What to do about an existing --out: only the flags that would be accepted."""
    import json

    from uavmeta.runner.jobs import DIVERGED_ADVICE, replace_refusal

    why = replace_refusal(out)  # a folder --force may not replace, or one in use
    if why is not None:
        return f"it {why}"
    if not (out / "run.json").exists():  # an empty folder (or one with only a .lock)
        return "it holds no run: pass --force to use it, or name a new folder"
    try:
        doc = json.loads((out / "run.json").read_text())
        status, decentralised = doc.get("status"), doc.get("decentralised") is True
    except (OSError, ValueError, AttributeError):
        status, decentralised = None, False
    if status == "complete":
        return "it holds a complete run: pass --force to replace it, or name a new folder"
    if status == "diverged":
        return f"it holds a run that diverged: {DIVERGED_ADVICE}, or name a new folder"
    if decentralised:  # no checkpoint to continue from
        return (
            "it holds an unfinished decentralised run, which keeps no checkpoint: pass "
            "--force to start it again, or name a new folder"
        )
    return "pass --resume to continue it or --force to replace it"


def plural(count: int, noun: str, plural_form: str | None = None) -> str:
    """``"1 seed"``, ``"2 seeds"``, ``"0 seeds"``: a count with its noun agreeing."""
    word = noun if count == 1 else (plural_form or f"{noun}s")
    return f"{count} {word}"


def ci_text(lo: float, hi: float, n: int) -> str:
    """``[95% CI lo, hi]`` with four decimals, or ``(no interval)`` where `n`, the count
    of units the caller prints beside it, is 1: one value's interval is the value
    itself, which would read as certain."""
    if n < 2:
        return "(no interval)"
    return f"[95% CI {lo:.4f}, {hi:.4f}]"


def load_cfg(preset: str, overrides: list[str] | None):
    """Load a validated config or `fail` with the field named."""
    from uavmeta.config import ConfigError, load_config

    try:
        return load_config(preset, tuple(overrides or ()))
    except ConfigError as err:
        fail(str(err))


def output_path(path: Path, kind: Literal["file", "dir"], option: str, force: bool) -> Path:
    """`uavmeta._io.prepare_output` for a command: `fail` (exit 2) with its one-line
    message when the output path cannot be used. Call it after the other arguments
    are validated and before any work."""
    from uavmeta._io import OutputPathError, prepare_output

    try:
        return prepare_output(path, kind, option, force)
    except OutputPathError as err:
        fail(str(err))


def check_fits(
    cfg,
    n_seeds: int,
    algo: str | None = None,
    seeds_name: str | None = "--seeds",
    episodes_name: str | None = "train.episodes_per_iteration",
    eval_episodes: int | None = None,
    iterations_name: str | None = "--iterations",
) -> None:
    """`uavmeta.runner.scale.check_memory` for a command: `fail` (exit 2) with its
    one-line refusal when `n_seeds` runs of `cfg` trained at once (or, with
    `eval_episodes`, evaluated on that many episodes each) would not fit. The refusal
    names `seeds_name`, `episodes_name` and `iterations_name` (None: a command that
    cannot set that number). Call it before the output path is made."""
    from uavmeta.runner.scale import MemoryRefusal, check_memory

    try:
        check_memory(
            cfg,
            n_seeds,
            episodes=eval_episodes,
            algo=algo,
            seeds_name=seeds_name,
            episodes_name=episodes_name,
            evaluation=eval_episodes is not None,
            iterations_name=iterations_name,
        )
    except MemoryRefusal as err:
        fail(str(err))


TensorBoardOpt = Annotated[
    Path | None,
    typer.Option(
        "--tensorboard",
        metavar="DIR",
        help="Also log the metrics table to TensorBoard event files in DIR (docs/runs.md).",
    ),
]


def added_folder(path: Path, option: str, out: Path | None = None) -> Path:
    """Check a folder option that is added to (``--tensorboard``, ``--oracle-cache``)
    like `output_path`, creating its missing parents, unless it lies inside `out`, the
    run directory this command is about to create: that folder comes with the run (its
    writers create it), and making its parent now would make `out` exist before the
    run does, which the run would then refuse."""
    if out is not None and not out.exists():
        try:
            path.resolve().relative_to(out.resolve())
            return path
        except ValueError:
            pass
    return output_path(path, "dir", option, force=True)


@contextlib.contextmanager
def tensorboard_log(path: Path | None, resume: bool = False, out: Path | None = None) -> Iterator:
    """The `uavmeta.runner.tensorboard.TensorBoardLog` of a ``--tensorboard DIR`` option
    (None without one), closed on exit. `fail` (exit 2) when DIR cannot be a directory;
    nothing is written before the first scalar. With `resume`, steps already logged in
    DIR are not logged again. out: the run directory of the command (`added_folder`)."""
    if path is None:
        yield None
        return
    from uavmeta.runner.tensorboard import TensorBoardLog

    log = TensorBoardLog(added_folder(path, "--tensorboard", out), resume=resume)
    try:
        yield log
    finally:
        log.close()


STDIO = "-"
"""The file name that means stdin (an instance to read) or stdout (one to write)."""


def load_instance_or_fail(path: Path):
    """Read and validate an instance file (``-``: stdin), or `fail` naming the offending
    key."""
    from uavmeta.scenario.instance import InstanceError, instance_from_json, load_instance

    try:
        if str(path) == STDIO:
            if sys.stdin.isatty():  # typed by mistake, it would look like a hang
                print("note: reading the instance from stdin (end with Ctrl-D)", file=sys.stderr)
            return instance_from_json(sys.stdin.read(), "stdin")
        return load_instance(path)
    except InstanceError as err:
        fail(str(err))
