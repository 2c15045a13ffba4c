"""Argument checks of generate() and the kitti-prep synth command."""

import json

import pytest

from kitti_prep.cli import main
from kitti_prep.errors import ConfigError, ShapeError
from kitti_prep.synth import generate
from kitti_prep.synth.write_flow2015 import multiview_indices


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(split="kitti"), "unknown synthetic split 'kitti'"),
        (dict(split="raw", frames=2), "at least 3"),
        (dict(split="flow2015", frames=22), "at most 21"),
        (dict(split="raw", sequences=0), "at least 1"),
        (dict(split="odometry", sequences=101), "two digits"),
        (dict(split="raw", mask_noise=-1.0), "mask noise"),
    ],
)
def test_generate_rejects_bad_arguments(tmp_path, kwargs, match):
    split = kwargs.pop("split")
    with pytest.raises(ConfigError, match=match):
        generate(split, tmp_path, **kwargs)


def test_generate_rejects_tiny_size(tmp_path):
    with pytest.raises(ShapeError, match="at least 16 pixels"):
        generate("raw", tmp_path, size=(8, 100))


def test_multiview_indices_rejects_too_few_frames():
    with pytest.raises(ConfigError, match="3 to 21 frames"):
        multiview_indices(2)


def test_cli_synth_writes_split_and_reports_json(tmp_path, capsys):
    rc = main(["synth", "--split", "odometry", "--out", str(tmp_path), "--frames", "3", "--size", "40x120",
               "--json", "-q"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    assert report["sequences"] == ["00"] and report["frames"] == 3
    assert (tmp_path / "sequences/00/image_2/000002.png").is_file()
    assert (tmp_path / "synth_gt/README.md").is_file()


def test_cli_synth_renders_with_worker_processes(tmp_path, capsys):
    rc = main(["synth", "--split", "raw", "--out", str(tmp_path), "--sequences", "2", "--frames",
               "3", "--size", "40x120", "--workers", "2", "--json", "-q"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    assert len(report["sequences"]) == 2 and report["sequence_frames"] == [3, 3]


def test_cli_synth_refuses_a_bad_worker_count_in_one_line(tmp_path, capsys):
    assert main(["synth", "--split", "raw", "--out", str(tmp_path / "t"), "--workers", "0",
                 "-q"]) == 2
    err = capsys.readouterr().err
    assert "synth workers must be a whole number >= 1, got 0" in err and err.count("\n") == 1


def test_cli_synth_rejects_bad_size(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--split", "raw", "--out", str(tmp_path), "--size", "big"])
    assert exc.value.code == 2
    assert "HEIGHTxWIDTH" in capsys.readouterr().err


def test_cli_synth_reports_config_errors_in_one_line(tmp_path, capsys):
    assert main(["synth", "--split", "raw", "--out", str(tmp_path), "--frames", "1", "-q"]) == 2
    assert "at least 3" in capsys.readouterr().err


def test_generate_rejects_negative_testing_scenes(tmp_path):
    with pytest.raises(ConfigError, match="testing scenes must be >= 0"):
        generate("flow2015", tmp_path, testing=-1, size=(40, 120))
