"""The vehicle-depth benchmark's scoring (tests/bench/bench_vehicle_depth.py) on analytic frames."""

import numpy as np
import pytest

FXB = 721.5 * 0.54  # fx * baseline of a KITTI image, px * m


@pytest.fixture()
def bench(load_bench):
    return load_bench("bench_vehicle_depth")


def _frame(vehicle_depth: float = 5.0):
    """A 60x80 frame at 30 m with a 20x30 vehicle at ``vehicle_depth`` (rows 20-39, cols 25-54)."""
    depth = np.full((60, 80), 30.0)
    vehicle = np.zeros((60, 80), bool)
    vehicle[20:40, 25:55] = True
    depth[vehicle] = vehicle_depth
    return depth, vehicle


def test_a_vehicle_predicted_six_percent_too_far_is_all_outliers_and_the_rest_none(bench):
    depth, vehicle = _frame()
    pred = depth.copy()
    pred[vehicle] *= 1.06  # disparity 77.9 px -> 73.5 px: 4.4 px and 5.7 % off
    got = bench.summarise([bench.score_frame(pred, depth, vehicle, np.zeros_like(vehicle), FXB)])
    assert got["moving"]["pixels"] == 600 and got["moving"]["D1"] == 100.0
    assert got["moving"]["too_far_share"] == 1.0
    assert got["moving"]["abs_rel"] == pytest.approx(0.06)
    assert got["moving"]["disparity_ratio_p10_p50_p90"] == [0.943] * 3
    assert got["moving"]["nearer_10m_D1"] == 100.0
    assert got["rest"] == {"pixels": 60 * 80 - 600, "D1": 0.0, "abs_rel": 0.0}
    assert got["parked"]["pixels"] == 0 and got["parked"]["D1"] is None


def test_interior_and_border_split_the_mask_by_a_9x9_erosion(bench):
    depth, vehicle = _frame()
    pred = depth.copy()
    pred[24:36, 29:51] *= 1.2  # exactly the eroded interior (4 px in from each side) too far
    c = bench.score_frame(pred, depth, np.zeros_like(vehicle), vehicle, FXB)["parked"]
    assert (c["inner"], c["border"]) == (12 * 22, 600 - 12 * 22)
    assert (c["inner_bad"], c["border_bad"]) == (12 * 22, 0)


def test_a_small_disparity_error_on_far_pixels_is_no_outlier(bench):
    depth, vehicle = _frame(vehicle_depth=40.0)  # disparity 9.7 px: 5 % is 0.5 px, under 3 px
    pred = depth * 1.2
    got = bench.summarise([bench.score_frame(pred, depth, vehicle, np.zeros_like(vehicle), FXB)])
    assert got["moving"]["D1"] == 0.0 and got["rest"]["D1"] == 0.0
    assert got["moving"]["too_far_share"] is None and got["moving"]["nearer_10m_D1"] is None


def test_pixels_without_ground_truth_are_not_scored(bench):
    depth, vehicle = _frame()
    depth[:10] = np.inf  # sky
    depth[10:12] = 90.0  # beyond 80 m
    got = bench.summarise([bench.score_frame(depth * 2, depth, vehicle, np.zeros_like(vehicle),
                                             FXB)])
    assert got["rest"]["pixels"] == 60 * 80 - 600 - 12 * 80


def test_every_must_be_positive(bench, capsys):
    with pytest.raises(SystemExit):
        bench.main(["--checkpoint", "c.pt", "--shards", "s", "--root", "r", "--every", "0"])
    assert "--every must be >= 1, got 0" in capsys.readouterr().err
