"""File input and output: atomic writes with the umask's mode, the checks of output paths,
and reading damaged .npz archives."""

from __future__ import annotations

import json
import math
import os
import stat

import numpy as np
import pytest

from uavmeta._io import (
    OutputPathError,
    prepare_output,
    read_npz,
    to_json,
    umask_mode,
    write_bytes_atomic,
    write_json_atomic,
)


@pytest.fixture
def umask():
    """Set the process umask for one test: ``umask(0o027)``; restored afterwards."""
    old = os.umask(0o022)

    def set_mask(mask: int) -> None:
        os.umask(mask)

    yield set_mask
    os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o077, 0o002])
def test_atomic_writes_get_the_mode_of_the_umask(tmp_path, umask, mask):
    umask(mask)
    assert umask_mode("file") == 0o666 & ~mask and umask_mode("dir") == 0o777 & ~mask
    write_bytes_atomic(b"x", tmp_path / "a.bin")
    write_json_atomic({"a": 1}, tmp_path / "b.json")
    # An ordinary file created under the same umask, for comparison.
    with open(tmp_path / "plain", "w"):
        pass
    assert _mode(tmp_path / "a.bin") == _mode(tmp_path / "b.json") == _mode(tmp_path / "plain")
    assert _mode(tmp_path / "a.bin") == 0o666 & ~mask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bin", "b.json", "plain"]  # no tmp


def test_atomic_write_replaces_and_leaves_no_temporary_on_failure(tmp_path):
    target = tmp_path / "doc.json"
    write_json_atomic({"v": 1}, target)
    write_json_atomic({"v": 2}, target)
    assert target.read_text() == '{\n "v": 2\n}\n'
    with pytest.raises(TypeError):
        write_json_atomic({"v": object()}, target)  # fails while encoding: nothing changes
    assert target.read_text() == '{\n "v": 2\n}\n'
    assert [p.name for p in tmp_path.iterdir()] == ["doc.json"]


def test_prepare_output_creates_a_missing_parent_and_says_so(tmp_path, capsys):
    target = tmp_path / "a" / "b" / "x.json"
    assert prepare_output(target, "file", "-o", force=False) == target
    assert (tmp_path / "a" / "b").is_dir() and not target.exists()
    err = capsys.readouterr().err
    assert err == f"note: created directory {tmp_path / 'a' / 'b'}\n"
    prepare_output(target, "file", "-o", force=False)  # parent exists now: no note
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(
    ("make", "kind", "force", "needle"),
    [
        ("file", "dir", True, "is a file, expected a directory"),
        ("dir", "file", True, "is a directory, expected a file"),
        ("dir", "dir", False, "exists; pass --force to replace it"),
        ("file", "file", False, "exists; pass --force to replace it"),
    ],
)
def test_prepare_output_refuses_the_wrong_kind_and_existing_targets(
    tmp_path, capsys, make, kind, force, needle
):
    target = tmp_path / "out"
    if make == "file":
        target.write_text("keep")
    else:
        target.mkdir()
    with pytest.raises(OutputPathError) as err:
        prepare_output(target, kind, "--out", force=force)
    assert str(err.value) == f"--out {str(target)!r}: {needle}"
    assert (target.read_text() == "keep") if make == "file" else target.is_dir()
    assert capsys.readouterr().err == ""


def test_prepare_output_accepts_an_existing_target_of_the_right_kind_with_force(tmp_path, capsys):
    # Accepted, and left as it is: the command replaces it only once its work is done.
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "old.txt").write_text("old")
    (tmp_path / "f.json").write_text("{}")
    assert prepare_output(tmp_path / "run", "dir", "--out", force=True) == tmp_path / "run"
    assert prepare_output(tmp_path / "f.json", "file", "-o", force=True) == tmp_path / "f.json"
    assert (tmp_path / "run" / "old.txt").read_text() == "old"
    assert (tmp_path / "f.json").read_text() == "{}"
    assert capsys.readouterr().err == ""


def test_prepare_output_refuses_a_parent_that_is_a_file(tmp_path):
    (tmp_path / "plain").write_text("x")
    with pytest.raises(OutputPathError, match=r"'.*plain' is a file, not a directory"):
        prepare_output(tmp_path / "plain" / "deeper" / "x.json", "file", "-o", force=True)
    assert not (tmp_path / "plain" / "deeper").exists()


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux's /proc")
def test_prepare_output_refuses_a_directory_that_takes_no_files_even_for_root():
    # os.access says /proc is writable to root; creating a file there fails
    with pytest.raises(OutputPathError, match="cannot write in directory '/proc'"):
        prepare_output("/proc/x.json", "file", "-o", force=True)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_prepare_output_refuses_an_unwritable_directory(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        with pytest.raises(OutputPathError, match="is not writable"):
            prepare_output(locked / "x.json", "file", "-o", force=True)
        with pytest.raises(OutputPathError, match="cannot create directory"):
            prepare_output(locked / "new" / "x.json", "file", "-o", force=True)
    finally:
        locked.chmod(0o755)


def test_read_npz_reads_every_array_and_names_a_damaged_file(tmp_path):
    good = tmp_path / "a.npz"
    np.savez(good, x=np.arange(3), y=np.ones((2, 2)))
    arrays = read_npz(good)
    assert sorted(arrays) == ["x", "y"] and arrays["x"].tolist() == [0, 1, 2]
    data = good.read_bytes()
    for name, content in (("cut.npz", data[: len(data) // 2]), ("text.npz", b"not a zip")):
        (tmp_path / name).write_bytes(content)
        with pytest.raises(ValueError, match=f"{name}': unreadable"):
            read_npz(tmp_path / name)
    np.save(tmp_path / "one.npy", np.zeros(2))
    with pytest.raises(ValueError, match="not an .npz archive"):
        read_npz(tmp_path / "one.npy")
    with pytest.raises(ValueError, match="no such file"):
        read_npz(tmp_path / "none.npz")


def _refuse_constant(name):
    raise ValueError(f"not strict JSON: {name}")


def test_json_is_strict_with_null_for_values_that_are_not_finite(tmp_path):
    doc = {
        "mean": float("nan"),
        "ci95": (float("-inf"), np.float32(0.5)),
        "n": np.int64(3),
        "x": np.float64(math.inf),
        4: [1.5, None],
    }
    want = {"mean": None, "ci95": [None, 0.5], "n": 3, "x": None, "4": [1.5, None]}
    assert json.loads(to_json(doc), parse_constant=_refuse_constant) == want
    write_json_atomic(doc, tmp_path / "d.json")
    text = (tmp_path / "d.json").read_text()
    assert json.loads(text, parse_constant=_refuse_constant) == want and text.endswith("}\n")


def test_a_name_of_the_longest_legal_length_is_written_and_a_longer_path_is_named(tmp_path):
    from uavmeta.runner.jobs import create_run_dir

    longest = "r" * 255  # the file system's limit; temporary names must stay within it
    run = prepare_output(tmp_path / longest, "dir", "--out", force=False)
    create_run_dir(run, {"run.json": b"{}"})
    write_json_atomic({"a": 1}, run / ("f" * 250 + ".json"))
    assert sorted(p.name for p in tmp_path.iterdir()) == [longest]
    too_long = tmp_path.joinpath(*["d" * 200] * 30, "x.json")  # past PATH_MAX
    with pytest.raises(OutputPathError, match="-o '.*': File name too long"):
        prepare_output(too_long, "file", "-o", force=False)


def test_a_progress_bar_in_a_log_writes_whole_lines(capsys):
    # tqdm's redraws begin with a carriage return: a log file got one endless line
    # (trial 28). Under pytest stderr is captured, as a log file is: not a terminal.
    from uavmeta._terminal import progress_bar

    for _ in progress_bar(range(3), desc="train vdrl", unit="it"):
        pass
    err = capsys.readouterr().err
    assert "\r" not in err and err.endswith("\n"), repr(err)
    lines = err.splitlines()
    assert lines[0].startswith("train vdrl:   0%") and "3/3" in lines[-1], lines


def test_a_progress_bar_in_a_log_is_not_redrawn_sooner_than_its_interval():
    # tqdm's monitor thread redraws a bar that has not been drawn for `maxinterval`
    # (10 s by default), so a log got a line every 10-20 s, not every 30 (trial 31)
    from uavmeta._terminal import LOG_INTERVAL_S, progress_bar

    bar = progress_bar(total=3)
    try:
        assert bar.mininterval == LOG_INTERVAL_S and bar.maxinterval >= LOG_INTERVAL_S
    finally:
        bar.close()


def test_a_table_printed_to_a_pipe_keeps_its_words_whole(capsys):
    # rich gave a file or pipe 80 columns: adapt-compare's table split
    # "convergence_iteration" and "20.0" across lines (trial 28)
    from rich.table import Table

    from uavmeta._terminal import table_console

    table = Table(title="comparison")
    for name in ("quantity", "A mean [95% CI]", "B mean [95% CI]", "A - B [95% CI]", "A / B"):
        table.add_column(name)
    table.add_row("convergence_iteration", "20.0 [12.5, 27.5]", "40.0 [30.1, 49.9]",
                  "-20.0 [-31.2, -8.8]", "0.500 [0.350, 0.700]")  # fmt: skip
    table_console().print(table)
    out = capsys.readouterr().out
    assert "convergence_iteration" in out and "-20.0 [-31.2, -8.8]" in out, out


def test_a_file_system_without_locks_runs_unlocked_and_says_so_once(tmp_path, monkeypatch, capsys):
    # Lustre without -o flock: every run ended in a 60-line traceback of ENOSYS (trial 39)
    import errno
    import fcntl

    from uavmeta import _io
    from uavmeta.runner.jobs import in_use, run_dir_lock

    def no_locks(fd, op):
        raise OSError(errno.ENOSYS, "Function not implemented")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    monkeypatch.setattr(_io, "_warned_no_locks", set())
    out = tmp_path / "runs" / ".run.x8q1.tmp"  # a run being made names the runs' folder
    out.mkdir(parents=True)
    with run_dir_lock(out):
        assert not in_use(out)
    with _io.exclusive_lock(tmp_path / "cache.lock"):
        pass
    err = capsys.readouterr().err
    runs = str(tmp_path / "runs")
    assert err == (
        f"note: the file system of {runs!r} has no file locks (Function not implemented): "
        "two uavmeta processes using it at once are not kept apart\n"
        f"note: the file system of {str(tmp_path)!r} has no file locks (Function not "
        "implemented): two uavmeta processes using it at once are not kept apart\n"
    )


def test_a_lock_error_other_than_no_locks_is_raised(tmp_path, monkeypatch):
    import errno
    import fcntl

    from uavmeta._io import exclusive_lock

    def bad_descriptor(fd, op):
        raise OSError(errno.EBADF, "Bad file descriptor")

    monkeypatch.setattr(fcntl, "flock", bad_descriptor)
    with pytest.raises(OSError, match="Bad file descriptor"), exclusive_lock(tmp_path / "x"):
        pass


def test_a_parquet_file_in_a_folder_whose_name_is_not_utf8_is_read(tmp_path):
    # pyarrow encodes a path as UTF-8: `evaluate` of a run in "lat\xe9" (a name made on
    # a Latin-1 system) failed with "surrogates not allowed" (trial 39)
    import pandas as pd

    from uavmeta._io import parquet_bytes, read_parquet

    folder = tmp_path / os.fsdecode(b"lat\xe9")
    folder.mkdir()
    table = pd.DataFrame({"seed": [0, 1], "G": [0.5, 0.25]})
    write_bytes_atomic(parquet_bytes(table), folder / "metrics.parquet")
    pd.testing.assert_frame_equal(read_parquet(folder / "metrics.parquet"), table)
    assert list(read_parquet(folder / "metrics.parquet", columns=["G"]).columns) == ["G"]


def test_an_error_without_errno_keeps_its_message_through_an_atomic_write(tmp_path):
    # a writer's own OSError("...") came out as "[Errno None] None: PATH" (trial 40)
    from uavmeta._io import write_atomic

    def refuse(fh):
        raise OSError("cannot write mode RGBA as JPEG")

    with pytest.raises(OSError, match="^cannot write mode RGBA as JPEG$"):
        write_atomic(tmp_path / "x.jpg", refuse)

    def full(fh):
        raise OSError(27, "File too large")

    with pytest.raises(OSError, match="File too large: '.*x.bin'"):  # errno: the path named
        write_atomic(tmp_path / "x.bin", full)
    assert list(tmp_path.iterdir()) == []
