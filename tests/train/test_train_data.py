"""Flips keep the geometry exact, crops shift K, colour augmentation, the resumable stream."""

import numpy as np
import pytest
import torch

from kitti_prep.errors import ConfigError, ShapeError
from kitti_prep.train.data import StepSampler, color_augment, crop_sample, flip_sample
from kitti_prep.train.losses import left_right_loss, photometric_loss
from kitti_prep.train.warp import pixel_transforms, warp
from .train_scene import BASELINE, numpy_sample, right_of


def _t(x):
    return torch.from_numpy(np.ascontiguousarray(x)).float()


def _imgs(x):  # (3, H, W, 3) uint8 -> (3, 1, 3, H, W) float
    return _t(x).permute(0, 3, 1, 2)[:, None] / 255


def _lp(s, depth, pseudo=None):
    """L_p of a numpy sample with a depth map of frame t and optional instance motions."""
    left = _imgs(s["left"])
    K, T = _t(s["K"])[None], _t(s["T_src_tgt"])[None]
    labels = torch.from_numpy(s["instances"]).long()[None]
    synth, valid = [], []
    for k, src in enumerate((0, 2)):
        inst = None if pseudo is None else _t(pseudo)[None, None, k]
        T_pix = pixel_transforms(T[:, k], inst, labels[:, 1])
        im, ok = warp(left[src], _t(depth)[None, None], K, T_pix)
        synth.append(im)
        valid.append(ok)
    dyn = labels[:, 1:2] > 0 if pseudo is not None else None
    return {k: float(v) for k, v in photometric_loss(left[1], synth, valid, dyn).items()}


def _lrp(s, depth):
    disp = float(s["K"][0, 0]) * float(s["baseline"]) / _t(depth)[None, None]
    return float(left_right_loss(_imgs(s["left"])[1], _imgs(s["right"])[1], disp))


S = np.diag([-1.0, 1, 1, 1])


def test_flip_mirror_keeps_losses_with_mirrored_truth():
    s, v = numpy_sample(moving=True)
    f = flip_sample(s, "mirror")
    assert f["baseline"] == pytest.approx(-BASELINE)
    assert f["K"][0, 2] == pytest.approx((s["left"].shape[2] - 1) - s["K"][0, 2])
    depth, depth_f = v["depth_left"][1], v["depth_left"][1][:, ::-1]
    pseudo_f = np.stack([S @ p @ S for p in v["pseudo"]])
    a, b = _lp(s, depth, v["pseudo"]), _lp(f, depth_f, pseudo_f)
    for k in a:
        assert b[k] == pytest.approx(a[k], rel=1e-3, abs=1e-6)
    assert _lrp(f, depth_f) == pytest.approx(_lrp(s, depth), rel=1e-3)
    # without mirroring the ego-motion the same data gives a clearly worse loss
    wrong = dict(f, T_src_tgt=s["T_src_tgt"])
    assert _lp(wrong, depth_f, pseudo_f)["L_p_static"] > 2 * a["L_p_static"]


def test_flip_swap_matches_the_right_camera_sequence():
    s, v = numpy_sample(moving=False)
    f = flip_sample(s, "swap")
    assert f["baseline"] == pytest.approx(BASELINE)
    assert not f["instances"].any() and not f["instance_class"].any()
    depth_r = v["depth_right"][1]
    # reference: the unflipped right-camera sequence with its own ego-motion C T C^-1
    T_right = np.stack([right_of(T) @ np.linalg.inv(right_of(np.eye(4))) for T in s["T_src_tgt"]])
    ref = dict(s, left=s["right"], T_src_tgt=T_right.astype(np.float32),
               instances=np.zeros_like(s["instances"]))
    a, b = _lp(ref, depth_r), _lp(f, depth_r[:, ::-1])
    assert b["L_p"] == pytest.approx(a["L_p"], rel=1e-3)
    assert b["L_p"] < 0.02
    # the plain S T S (no baseline conjugation) is not exact when the camera rotates
    approx = dict(f, T_src_tgt=np.stack([S @ T @ S for T in s["T_src_tgt"]]).astype(np.float32))
    assert _lp(approx, depth_r[:, ::-1])["L_p"] > b["L_p"]
    # left-right: the new pair is the mirrored (right, left) pair
    assert _lrp(f, depth_r[:, ::-1]) < 0.012


def test_flip_swap_twice_is_identity():
    s, _ = numpy_sample(moving=False)
    back = flip_sample(flip_sample(s, "swap"), "swap")
    assert np.array_equal(back["left"], s["left"]) and np.array_equal(back["right"], s["right"])
    assert np.allclose(back["T_src_tgt"], s["T_src_tgt"], atol=1e-6)
    assert np.allclose(back["K"], s["K"])


def test_flip_rejects_unknown_mode():
    s, _ = numpy_sample()
    with pytest.raises(ConfigError, match="unknown flip mode 'up'"):
        flip_sample(s, "up")


def test_crop_shifts_principal_point():
    s, _ = numpy_sample()
    c = crop_sample(s, 8, 32, (32, 96))
    assert c["left"].shape == (3, 32, 96, 3) and c["instances"].shape == (3, 32, 96)
    assert np.array_equal(c["left"][1], s["left"][1, 8:40, 32:128])
    assert c["K"][0, 2] == pytest.approx(s["K"][0, 2] - 32)
    assert c["K"][1, 2] == pytest.approx(s["K"][1, 2] - 8)
    with pytest.raises(ShapeError, match="does not fit"):
        crop_sample(s, 40, 0, (32, 96))


def test_color_augment_identity_and_brightness():
    x = 0.3 + 0.2 * torch.rand(2, 3, 3, 8, 10)
    same = color_augment(x, torch.tensor([[1.0, 1, 1, 0]] * 2))
    assert torch.allclose(same, x, atol=1e-5)
    bright = color_augment(x, torch.tensor([[1.2, 1, 1, 0], [1, 1, 1, 0]]))
    assert torch.allclose(bright[0], x[0] * 1.2, atol=1e-5)
    assert torch.allclose(bright[1], x[1], atol=1e-5)
    hue = color_augment(x, torch.tensor([[1.0, 1, 1, 0.1]] * 2))
    grey = torch.tensor([0.299, 0.587, 0.114]).view(3, 1, 1)
    # a hue rotation keeps luma (where nothing clips)
    assert torch.allclose((hue * grey).sum(-3), (x * grey).sum(-3), atol=1e-3)
    assert not torch.allclose(hue, x, atol=1e-3)


def test_step_sampler_resume_continues_the_same_stream():
    full = list(StepSampler(7, 2, steps=10, seed=3))
    tail = list(StepSampler(7, 2, steps=10, start_step=4, seed=3))
    assert len(full) == 20 and tail == full[8:]
    first_epoch = sorted(i for i, _ in full[:7])
    assert first_epoch == list(range(7))
    with pytest.raises(ConfigError, match="empty"):
        StepSampler(0, 2, 10)
