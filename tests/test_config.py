import pytest

from kitti_prep.stages.pipeline_config import available_pipelines, load_pipeline, parse_pipeline
from kitti_prep.errors import ConfigError
from kitti_prep.stages.registry import TaskContext, make_stages


MIN_STAGES = [{"name": "decode"}, {"name": "triplets"}]


def test_every_split_pipeline_is_installed_and_valid():
    assert available_pipelines() == ["eigen_test", "flow2015", "flow2015_multiview",
                                     "flow2015_tracking", "odometry", "raw", "tracking"]
    for name in available_pipelines():
        cfg = load_pipeline(name)
        assert cfg.name == name and [s["name"] for s in cfg.stages][-1] == "resize"
        assert cfg.stage("resize") == {"size": [192, 640]}


def test_config_hash_changes_with_any_parameter():
    a = load_pipeline("raw")
    assert a.hash() == load_pipeline("raw").hash()
    assert a.with_stage_params("resize", size=[96, 320]).hash() != a.hash()


def test_load_pipeline_from_a_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\nreader = "odometry"\n[[stages]]\nname = "decode"\n'
                    '[[stages]]\nname = "triplets"\n')
    assert load_pipeline(path).reader == "odometry"


@pytest.mark.parametrize(
    "data, match",
    [
        ({"name": "x", "reader": "nope"}, "unknown reader 'nope'; choose one of flow2015"),
        ({"name": "x", "reader": "raw", "colour": 1}, r"unknown key\(s\) colour; valid keys are"),
        ({"reader": "raw"}, "name = None is not allowed; name must be a string"),
        ({"name": "x", "reader": "raw", "stages": [{"size": 1}]}, r"unknown stage None \(stage 1\)"),
        ({"name": "x", "reader": "raw", "stages": MIN_STAGES, "shards": {"codec": "x"}}, r"\[shards\]: unknown key\(s\) codec"),
        ({"name": "x", "reader": "raw", "stages": MIN_STAGES, "assign": {"val_fraction": 2}}, "val_fraction = 2 is not allowed; val_fraction must be a number in"),
        ({"name": "x", "reader": "raw", "stages": MIN_STAGES, "shards": {"frames_per_shard": 2}}, "frames_per_shard must be"),
    ],
)
def test_parse_pipeline_errors_name_the_key(data, match):
    with pytest.raises(ConfigError, match=match):
        parse_pipeline(data, "test.toml")


def test_load_pipeline_unknown_split_lists_the_valid_ones():
    with pytest.raises(ConfigError, match="unknown split 'kitti'; choose one of eigen_test, flow2015, flow2015_multiview"):
        load_pipeline("kitti")


def test_load_pipeline_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_pipeline(tmp_path / "gone.toml")


def test_load_pipeline_bad_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("name = \n")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_pipeline(path)


def test_with_stage_params_unknown_stage():
    with pytest.raises(ConfigError, match="has no stage 'warp'"):
        load_pipeline("raw").with_stage_params("warp", x=1)


@pytest.mark.parametrize(
    "stages, match",
    [
        ([{"name": "colourise"}], "unknown stage 'colourise'; valid stages are decode, egomotion"),
        ([{"name": "triplets", "gap": 2}], r"stage 'triplets': unknown parameter\(s\) gap; valid: none"),
        ([{"name": "resize", "size": [1]}], "size must be"),
        ([{"name": "egomotion", "source": "imu"}], "unknown source 'imu'"),
        ([{"name": "egomotion", "source": "gt", "window": 3}], r"unknown parameter\(s\) window"),
        ([{"name": "decode", "fast": True}], r"unknown parameter\(s\) fast; valid: gt, prefetch"),
    ],
)
def test_make_stages_rejects_unknown_names_and_parameters(stages, match):
    with pytest.raises(ConfigError, match=match):
        make_stages(TaskContext(), stages)


def test_reader_option_kinds_cover_exactly_each_readers_keywords():
    import inspect

    from kitti_prep.stages.config_types import READER_OPTIONS
    from kitti_prep.io import eigen_test, flow2015, flow2015_tracking, odometry, raw, tracking_split

    listers = {"flow2015": flow2015.sequences, "flow2015_multiview": flow2015.multiview_sequences,
               "raw": raw.sequences, "odometry": odometry.sequences,
               "tracking": tracking_split.sequences, "flow2015_tracking": flow2015_tracking.sequences,
               "eigen_test": eigen_test.sequences}
    assert set(READER_OPTIONS) == set(listers)
    for reader, lister in listers.items():
        assert set(READER_OPTIONS[reader]) == set(inspect.signature(lister).parameters) - {"root"}
