"""Same seed, same bytes; different seed, different world."""

import pytest

from kitti_prep.errors import ConfigError
from kitti_prep.synth import generate

SMALL = (60, 200)


def _tree(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("split", ["raw", "flow2015", "odometry"])
def test_generate_is_byte_identical_for_a_seed(tmp_path, split):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    generate(split, a, seed=7, sequences=1, frames=3, size=SMALL)
    generate(split, b, seed=7, sequences=1, frames=3, size=SMALL)
    ta, tb = _tree(a), _tree(b)
    assert list(ta) == list(tb) and len(ta) > 10
    assert all(ta[k] == tb[k] for k in ta), [k for k in ta if ta[k] != tb[k]]
    generate(split, c, seed=8, sequences=1, frames=3, size=SMALL)
    tc = _tree(c)
    images = [k for k in ta if k.endswith(".png")]
    assert all(ta[k] != tc[k] for k in images)


@pytest.mark.parametrize("split", ["raw", "flow2015", "tracking", "flow2015_tracking"])
def test_generate_gives_the_same_bytes_with_worker_processes(tmp_path, split):
    frames = 12 if split == "flow2015_tracking" else 3
    report_1 = generate(split, tmp_path / "one", seed=3, sequences=3, frames=frames, size=SMALL)
    report_2 = generate(split, tmp_path / "two", seed=3, sequences=3, frames=frames, size=SMALL,
                        workers=2)
    one, two = _tree(tmp_path / "one"), _tree(tmp_path / "two")
    assert list(one) == list(two) and len(one) > 30
    assert [k for k in one if one[k] != two[k]] == []
    for field in ("sequences", "sequence_frames", "images", "detections", "clean_detections",
                  "missed", "spurious", "files"):
        assert getattr(report_1, field) == getattr(report_2, field), field
    assert report_2.render_cpu_s > 0 and report_2.cpu_s >= report_2.render_cpu_s


@pytest.mark.parametrize("workers", [0, -1, 1.5])
def test_generate_refuses_a_bad_worker_count(tmp_path, workers):
    with pytest.raises(ConfigError, match=f"synth workers must be a whole number >= 1, got {workers}"):
        generate("raw", tmp_path / "t", sequences=1, frames=3, size=SMALL, workers=workers)
    assert not (tmp_path / "t").exists()
