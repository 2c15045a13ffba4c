"""Full disk, read-only output, two builds into one folder: one clear line, nothing passed off
as complete, and a rerun (with space) that finishes with the uninterrupted build's bytes."""

from __future__ import annotations

import errno
import signal
import subprocess
import sys
import time

import pytest

from .reliability_helpers import (ENV, REPO, cli_args, cli_command, leftovers, output_files,
                                 run_cli, seed_created)
from kitti_prep.cli import main
from kitti_prep.shards import Manifest, verify


def _mount(*args: str) -> bool:
    return subprocess.run(["mount", *args], capture_output=True).returncode == 0


@pytest.fixture
def tmpfs(tmp_path):
    """``mount(size_mb)`` mounts a tmpfs of that size and returns it (skip where mount fails)."""
    mounted = []

    def mount(size_mb: int):
        path = tmp_path / f"fs{len(mounted)}"
        path.mkdir()
        if not _mount("-t", "tmpfs", "-o", f"size={size_mb}m", "tmpfs", str(path)):
            pytest.skip("cannot mount a tmpfs here (needs root); the injected faults still run")
        mounted.append(path)
        return path

    yield mount
    for path in mounted:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def _one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_build_full_disk_refuses_with_one_line_and_rerun_with_space_finishes(
        odo_tree, odo_pipeline, reference, tmpfs):
    disk = tmpfs(16)  # room for two of the five 6 MB shards
    out = disk / "out"
    seed_created(reference, out)
    args = cli_args(odo_tree, out, split=odo_pipeline)
    proc = run_cli(*args)
    line = _one_line(proc.stderr)
    assert proc.returncode == 2
    assert line.startswith("kitti-prep: error: no space left on device in output folder ")
    assert str(out) in line and "run the same command again" in line
    # nothing passed off as complete: no manifest; every shard present is whole and listed
    assert not (out / "manifest.json").exists() and leftovers(out) == []
    finished = sorted(p.name for p in out.glob("shard-*.h5"))
    assert finished and len(finished) < 5
    for name in finished:
        assert Manifest.read(out / name.replace(".h5", ".json")).shards[0].file == name
    assert _mount("-o", "remount,size=64m", str(disk))
    proc = run_cli(*args)
    assert proc.returncode == 0, proc.stderr
    assert output_files(out) == output_files(reference)
    assert leftovers(out) == [] and verify(out).ok


def test_build_injected_enospc_in_a_partial_manifest_is_one_line(odo_tree, odo_pipeline,
                                                                 reference, tmp_path,
                                                                 monkeypatch, capsys):
    """Without a small disk (runs anywhere): the third task's partial manifest hits ENOSPC."""
    from kitti_prep.shards import manifest as manifest_module

    original_write = manifest_module.Manifest.write

    def write(self, path, timings=True):
        if str(path).endswith("shard-00002.json"):
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return original_write(self, path, timings)

    monkeypatch.setattr(manifest_module.Manifest, "write", write)
    out = tmp_path / "out"
    seed_created(reference, out)
    args = cli_args(odo_tree, out, split=odo_pipeline)
    assert main(args) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"no space left on device in output folder {out}" in line
    assert not (out / "manifest.json").exists() and leftovers(out) == []
    assert sorted(p.name for p in out.glob("shard-*.json")) == ["shard-00000.json",
                                                                  "shard-00001.json"]
    monkeypatch.setattr(manifest_module.Manifest, "write", original_write)
    assert main(args) == 0
    assert output_files(out) == output_files(reference)


def _cli_with(patch: str, *args: str) -> subprocess.CompletedProcess:
    """The command line in a fresh process after running ``patch`` (Python) in it: a failed
    HDF5 write poisons its process (h5py#914), which then leaves with os._exit."""
    code = (f"import sys\n{patch}\nfrom kitti_prep.cli import main\n"
            f"sys.exit(main({list(args)!r}))\n")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=ENV, cwd=REPO, timeout=120)


INJECT_ENOSPC = """
import errno
from kitti_prep.shards import writer
real_add, calls = writer.ShardWriter.add, []
def add(self, triplet):
    calls.append(1)
    if len(calls) == 3:
        raise OSError(errno.ENOSPC, "No space left on device")
    return real_add(self, triplet)
writer.ShardWriter.add = add
"""


def test_build_injected_enospc_while_writing_a_shard_leaves_no_temporary(odo_tree, odo_pipeline,
                                                                         tmp_path):
    out = tmp_path / "out"
    proc = _cli_with(INJECT_ENOSPC, *cli_args(odo_tree, out, split=odo_pipeline))
    assert proc.returncode == 2, proc.stderr
    assert f"no space left on device in output folder {out}" in _one_line(proc.stderr)
    assert list(out.glob("shard-*")) == [] and leftovers(out) == []


def test_build_disk_full_inside_hdf5_is_one_line_not_a_crash(odo_tree, odo_pipeline, reference,
                                                              tmpfs):
    """The free-space check bypassed, so that HDF5 itself hits ENOSPC mid-shard."""
    disk = tmpfs(16)
    out = disk / "out"
    seed_created(reference, out)
    args = cli_args(odo_tree, out, split=odo_pipeline)
    proc = _cli_with("import kitti_prep.build.output_folder as of\n"
                     "of.check_free_space = lambda *a, **k: None", *args)
    assert proc.returncode == 2, proc.stderr  # not 139 (SIGSEGV)
    assert f"no space left on device in output folder {out}" in _one_line(proc.stderr)
    assert not (out / "manifest.json").exists() and leftovers(out) == []
    assert _mount("-o", "remount,size=64m", str(disk))
    assert run_cli(*args).returncode == 0
    assert output_files(out) == output_files(reference) and verify(out).ok


@pytest.mark.parametrize("exists", [False, True], ids=["new-folder", "existing-folder"])
def test_build_read_only_output_is_one_line(odo_tree, tmpfs, exists):
    disk = tmpfs(4)
    if exists:
        (disk / "out").mkdir()
    assert _mount("-o", "remount,ro", str(disk))
    proc = run_cli(*cli_args(odo_tree, disk / "out"))
    assert proc.returncode == 2
    line = _one_line(proc.stderr)
    assert f"output folder {disk / 'out'} is on a read-only file system" in line
    assert sorted(p.name for p in disk.rglob("*")) == (["out"] if exists else [])


def test_build_forbidden_output_is_one_line(odo_tree, tmp_path, monkeypatch, capsys):
    """Root ignores permissions, so the EACCES of a non-root user is injected."""
    import os

    real_open = os.open

    def deny(path, *a, **k):
        if str(path).endswith(".lock"):
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real_open(path, *a, **k)

    monkeypatch.setattr(os, "open", deny)
    out = tmp_path / "out"
    assert main(cli_args(odo_tree, out)) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"no permission to write in output folder {out}" in line


def test_build_second_build_into_the_same_folder_refuses(odo_tree, odo_pipeline, reference,
                                                         tmp_path, capsys):
    out = tmp_path / "out"
    seed_created(reference, out)
    args = cli_args(odo_tree, out, split=odo_pipeline)
    first = subprocess.Popen(cli_command(*args), env=ENV, cwd=REPO, stderr=subprocess.PIPE,
                             text=True)
    try:
        deadline = time.monotonic() + 60
        while not (out / ".lock").exists():
            assert first.poll() is None and time.monotonic() < deadline, "first build never started"
            time.sleep(0.005)
        first.send_signal(signal.SIGSTOP)  # hold the lock: a fast first build could finish first
        code = main(args)
        line = _one_line(capsys.readouterr().err)
    finally:
        first.send_signal(signal.SIGCONT)
        _, err = first.communicate(timeout=120)
    assert code == 2
    assert f"output folder {out} is in use by another build" in line
    assert f"pid {first.pid}" in line
    assert first.returncode == 0, err
    assert output_files(out) == output_files(reference) and leftovers(out) == []


@pytest.mark.parametrize("exc, expected", [
    (OSError(errno.ENOSPC, "No space left on device"), "no space left on device in output folder"),
    (RuntimeError("Can't close dataset (file write failed: ..., errno = 28, error message = "
                  "'No space left on device')"), "no space left on device in output folder"),
    (OSError(errno.EROFS, "Read-only file system"), "is on a read-only file system"),
    (PermissionError(errno.EACCES, "Permission denied"), "no permission to write in output"),
    (OSError(errno.EIO, "Input/output error"), None),
    (ValueError("unrelated"), None),
])
def test_output_error_names_the_folder_and_the_cause(tmp_path, exc, expected):
    from kitti_prep.build.output_folder import output_error

    error = output_error(tmp_path, exc)
    if expected is None:
        assert error is None
    else:
        assert expected in str(error) and str(tmp_path) in str(error)


def test_check_free_space_refuses_with_the_sizes(tmp_path):
    import shutil

    from kitti_prep.errors import ShardError
    from kitti_prep.build.output_folder import check_free_space

    free = shutil.disk_usage(tmp_path).free
    check_free_space(tmp_path, need=1000)
    with pytest.raises(ShardError, match=r"no space left on device in output folder .*: the next "
                                         r"shard needs about [\d.]+ MB, [\d.]+ MB are free"):
        check_free_space(tmp_path, need=free, reserved=free)
