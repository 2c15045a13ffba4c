"""Stereo hints (semi-global matching) and L_hint: exact shifts, flips, real KITTI, the loss."""

import numpy as np
import pytest
import torch

from kitti_prep.errors import ConfigError, ShapeError
from kitti_prep.train.data import flip_sample
from kitti_prep.train.hints import sgbm_disparity, stereo_hints
from kitti_prep.train.losses import hint_loss, stereo_error
from kitti_prep.train.loss_weights import stage_weights


def _textured_pair(shift: int, h: int = 48, w: int = 160, seed: int = 0):
    """A blocky random texture seen by a rectified pair at one disparity: left(u) = right(u - d)."""
    rng = np.random.default_rng(seed)
    wide = np.kron(rng.integers(0, 256, (h // 4, (w + shift) // 4 + 1, 3)),
                   np.ones((4, 4, 1))).astype(np.uint8)[:h]
    right = np.ascontiguousarray(wide[:, shift:shift + w])
    left = np.ascontiguousarray(wide[:, :w])
    return left, right


def test_sgbm_finds_an_exact_shift_also_in_the_left_columns():
    left, right = _textured_pair(12)
    d = sgbm_disparity(left, right, max_disparity=48)
    assert d.shape == left.shape[:2] and d.dtype == np.float32
    inner = d[4:-4, 16:-4]
    assert np.mean(np.abs(inner - 12) < 1) > 0.95
    # OpenCV alone leaves the first numDisparities columns without a disparity
    assert np.mean(d[4:-4, 16:48] > 0) > 0.9


def test_sgbm_rejects_images_of_different_sizes():
    left, right = _textured_pair(4)
    with pytest.raises(ShapeError, match=r"two \(H, W, 3\) images of one size.*\(48, 159, 3\)"):
        sgbm_disparity(left, right[:, 1:], 32)


def _sample(shift: int) -> dict:
    left, right = _textured_pair(shift)
    return {"left": np.stack([left] * 3), "right": np.stack([right] * 3),
            "K": np.array([[100.0, 0, 80], [0, 100.0, 24], [0, 0, 1]], np.float32),
            "baseline": np.float32(0.5), "T_src_tgt": np.stack([np.eye(4)] * 2),
            "instances": np.zeros((3, 48, 160), np.uint8), "instance_class": np.zeros(4)}


def _hints(sample: dict) -> np.ndarray:
    left = torch.from_numpy(sample["left"][1:2])
    right = torch.from_numpy(sample["right"][1:2])
    base = torch.tensor([float(sample["baseline"])])
    return stereo_hints(left, right, base, torch.tensor([48.0]))[0, 0].numpy()


@pytest.mark.parametrize("mode", ["none", "swap", "mirror"])
def test_hints_keep_the_sign_and_geometry_of_a_flipped_sample(mode):
    """A swapped sample is an ordinary pair (positive disparity); a mirrored one has its second
    camera on the left, so its disparity is negative: left(u) = right(u + d)."""
    s = flip_sample(_sample(10), mode)
    hint = _hints(s)
    sign = -1.0 if mode == "mirror" else 1.0
    inner = hint[4:-4, 20:-20]
    assert np.mean(np.abs(inner - sign * 10) < 1) > 0.9
    warped, valid = stereo_error(
        torch.from_numpy(s["left"][1]).permute(2, 0, 1)[None].float() / 255,
        torch.from_numpy(s["right"][1]).permute(2, 0, 1)[None].float() / 255,
        torch.from_numpy(hint)[None, None])
    hinted = valid & (torch.from_numpy(hint) != 0)[None, None]
    assert float(warped[hinted].mean()) < 0.02


def test_hints_of_a_real_kitti_pair_match_the_ground_truth(shared_data):
    """Scene flow 2015 training pair 000046_10 at full size: most GT pixels get a hint, and
    few hints are D1 outliers (> 3 px and > 5 %): 97 % and 1.9 % measured."""
    from kitti_prep.io.gt import read_disparity
    from kitti_prep.io.images import read_rgb

    folder = shared_data / "kitti_scene_flow_2015" / "training"
    left = read_rgb(folder / "image_2" / "000046_10.png")
    right = read_rgb(folder / "image_3" / "000046_10.png")
    gt, valid = read_disparity(folder / "disp_occ_0" / "000046_10.png")
    hint = sgbm_disparity(left, right, 0.3 * left.shape[1])
    hinted = valid & (hint > 0)
    assert hinted.sum() > 0.9 * valid.sum()
    err = np.abs(hint[hinted] - gt[hinted])
    outliers = np.mean((err > 3) & (err > 0.05 * gt[hinted]))
    assert outliers < 0.05


def test_hint_loss_applies_where_the_hint_explains_the_image_better():
    error = torch.tensor([[[[0.2, 0.1, 0.3, 0.4]]]])
    valid = torch.tensor([[[[True, True, True, False]]]])
    hint_error = torch.tensor([[[[0.1, 0.2, 0.1, 0.5]]]])
    hint_valid = torch.tensor([[[[True, True, False, True]]]])
    depth = torch.tensor([[[[5.0, 5.0, 5.0, 5.0]]]], requires_grad=True)
    hint_depth = torch.tensor([[[[3.0, 1.0, 1.0, 8.0]]]])
    loss = hint_loss(error, valid, hint_error, hint_valid, depth, hint_depth)
    # pixel 0: the hint is better; 1: worse; 2: no hint; 3: the prediction is out of view
    expected = (np.log1p(2.0) + np.log1p(3.0)) / 4
    assert float(loss.detach()) == pytest.approx(expected, rel=1e-6)
    loss.backward()
    assert depth.grad[0, 0, 0].tolist() == pytest.approx([1 / 12, 0.0, 0.0, -1 / 16], rel=1e-5)


def test_hint_loss_is_a_per_image_mean():
    ones = torch.ones(2, 1, 2, 2)
    yes = torch.ones(2, 1, 2, 2, dtype=torch.bool)
    depth = torch.stack([torch.full((1, 2, 2), 2.0), torch.full((1, 2, 2), 1.0)])
    loss = hint_loss(ones, yes, ones * 0, yes, depth, torch.ones(2, 1, 2, 2))
    assert float(loss) == pytest.approx(np.log1p(1.0) / 2, rel=1e-6)


def test_stage_weights_give_hints_to_the_depth_stages_only():
    assert stage_weights("depth").lambda_hint == 1.0
    assert stage_weights("joint", lambda_hint=0.5).lambda_hint == 0.5
    assert stage_weights("objmotion", lambda_hint=2.0).lambda_hint == 0.0
    with pytest.raises(ConfigError, match="lambda_hint must be >= 0, got -1"):
        stage_weights("depth", lambda_hint=-1.0)
