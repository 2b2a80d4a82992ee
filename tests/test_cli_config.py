"""CLI hygiene: config show/fields, --version, help texts, output paths and file modes."""

from __future__ import annotations

import importlib.metadata
import json
import os
import signal
import stat
import subprocess
import sys
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

import uavmeta
from uavmeta.cli import app
from uavmeta.config import config_fields, config_to_yaml, list_presets, load_config

SRC = Path(uavmeta.__file__).resolve().parents[1]
TINY = [
    "--set",
    "world.n_drones=1",
    "--set",
    "world.n_clusters=2",
    "--set",
    "world.users_per_cluster=2",
]


@pytest.fixture(scope="module")
def runner():
    return CliRunner()


def _commands(group=None, path=()):
    """Every command path of the CLI, groups included: ``(), ("bench",), ("bench", "env")``."""
    group = group or typer.main.get_command(app)
    yield path
    for name, cmd in getattr(group, "commands", {}).items():
        yield from _commands(cmd, (*path, name))


def _refused(res, needle: str) -> None:
    """A clean refusal: exit 2, one `error:` line naming `needle`, nothing on stdout."""
    assert res.exit_code == 2, (res.exit_code, res.output)
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert needle in lines[0], lines[0]
    assert res.stdout == ""


def test_every_help_shows_flags_as_flags(runner):
    paths = list(_commands())
    assert ("train",) in paths and ("bench", "env") in paths and ("config", "fields") in paths
    for path in paths:
        res = runner.invoke(app, [*path, "--help"])
        assert res.exit_code == 0, (path, res.output)
        assert "<bool>" not in res.stdout, (path, res.stdout)
        assert "--help" in res.stdout


def test_flags_take_no_value(runner):
    res = runner.invoke(app, ["config", "fields", "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)
    help_text = runner.invoke(app, ["train", "--help"]).stdout
    force_line = next(line for line in help_text.splitlines() if "--force" in line)
    assert force_line.split()[:2] == ["--force", "Replace"]


def test_preset_help_lists_every_preset(runner):
    presets = list_presets()
    assert len(presets) >= 3
    for path in [("instance",), ("info",), ("train",), ("oracle",), ("config", "show")]:
        text = " ".join(runner.invoke(app, [*path, "--help"]).stdout.split())
        for name in presets:
            assert name in text, (path, name)


def test_version(runner):
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and res.stdout == f"uavmeta {uavmeta.__version__}\n"
    assert uavmeta.__version__ == importlib.metadata.version("uavmeta")


def _fresh_python(script: str) -> str:
    """stdout of `script` in a new interpreter (nothing imported yet) on this source."""
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    return subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    ).stdout


def test_the_entry_point_loads_nothing_heavy_before_its_signal_handlers():
    # Ctrl-C while pydantic or JAX load must get the one-line answer, not a traceback
    script = (
        "import sys, signal\n"
        "import uavmeta._entry\n"
        "print(sorted(m for m in ('pydantic', 'jax', 'yaml', 'typer') if m in sys.modules))\n"
        "from uavmeta import Config, load_config\n"
        "print(load_config().world.n_drones, Config.__name__)\n"
    )
    out = _fresh_python(script).splitlines()
    assert out == ["[]", "5 Config"], out


def test_a_tilde_in_a_path_option_is_the_home_folder():
    # bash leaves `--out=~/x` and `--out '~/x'` alone: the run went to ./~/x while the
    # recorded resume command, made absolute, named $HOME/x (trial 28)
    from uavmeta._entry import _expand_home
    from uavmeta.cli._app import PATH_OPTIONS

    home = os.path.expanduser("~")
    argv = ["train", "--out=~/r", "--preset", "~/p.yaml", "--set", "world.x=~", "~"]
    expanded = ["train", f"--out={home}/r", "--preset", f"{home}/p.yaml"]
    assert _expand_home(argv, PATH_OPTIONS) == [*expanded, "--set", "world.x=~", "~"]
    assert _expand_home(["--algo", "~/mine.py:ALGO"], PATH_OPTIONS)[1] == f"{home}/mine.py:ALGO"
    for option in ("--map", "--png", "-o"):  # outputs of evaluate, bench scale, instance
        assert _expand_home([option, "~/x"], PATH_OPTIONS) == [option, f"{home}/x"]
    assert _expand_home(["--", "--out", "~/x"], PATH_OPTIONS) == ["--", "--out", "~/x"]
    assert _expand_home(["--out", "--", "x"], PATH_OPTIONS) == ["--out", "--", "x"]


def _cli_process(args: list[str], env: dict | None = None, **kw) -> subprocess.CompletedProcess:
    """``python -m uavmeta ARGS`` in a new process on this source (through `main`)."""
    env = {**os.environ, "PYTHONPATH": str(SRC), **(env or {})}
    if "stdout" not in kw:
        kw["capture_output"] = True
    return subprocess.run([sys.executable, "-m", "uavmeta", *args], env=env, **kw)


def test_a_closed_pipe_ends_the_command_as_sigpipe_ends_unix_tools():
    # `uavmeta ... | head -1` exited 1 with no word (typer's answer to a broken pipe)
    read, write = os.pipe()
    os.close(read)  # the reader is gone before the first line: every write breaks the pipe
    try:
        res = _cli_process(["config", "fields"], stdout=write, stderr=subprocess.PIPE, text=True)
    finally:
        os.close(write)
    assert res.returncode == 128 + signal.SIGPIPE, res  # 141, as for a tool killed by it
    assert "Traceback" not in res.stderr, res.stderr


def test_a_command_started_without_stdout_runs_and_says_so_once():
    # `uavmeta info >&-`: Python sets sys.stdout to None, and the first print ended the
    # command in an AttributeError traceback, exit 120; the first file it opened would
    # have taken descriptor 1 (the previous session's list of what was left alone)
    code = (
        "import os, sys\n"
        "from uavmeta._entry import _open_closed_std_streams\n"
        "opened = _open_closed_std_streams()\n"
        "fd = os.open(os.devnull, os.O_RDONLY)\n"
        "print('x' * 100, flush=True)\n"
        "print(opened, fd > 2, sys.stdin.read() == '', file=sys.stderr)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    # the shell closes them (a preexec_fn would fork this multithreaded JAX process)
    closed = 'exec "$0" "$@" <&- >&-'
    res = subprocess.run(
        ["bash", "-c", closed, sys.executable, "-c", code], env=env, stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    assert res.returncode == 0 and res.stderr == "['stdin', 'stdout'] True True\n", res
    res = subprocess.run(
        ["bash", "-c", 'exec "$0" "$@" >&-', sys.executable, "-m", "uavmeta", "config", "fields"],
        env=env, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert res.returncode == 0, res
    assert res.stderr == "note: stdout is closed: what this command prints there is lost\n"


def test_a_terminal_that_hung_up_ends_the_command_as_sighup_does():
    # After SIGHUP a command that goes on to print its result (the oracle's best plan)
    # met EIO on the terminal and ended in a traceback, exit 1 (trial 33). EIO counts
    # as a gone reader only on what was a terminal when the command started (trial 34).
    code = (
        "import sys\n"
        "from uavmeta._entry import _GuardedStream\n"
        "out = _GuardedStream(sys.stdout, 1)\n"
        "print('ready', file=sys.stderr, flush=True)\n"
        "sys.stdin.readline()  # until the terminal has hung up\n"
        "out.write('the result\\n' * 1000)\n"
        "out.flush()\n"
    )
    master, slave = os.openpty()
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=slave,
        stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    os.close(slave)
    try:
        assert proc.stderr.readline().strip() == "ready"
        os.close(master)  # the terminal hangs up: every write to it now fails with EIO
        _, err = proc.communicate("go\n", timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signal.SIGHUP, err  # 129
    assert "Traceback" not in err, err


def _with_file_limit(argv: list[str], kib: int, **kw) -> subprocess.CompletedProcess:
    """`argv` under ``ulimit -f kib``: a write past it fails with EFBIG, as one to a full
    disk fails with ENOSPC (Python ignores SIGXFSZ, so the write returns the error).
    Without the compilation cache: the limit would cut the suite's shared entries short
    (trial 40)."""
    env = {**os.environ, "PYTHONPATH": str(SRC), "JAX_COMPILATION_CACHE_DIR": ""}
    return subprocess.run(
        ["bash", "-c", f'ulimit -f {kib}; exec "$0" "$@"', *argv], env=env, text=True, **kw
    )


def test_a_full_log_file_ends_the_notes_not_the_work(tmp_path):
    # A job whose stderr log sat on a full disk failed at its first progress line, and
    # its error went to the same full log (trial 39): the notes stop, the work goes on.
    code = (
        "import sys\n"
        "from uavmeta._entry import _GuardedStream\n"
        "from uavmeta._terminal import say\n"
        "say('x' * 4000)  # the Python API's note, unguarded by the command line\n"
        "sys.stderr = _GuardedStream(sys.stderr, 2)\n"
        "for _ in range(10):\n"
        "    print('progress ' * 100, file=sys.stderr, flush=True)\n"
        "print('the result')\n"
    )
    with open(tmp_path / "log.txt", "w") as log:
        res = _with_file_limit([sys.executable, "-c", code], 1, stderr=log, capture_output=False,
                               stdout=subprocess.PIPE)  # fmt: skip
    assert res.returncode == 0 and res.stdout == "the result\n", res
    assert (tmp_path / "log.txt").stat().st_size <= 1024


def test_results_that_cannot_be_written_are_said_on_stderr_exit_1(tmp_path):
    with open(tmp_path / "fields.txt", "w") as out:
        argv = [sys.executable, "-m", "uavmeta", "config", "fields"]
        res = _with_file_limit(argv, 1, stdout=out, stderr=subprocess.PIPE)
    assert res.returncode == 1, res
    assert res.stderr == "error: cannot write to standard output: File too large\n", res.stderr


def test_a_file_that_cannot_be_written_is_one_line_naming_it(tmp_path):
    # A full disk outside the run drivers (an instance file, a run's first files) was a
    # traceback, exit 1 (trial 39); the error of the machine is one line, and a run that
    # fails later says which run and how to resume, once
    target = tmp_path / "world.json"
    argv = [sys.executable, "-m", "uavmeta", "instance", "--seed", "0", "-o", str(target)]
    res = _with_file_limit(argv, 1, capture_output=True)
    assert res.returncode == 1, res
    assert res.stderr == f"error: File too large: {str(target)!r}\n", res.stderr
    assert list(tmp_path.iterdir()) == []  # no temporary file left
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "uavmeta", "train", "--algo", "greedy", "--seeds", "1",
            "--iterations", "2", "--out", str(out), "--quiet"]  # fmt: skip
    argv += sum([["--set", o] for o in ("world.n_drones=2", "world.n_clusters=3")], [])
    res = _with_file_limit(argv, 2, capture_output=True)  # room for run.json, not more
    assert res.returncode == 1 and "Traceback" not in res.stderr, res.stderr
    errors = [line for line in res.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and errors[0].startswith("error: train failed (OSError"), errors
    assert json.loads((out / "run.json").read_text())["status"] == "failed"


def test_an_out_name_too_long_is_refused_as_bad_input(runner, tmp_path):
    # a traceback of ENAMETOOLONG, exit 1 (trial 39); not Path.exists(), which answers
    # False for such a name from Python 3.12 on (trial 40)
    out = tmp_path / ("a" * 300)
    res = runner.invoke(app, ["train", "--algo", "greedy", "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert res.stderr == f"error: --out: {str(out)!r}: File name too long\n"


def test_text_the_terminal_cannot_encode_is_escaped_not_a_traceback():
    # train's last line names its --out: with a "ü" in it and stdout in ASCII it was a
    # UnicodeEncodeError traceback and exit 1 after the run had completed (trial 28)
    script = (
        "import uavmeta.cli, uavmeta._entry\n"
        "uavmeta.cli.app = lambda prog_name: print('wrote runs/\u00fc r')\n"
        "uavmeta._entry.main()\n"
    )
    env = {**os.environ, "PYTHONPATH": str(SRC), "PYTHONIOENCODING": "ascii"}
    res = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True)
    assert res.returncode == 0 and res.stdout == b"wrote runs/\\xfc r\n", res


def test_a_platform_jax_cannot_start_is_one_line_not_a_traceback():
    # JAX_PLATFORMS=cuda on a node without a GPU: a bare AssertionError from JAX's first
    # computation, deep in a traceback (trial 28); a name JAX does not know, likewise
    for platforms in ("nosuch", "CPU"):  # JAX's names are case-sensitive
        env = {"JAX_PLATFORMS": platforms}
        res = _cli_process(["info", "--episodes", "2"], env=env, text=True)
        assert res.returncode == 2 and res.stdout == "", res
        assert res.stderr.startswith(f"error: JAX_PLATFORMS={platforms!r}: JAX cannot start")
        assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr, res.stderr
    # what computes nothing still works (and starts no JAX): help on a login node, say
    for argv in (["--version"], ["train", "--help"], ["config", "fields"], ["docs"]):
        res = _cli_process(argv, env={"JAX_PLATFORMS": "nosuch"}, text=True)
        assert res.returncode == 0 and res.stdout, (argv, res.stderr)


def test_version_and_help_do_not_import_jax():
    script = (
        "import sys\n"
        "from uavmeta.cli import app\n"
        "for argv in (['--version'], ['train', '--help'], ['config', 'fields']):\n"
        "    try:\n"
        "        app(argv, prog_name='uavmeta')\n"
        "    except SystemExit as e:\n"
        "        assert e.code in (0, None), e.code\n"
        "print('JAX', 'jax' in sys.modules)\n"
    )
    out = _fresh_python(script)
    assert out.startswith("uavmeta ") and out.rstrip().endswith("JAX False"), out


def test_config_show_prints_the_resolved_config(runner):
    res = runner.invoke(
        app, ["config", "show", "--preset", "physical", "--set", "world.n_drones=3"]
    )
    assert res.exit_code == 0, res.output
    assert res.stdout == config_to_yaml(load_config("physical", ["world.n_drones=3"]))
    assert "n_drones: 3" in res.stdout and "convention: physical" in res.stdout


def test_config_show_unknown_field_suggests_the_name(runner, tmp_path):
    res = runner.invoke(app, ["config", "show", "--set", "world.n_drone=3"])
    _refused(res, "world.n_drone: unknown field (did you mean world.n_drones?)")
    bad = tmp_path / "p.yaml"
    bad.write_text("wrld:\n  n_drones: 2\n")
    res = runner.invoke(app, ["config", "show", "--preset", str(bad)])
    _refused(res, "wrld: unknown section (did you mean world?)")
    bad.write_text("extend: paper\nworld:\n  n_drones: 2\n")  # not a section: read first
    res = runner.invoke(app, ["config", "show", "--preset", str(bad)])
    _refused(res, "extend: unknown section (did you mean extends:?)")
    res = runner.invoke(app, ["config", "fields", "wrold"])
    _refused(res, "SECTION: unknown section 'wrold'; did you mean 'world'? allowed: world,")


def test_the_error_examples_of_docs_cli_are_what_the_commands_print(runner):
    doc = (Path(__file__).parents[1] / "docs" / "cli.md").read_text()
    block = doc.split("A name that is not a field is refused")[1].split("```")[1]
    lines = [line for line in block.splitlines() if line.strip()]
    examples = list(zip(lines[0::2], lines[1::2], strict=True))
    assert len(examples) >= 2
    for command, printed in examples:
        args = command.removeprefix("$ uavmeta ").split()
        res = runner.invoke(app, args)
        assert res.exit_code == 2 and res.stderr.strip() == printed, (command, res.stderr)


def test_every_config_field_the_docs_name_exists():
    # a renamed field (train.gamma became algo.gamma) must not live on in the docs
    import re

    names = {r.name for r in config_fields()}
    sections = "|".join(sorted({n.split(".")[0] for n in names}))
    dotted = re.compile(rf"(?<![\w./])((?:{sections})\.[a-z_]+)\b")
    files = "md json npz yaml png csv parquet".split()  # run.json, meta.md: files
    wrong_on_purpose = {"world.gamma", "world.n_drone"}  # docs/cli.md's error examples
    root = Path(__file__).parents[1]
    stale = [
        f"{doc.relative_to(root)}:{i}: {name}"
        for doc in [root / "README.md", *sorted((root / "docs").glob("*.md"))]
        for i, line in enumerate(doc.read_text().splitlines(), 1)
        for name in dotted.findall(line)
        if name not in names and name.split(".")[1] not in files and name not in wrong_on_purpose
    ]
    assert not stale, "\n".join(stale)


def test_config_fields_lists_every_field(runner):
    res = runner.invoke(app, ["config", "fields"])
    assert res.exit_code == 0
    names = [line.split()[0] for line in res.stdout.splitlines() if not line.startswith(" ")]
    assert names == [r.name for r in config_fields()]
    assert "world.n_drones  (int, 1 <= x <= 64; default 5)" in res.stdout.splitlines()
    res = runner.invoke(app, ["config", "fields", "train", "--json"])
    rows = json.loads(res.stdout)
    assert rows and all(r["name"].startswith("train.") for r in rows)
    assert set(rows[0]) == {"name", "type", "allowed", "default", "doc"}
    _refused(runner.invoke(app, ["config", "fields", "wrold"]), "SECTION: unknown section 'wrold'")


def test_instance_into_a_missing_directory_creates_it_and_says_so(runner, tmp_path):
    out = tmp_path / "new" / "deeper" / "w.json"
    res = runner.invoke(app, ["instance", "-o", str(out), *TINY])
    assert res.exit_code == 0, res.output
    assert out.is_file()
    lines = res.stderr.splitlines()
    assert lines[0] == f"note: created directory {out.parent}" and lines[1].startswith("wrote ")
    assert "1 drone, 2 clusters, 4 users" in lines[1]  # plurals


def test_instance_onto_a_directory_is_refused_before_any_work(runner, tmp_path):
    target = tmp_path / "adir"
    target.mkdir()
    res = runner.invoke(app, ["instance", "-o", str(target), *TINY])
    _refused(res, f"-o {str(target)!r}: is a directory, expected a file")
    assert list(target.iterdir()) == []
    # Bad input is refused before the output path is touched: no directory created.
    res = runner.invoke(app, ["instance", "-o", str(tmp_path / "nope" / "w.json"), "--seed", "-1"])
    _refused(res, "--seed")
    assert not (tmp_path / "nope").exists()


def test_instance_file_mode_follows_the_umask(runner, tmp_path):
    old = os.umask(0o027)
    try:
        res = runner.invoke(app, ["instance", "-o", str(tmp_path / "w.json"), *TINY])
    finally:
        os.umask(old)
    assert res.exit_code == 0, res.output
    assert stat.S_IMODE((tmp_path / "w.json").stat().st_mode) == 0o640


def test_docs_lists_prints_and_finds_the_pages(runner):
    res = runner.invoke(app, ["docs"])
    assert res.exit_code == 0, res.output
    assert "model" in res.stdout and "The uavmeta model" in res.stdout
    assert "rloo.py" in res.stdout  # where the examples folder is
    page = runner.invoke(app, ["docs", "docs/runs.md#resume"])  # as help texts name it
    assert page.exit_code == 0 and page.stdout.startswith("# Runs you can trust")
    where = runner.invoke(app, ["docs", "model", "--path"])
    assert where.exit_code == 0 and Path(where.stdout.strip()).name == "model.md"
    assert Path(where.stdout.strip()).is_file()
    _refused(runner.invoke(app, ["docs", "modl"]), "did you mean 'model'?")


def test_the_wheel_carries_every_page_of_docs():
    # `uavmeta docs` and the pages help texts name must exist in a non-editable install:
    # each docs/*.md is force-included by name (docs/figures is left out on purpose).
    import tomllib

    root = SRC.parent
    included = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["hatch"]["build"]
    included = included["targets"]["wheel"]["force-include"]
    for page in sorted((root / "docs").glob("*.md")):
        name = f"docs/{page.name}"
        assert included.get(name) == f"uavmeta/{name}", f"pyproject.toml: add {name}"
    assert included.get("examples") == "uavmeta/examples"
    assert included.get("configs") == "uavmeta/configs"


def test_resume_into_a_folder_that_cannot_be_written_is_refused_before_any_work(
    runner, tmp_path, monkeypatch
):
    # It used to train, then fail on its first checkpoint with a traceback, and say
    # run.json was marked failed when run.json could not be written either. Root writes
    # anywhere, so the folder's permission is what os.access answers here.
    run = tmp_path / "run"
    run.mkdir()
    real_access = os.access

    def access(path, mode):
        return not (Path(path) == run and mode & os.W_OK) and real_access(path, mode)

    monkeypatch.setattr(os, "access", access)
    for command in (["train"], ["meta-train"], ["pretrain", "--meta", str(tmp_path)]):
        res = runner.invoke(app, [*command, "--out", str(run), "--resume", *TINY])
        _refused(res, f"--out {str(run)!r}: directory {str(run)!r} is not writable")
    assert list(run.iterdir()) == []


@pytest.mark.slow
def test_an_installed_wheel_finds_its_docs_examples_and_bundled_grid(tmp_path):
    """The wheel, not the checkout: built, unpacked as site-packages would hold it and
    put first on the path, the package must find what its help texts name."""
    import zipfile

    root = SRC.parent
    dist = tmp_path / "dist"
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(root)]
    subprocess.run(build, check=True, capture_output=True)
    site = tmp_path / "site"
    with zipfile.ZipFile(next(dist.glob("uavmeta-*.whl"))) as wheel:
        wheel.extractall(site)
    env = {**os.environ, "PYTHONPATH": str(site)}
    probe = (
        "import uavmeta; from uavmeta.config import bundled_folder;"
        "from uavmeta.runner.ray_sweep import grid_path;"
        "print(uavmeta.__file__); print(bundled_folder('examples') / 'rloo.py');"
        "print(grid_path('tiny'))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], env=env, cwd=tmp_path, capture_output=True, text=True
    )
    package, example, grid = out.stdout.split()
    for path in (package, example, grid):
        assert Path(path).is_file() and Path(path).is_relative_to(site), (path, out.stderr)
    page = subprocess.run(
        [sys.executable, "-m", "uavmeta", "docs", "docs/model.md", "--path"],
        env=env, cwd=tmp_path, capture_output=True, text=True,
    )  # fmt: skip
    assert Path(page.stdout.strip()) == site / "uavmeta" / "docs" / "model.md", page.stderr
    assert (next(site.glob("uavmeta-*.dist-info")) / "licenses" / "LICENSE").is_file()
