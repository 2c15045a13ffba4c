"""Box geometry: corners, projection on real tracking labels, analytic IoUs, rigid motion."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kitti_prep.errors import ShapeError
from kitti_prep.evaluate.boxes import (
    Box3D,
    bev_corners,
    bev_iou,
    box2d_iou_matrix,
    box_corners,
    convex_intersection_area,
    iou_3d,
    mask_bbox,
    motion_between,
    project_box,
    transform_box,
)
from kitti_prep.io.images import png_size
from kitti_prep.io.tracking import (
    RIGID_TYPES,
    calib_path,
    image_path,
    label_path,
    read_tracking_calib,
    read_tracking_labels,
)

VAN = Box3D(np.array([2.0, 1.823255, 4.433886]), np.array([-4.552284, 1.858523, 13.410495]),
            -2.115488)


def box(l=4.0, w=2.0, h=1.5, x=0.0, y=1.0, z=10.0, ry=0.0):
    return Box3D(np.array([h, w, l]), np.array([x, y, z]), ry)


def shift_along_length(b, d):
    T = np.eye(4)
    T[:3, 3] = d * np.array([np.cos(b.rotation_y), 0.0, -np.sin(b.rotation_y)])
    return transform_box(b, T)


def test_box_corners_bottom_face_at_location_y():
    c = box_corners(VAN)
    np.testing.assert_allclose(c[:4, 1], VAN.location[1])
    np.testing.assert_allclose(c[4:, 1], VAN.location[1] - 2.0)
    np.testing.assert_allclose(c[:4].mean(axis=0), VAN.location)
    np.testing.assert_allclose(np.linalg.norm(c[0] - c[3]), 4.433886)  # length along the heading
    np.testing.assert_allclose(np.linalg.norm(c[0] - c[1]), 1.823255)


def test_project_box_reproduces_the_worked_van_example(shared_data):
    P2 = read_tracking_calib(shared_data / "kitti_tracking/training/calib/0001.txt")["P2"]
    # docs/kitti_formats.md §4.4: (297.3, 163.6, 455.3, 294.2), the label has (296.7, 161.8, 455.2, 292.4)
    np.testing.assert_allclose(project_box(VAN, P2), [297.3, 163.6, 455.3, 294.2], atol=0.06)


@pytest.mark.parametrize("sequence, frame", [("0001", 10), ("0016", 2)])
def test_project_box_matches_real_labelled_2d_boxes(shared_data, sequence, frame):
    root = shared_data / "kitti_tracking"
    P2 = read_tracking_calib(calib_path(root, sequence))["P2"]
    size = png_size(image_path(root, sequence, frame))
    labels = [lab for lab in read_tracking_labels(label_path(root, sequence), keep_dont_care=False)
              if lab.truncated == 0 and lab.occluded == 0 and lab.type in RIGID_TYPES]
    assert len(labels) > 100
    dev = np.array([np.abs(project_box(Box3D.from_label(lab), P2, size) - lab.bbox).max()
                    for lab in labels])
    assert np.median(dev) < 1.0 and np.percentile(dev, 95) < 3.0 and dev.max() < 8.0
    # the location as the gravity centre instead of the bottom centre misses by far
    lab = labels[0]
    wrong = Box3D(lab.dimensions, lab.location + [0, lab.dimensions[0] / 2, 0], lab.rotation_y)
    assert np.abs(project_box(wrong, P2, size) - lab.bbox).max() > 10


def test_bev_iou_of_a_box_shifted_along_its_length_is_analytic():
    b = box(l=4.0, w=2.0, ry=0.7)
    moved = shift_along_length(b, 1.0)
    assert bev_iou(b, moved) == pytest.approx(3 / 5)  # overlap 3 x 2 over 8 + 8 - 6
    assert iou_3d(b, moved) == pytest.approx(3 / 5)
    assert bev_iou(b, b) == pytest.approx(1.0) and iou_3d(b, b) == pytest.approx(1.0)


def test_iou_3d_with_vertical_offset_and_rotation():
    b = box(h=2.0)
    up = Box3D(b.dimensions, b.location - [0, 1.0, 0], b.rotation_y)  # half the height overlaps
    assert bev_iou(b, up) == pytest.approx(1.0)
    assert iou_3d(b, up) == pytest.approx(1 / 3)  # 8 / (16 + 16 - 8)
    square = box(l=2.0, w=2.0)
    turned = Box3D(square.dimensions, square.location, np.pi / 4)
    # a square and the same square turned by 45 degrees: the octagon of area 8 (sqrt 2 - 1)
    inter = 8 * (np.sqrt(2) - 1)
    assert bev_iou(square, turned) == pytest.approx(inter / (8 - inter))
    far = box(x=10.0)
    assert bev_iou(b, far) == 0.0 and iou_3d(b, far) == 0.0


def test_convex_intersection_area_either_orientation():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], float)
    other = sq + 1.0
    assert convex_intersection_area(sq, other) == pytest.approx(1.0)
    assert convex_intersection_area(sq[::-1], other) == pytest.approx(1.0)
    assert convex_intersection_area(sq, sq + 5) == 0.0


@settings(max_examples=40, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi), st.floats(-20, 20), st.floats(-5, 5))
def test_motion_between_moves_a_box_onto_another(ry_a, ry_b, dx, dz):
    a = box(ry=ry_a)
    b = Box3D(a.dimensions, a.location + [dx, 0.3, dz], ry_b)
    moved = transform_box(a, motion_between(a, b))
    np.testing.assert_allclose(moved.location, b.location, atol=1e-9)
    np.testing.assert_allclose(bev_corners(moved), bev_corners(b), atol=1e-9)
    assert iou_3d(moved, b) == pytest.approx(1.0)


def test_transform_box_rejects_non_4x4():
    with pytest.raises(ShapeError, match="box transform"):
        transform_box(VAN, np.eye(3))
    with pytest.raises(ShapeError, match="projection matrix"):
        project_box(VAN, np.eye(3))


def test_box2d_iou_matrix_and_mask_bbox():
    a = np.array([[0, 0, 10, 10], [5, 5, 15, 15]], float)
    iou = box2d_iou_matrix(a, a[:1])
    np.testing.assert_allclose(iou[:, 0], [1.0, 25 / 175])
    mask = np.zeros((6, 8), bool)
    mask[2:4, 3:7] = True
    np.testing.assert_array_equal(mask_bbox(mask), [3, 2, 6, 3])
    assert mask_bbox(np.zeros((3, 3), bool)) is None
