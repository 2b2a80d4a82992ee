"""The command line's persistent compilation cache (`uavmeta._host.compilation_cache`):
on by default in a per-user folder, and the environment's own setting always wins."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from uavmeta._host import COMPILATION_CACHE_MAX_BYTES, compilation_cache, say_cache_off

_CACHE_VARS = (
    "JAX_COMPILATION_CACHE_DIR",
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
    "JAX_COMPILATION_CACHE_MAX_SIZE",
)


@pytest.fixture
def bare_env(monkeypatch, tmp_path):
    for name in _CACHE_VARS:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    return tmp_path


def test_default_folder_keeps_every_program_within_a_size_bound(bare_env):
    folder = compilation_cache()
    assert folder == str(bare_env / "xdg" / "uavmeta" / "jax")
    assert os.path.isdir(folder)
    assert os.environ["JAX_COMPILATION_CACHE_DIR"] == folder
    assert os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] == "0"
    assert os.environ["JAX_COMPILATION_CACHE_MAX_SIZE"] == str(COMPILATION_CACHE_MAX_BYTES)


def test_a_relative_xdg_cache_home_is_ignored(bare_env, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")
    monkeypatch.setenv("HOME", str(bare_env / "home"))
    (bare_env / "home").mkdir()
    assert compilation_cache() == str(bare_env / "home" / ".cache" / "uavmeta" / "jax")


def test_the_environment_wins(bare_env, monkeypatch):
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(bare_env / "mine"))
    assert compilation_cache() == str(bare_env / "mine")
    assert "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", "")  # empty: the cache is off
    assert compilation_cache() is None
    assert os.environ["JAX_COMPILATION_CACHE_DIR"] == ""
    assert not (bare_env / "xdg").exists()


def test_a_file_given_as_the_folder_turns_the_cache_off_with_one_note(
    bare_env, monkeypatch, capsys
):
    (bare_env / "file").write_text("not a folder")
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(bare_env / "file"))
    assert compilation_cache() is None
    assert os.environ["JAX_COMPILATION_CACHE_DIR"] == ""  # JAX's own warning never comes
    assert capsys.readouterr().err == ""  # said by the commands that compute (trial 41)
    say_cache_off()
    say_cache_off()
    assert capsys.readouterr().err.count("is not a folder; compiling without the cache") == 1


def test_a_given_size_and_compile_time_are_kept(bare_env, monkeypatch):
    monkeypatch.setenv("JAX_COMPILATION_CACHE_MAX_SIZE", "1000")
    monkeypatch.setenv("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "2")
    compilation_cache()
    assert os.environ["JAX_COMPILATION_CACHE_MAX_SIZE"] == "1000"
    assert os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] == "2"


def test_a_folder_that_cannot_be_made_means_no_cache_and_one_note(bare_env, monkeypatch, capsys):
    # a read-only or missing home turned the cache off without a word: every command
    # several times slower (trial 39)
    (bare_env / "file").write_text("not a folder")
    monkeypatch.setenv("XDG_CACHE_HOME", str(bare_env / "file"))
    assert compilation_cache() is None
    assert "JAX_COMPILATION_CACHE_DIR" not in os.environ
    assert capsys.readouterr().err == ""  # said by the commands that compute only (trial 40)
    say_cache_off()
    folder = str(bare_env / "file" / "uavmeta" / "jax")
    assert capsys.readouterr().err == (
        f"note: no compilation cache: {folder!r} cannot be made (Not a directory); "
        "JAX_COMPILATION_CACHE_DIR=DIR names a folder (empty: no cache, and no note)\n"
    )
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(bare_env / "gone"))
    assert compilation_cache() is None and not (bare_env / "gone").exists()
    say_cache_off()
    say_cache_off()  # once
    assert capsys.readouterr().err.count("the home folder") == 1
    env = {k: v for k, v in os.environ.items() if k not in _CACHE_VARS}
    env["HOME"], env["PYTHONPATH"] = str(bare_env / "gone"), os.pathsep.join(sys.path)
    env.pop("XDG_CACHE_HOME", None)
    world = ["instance", "--seed", "0", "-o", str(bare_env / "w.json")]
    for argv, noted in ((["--version"], False), (["config", "fields"], False), (world, True)):
        res = subprocess.run([sys.executable, "-m", "uavmeta", *argv], env=env,
                             capture_output=True, text=True, timeout=300)  # fmt: skip
        assert res.returncode == 0, res.stderr
        assert ("note: no compilation cache: the home folder" in res.stderr) == noted, res.stderr


_PROGRAM = """
import uavmeta.cli  # sets the cache up, as the command line does
import jax, jax.numpy as jnp
jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.0)(jnp.arange(5.0)).block_until_ready()
"""


def test_a_second_process_loads_what_the_first_compiled(bare_env):
    env = {k: v for k, v in os.environ.items() if k not in _CACHE_VARS}
    env["XDG_CACHE_HOME"] = str(bare_env / "xdg")
    folder = bare_env / "xdg" / "uavmeta" / "jax"

    def entries():
        return sorted(p.name for p in folder.iterdir() if p.name.endswith("-cache"))

    subprocess.run([sys.executable, "-c", _PROGRAM], env=env, check=True, timeout=300)
    first = entries()
    assert first, "the first process wrote no cache entry"
    subprocess.run([sys.executable, "-c", _PROGRAM], env=env, check=True, timeout=300)
    assert entries() == first  # nothing compiled again


def test_python_turns_the_cache_on_after_jax_has_compiled(bare_env):
    # From a notebook the only way was the private compilation_cache(), which sets
    # environment variables JAX has read already once it is imported (trial 36).
    code = (
        "import os, jax, uavmeta\n"
        "jax.jit(lambda x: x + 1)(1.0)  # JAX imported and compiling, no cache yet\n"
        "assert 'enable_compilation_cache' in dir(uavmeta) and 'load_config' in dir(uavmeta)\n"
        "import uavmeta.cli  # sets the variable after JAX's import (trial 37)\n"
        "folder = uavmeta.enable_compilation_cache()\n"
        "jax.jit(lambda x: x * 3 + 2)(1.0)\n"
        "print(folder, len(os.listdir(folder)))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in _CACHE_VARS}
    env["XDG_CACHE_HOME"] = str(bare_env / "xdg")
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    folder, entries = res.stdout.split()
    assert folder == str(bare_env / "xdg" / "uavmeta" / "jax") and int(entries) >= 1


def test_an_entry_cut_short_is_removed_once_with_a_note_not_warned_of_ever_after(bare_env):
    # JAX writes an entry in place and never replaces one: an entry cut short by a full
    # disk or `ulimit -f` made every later command warn and compile again (trial 39)
    env = {k: v for k, v in os.environ.items() if k not in _CACHE_VARS}
    env["XDG_CACHE_HOME"] = str(bare_env / "xdg")
    folder = bare_env / "xdg" / "uavmeta" / "jax"
    subprocess.run([sys.executable, "-c", _PROGRAM], env=env, check=True, timeout=300)
    lambdas = [p for p in folder.iterdir() if p.name.startswith("jit__lambda-")]
    whole = {p: p.read_bytes() for p in lambdas if p.name.endswith("-cache")}
    assert whole, sorted(p.name for p in folder.iterdir())
    for entry, content in whole.items():
        entry.write_bytes(content[: len(content) // 2])
    for expected in ("note: the compilation cache", ""):  # the note once, then nothing
        res = subprocess.run(
            [sys.executable, "-c", _PROGRAM], env=env, capture_output=True, text=True, timeout=300
        )
        assert res.returncode == 0 and "Warning" not in res.stderr, res.stderr
        assert res.stderr.startswith(expected) and res.stderr.count("\n") == bool(expected)
    assert {p: p.read_bytes() for p in whole} == whole  # written anew after the removal


def test_removing_a_programs_entries_spares_the_other_programs(tmp_path):
    from uavmeta._host import remove_damaged_cache_entries

    names = ["jit_stage-ab-cache", "jit_stage-ab-atime", "jit_stage-cd-cache",
             "jit_stages-ef-cache", "jit_rollout-ab-cache", "jit_st[a]ge-x-cache"]  # fmt: skip
    for name in names:
        (tmp_path / name).write_bytes(b"x")
    removed = remove_damaged_cache_entries("jit_stage", str(tmp_path))
    assert sorted(os.path.basename(p) for p in removed) == sorted(names[:3])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names[3:])
    assert remove_damaged_cache_entries("jit_st[a]ge", str(tmp_path)) == [
        str(tmp_path / "jit_st[a]ge-x-cache")
    ]


def test_the_watcher_passes_other_warnings_on_and_never_raises(tmp_path, monkeypatch, capsys):
    # a warning JAX gives while it is still being imported (no jax.config yet) crashed
    # every command through the watcher (trial 40)
    import types
    import warnings

    from uavmeta import _host

    seen = []
    monkeypatch.setattr(warnings, "showwarning", lambda *a, **k: seen.append(str(a[0])))
    _host.watch_compilation_cache()
    monkeypatch.setitem(sys.modules, "jax", types.ModuleType("jax"))  # half imported
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path))
    warnings.showwarning("TPU library not found", UserWarning, "cloud_tpu_init.py", 45)
    assert seen == ["TPU library not found"]
    (tmp_path / "jit_stage-ab-cache").write_bytes(b"cut sh")
    message = (
        "Error writing persistent compilation cache entry for 'jit_stage': "
        "OSError: [Errno 27] File too large"
    )
    warnings.showwarning(message, UserWarning, "compiler.py", 800)
    warnings.showwarning(message, UserWarning, "compiler.py", 800)  # once per program
    assert seen == ["TPU library not found"] and list(tmp_path.iterdir()) == []
    assert capsys.readouterr().err == (
        f"note: the compilation cache {str(tmp_path)!r} could not take an entry for "
        "'jit_stage' (OSError: [Errno 27] File too large); removed it; the next command "
        "compiles it again\n"
    )
    # a cause that leaves the entry whole (a lock that timed out, another entry's missing
    # access-time file) deleted good entries (trial 41): JAX's warning, the entry kept
    (tmp_path / "jit_iota-ab-cache").write_bytes(b"whole")
    timeout = "Timeout: The file lock '.lockfile' could not be acquired"
    no_atime = "FileNotFoundError: [Errno 2] No such file or directory: 'jit_x-atime'"
    for cause in (timeout, no_atime):
        for action in ("reading", "writing"):
            text = f"Error {action} persistent compilation cache entry for 'jit_iota': {cause}"
            warnings.showwarning(text, UserWarning, "compiler.py", 800)
            assert seen[-1] == text
    assert (tmp_path / "jit_iota-ab-cache").read_bytes() == b"whole"
    assert capsys.readouterr().err == ""
