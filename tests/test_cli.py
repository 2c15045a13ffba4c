"""The command line: exit codes, one-line errors, build end to end."""

import json

import pytest

from .fake_kitti import make_odometry_tree
from kitti_prep.cli import main


def test_cli_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in ("build", "inspect", "show", "verify", "synth", "demo"):
        assert name in out


def test_cli_no_command_is_usage_error(capsys):
    assert main([]) == 2


def test_cli_bad_option_is_one_line_exit_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["build"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("kitti-prep: error:") and "--split" in err[-1]


def test_cli_build_missing_root_is_one_line_exit_2(tmp_path, capsys):
    code = main(["build", "--split", "odometry", "--root", str(tmp_path / "none"), "--out",
                 str(tmp_path / "o"), "-q"])
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err and "Traceback" not in err


@pytest.mark.parametrize("argv, option", [
    (["build", "--split", "odometry", "--root", "R", "--out", ""], "--out"),
    (["build", "--split", "odometry", "--root", "", "--out", "o"], "--root"),
    (["build", "--split", "odometry", "--root", "R", "--masks", ""], "--masks"),
    (["export", "--format", "sfmlearner", "b", "--out", ""], "--out"),
    (["verify", ""], "SHARDS"),
    (["show", "b", "-o", ""], "-o/--output"),
])
def test_cli_empty_path_is_a_usage_error_and_writes_nothing(tmp_path, monkeypatch, capsys, argv,
                                                            option):
    make_odometry_tree(tmp_path / "R", frames=6)
    monkeypatch.chdir(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"argument {option}: an empty value is not allowed" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_cli_build_odometry_with_gt_egomotion(tmp_path, capsys):
    root = make_odometry_tree(tmp_path / "odo", frames=5)
    code = main(["build", "--split", "odometry", "--root", str(root), "--out", str(tmp_path / "o"),
                 "--egomotion", "gt", "-q", "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["n_triplets"] == 3 and report["n_frames"] == 5


def test_cli_unexpected_error_keeps_traceback(monkeypatch):
    import kitti_prep.build.builder

    def boom(*a, **k):
        raise RuntimeError("bug")

    monkeypatch.setattr(kitti_prep.build.builder, "build", boom)
    with pytest.raises(RuntimeError):
        main(["build", "--split", "odometry", "--root", ".", "-q"])


def test_cli_leaves_with_os_exit_after_a_failed_hdf5_write(monkeypatch, capsys):
    """HDF5 segfaults when a file whose write failed is closed (h5py#914): exit hard instead."""
    import kitti_prep.cli as cli
    from kitti_prep.shards import files

    calls = []
    monkeypatch.setattr(files, "LEAKED_FILES", [object()])
    monkeypatch.setattr(cli.os, "_exit", lambda code: calls.append(code))
    main(["build", "--split", "odometry", "--root", "/nonexistent", "-q"])
    assert calls == [2]


@pytest.mark.parametrize("exc, failed", [
    (OSError(28, "No space left on device"), True),
    (RuntimeError("Can't close dataset (file write failed: errno = 28)"), True),
    (RuntimeError("a bug"), False),
    (ValueError("bad"), False),
])
def test_write_failure_detection(exc, failed):
    from kitti_prep.shards.files import is_write_failure

    assert is_write_failure(exc) is failed
