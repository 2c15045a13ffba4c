"""The OpenCV colour jitter against torchvision's PIL ColorJitter with the same parameters."""

import numpy as np
import pytest

from kitti_prep.adapters.color_jitter import Jitter

tvf = pytest.importorskip("torchvision.transforms.functional", reason="needs the [maskrcnn] extra: pip install 'kitti-prep[maskrcnn]'")
Image = pytest.importorskip("PIL.Image", reason="needs the [maskrcnn] extra: pip install 'kitti-prep[maskrcnn]'")


def _torchvision(image, j: Jitter):
    pil = Image.fromarray(image)
    for op in j.order:
        pil = (tvf.adjust_brightness(pil, j.brightness), tvf.adjust_contrast(pil, j.contrast),
               tvf.adjust_saturation(pil, j.saturation), tvf.adjust_hue(pil, j.hue))[op]
    return np.asarray(pil)


@pytest.mark.parametrize("seed", range(6))
def test_jitter_matches_torchvision_pil(seed):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:48, 0:64]
    image = np.stack([(xx * 4) % 256, (yy * 5) % 256, ((xx + yy) * 3) % 256], -1).astype(np.uint8)
    image = np.clip(image.astype(int) + rng.integers(-20, 20, image.shape), 0, 255).astype(np.uint8)
    j = Jitter.draw(rng)
    ours = j(image).astype(int)
    diff = np.abs(ours - _torchvision(image, j).astype(int))
    assert diff.mean() < 3.0 and np.percentile(diff, 95) <= 8
    assert np.abs(ours - image).mean() > 2 * diff.mean()  # the jitter itself is larger


def test_hue_shift_direction_matches_torchvision():
    image = np.zeros((4, 4, 3), np.uint8)
    image[..., 0] = 200  # pure red: a positive shift turns it towards green
    j = Jitter((3,), 1.0, 1.0, 1.0, 0.08)
    ref = _torchvision(image, j)
    assert np.abs(j(image).astype(int) - ref.astype(int)).max() <= 2 and ref[0, 0, 1] > 50


def test_identity_parameters_change_nothing():
    image = np.random.default_rng(0).integers(0, 256, (8, 8, 3), dtype=np.uint8)
    out = Jitter((0, 1, 2, 3), 1.0, 1.0, 1.0, 0.0)(image)
    assert np.array_equal(out, image) and out is not image


@pytest.mark.parametrize("shape", [(192, 640, 3), (24, 80, 3), (7, 13, 3)])
def test_constant_blend_equals_opencv_blend_with_the_constant_image(shape):
    """Brightness and contrast blend with a constant image without making it: every grey level
    of every channel comes out as cv2.addWeighted with that constant image gives it."""
    from kitti_prep.adapters.color_jitter import _blend, _blend_constant

    rng = np.random.default_rng(shape[0])
    levels = np.resize(np.arange(256, dtype=np.uint8), shape)  # every value at several places
    for k in range(400):
        image = rng.permutation(levels.ravel()).reshape(shape)
        factor, value = rng.uniform(0.5, 1.5), int(rng.integers(0, 256)) if k % 4 else 0
        expected = _blend(image, np.full_like(image, value), factor)
        np.testing.assert_array_equal(_blend_constant(image, value, factor), expected)
