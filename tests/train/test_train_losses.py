"""The four losses and the warping at zero / their floor on analytic cases."""

import numpy as np
import pytest
import torch
from scipy import ndimage

from kitti_prep.geometry import invert, make_transform, matrix_from_euler
from kitti_prep.train.losses import (
    geometric_constraint_loss,
    instance_mean_points,
    instance_median_points,
    left_right_loss,
    lr_consistency_loss,
    photometric_error,
    photometric_loss,
    right_left_loss,
    smoothness_loss,
    split_mean,
    ssim_dissimilarity,
)
from kitti_prep.train.objmotion_net import motion_to_matrix, object_motion
from kitti_prep.train.warp import backproject, pixel_transforms, rigid_inverse, warp
from .train_scene import BASELINE, make_batch


def _images(batch):
    left = batch["left"].permute(0, 1, 4, 2, 3).float() / 255
    right = batch["right"].permute(0, 1, 4, 2, 3).float() / 255
    return left, right


@pytest.fixture(scope="module")
def scene():
    batch, views = make_batch(moving=True)
    left, right = _images(batch)
    return batch, views, left, right


def _synthesise(scene, depth, pseudo, ego=None):
    batch, views, left, _ = scene
    labels = batch["instances"].long()
    T = batch["T_src_tgt"] if ego is None else ego
    out, valid = [], []
    for k, src in enumerate((0, 2)):
        T_pix = pixel_transforms(T[:, k], pseudo[:, None, k], labels[:, 1])
        im, ok = warp(left[:, src], depth, batch["K"], T_pix)
        out.append(im)
        valid.append(ok)
    return out, valid


def _clean_pixels(scene, depth, pseudo):
    """Pixels away from the object's edges in t and in each source (aliasing, occlusions)."""
    batch, views, left, _ = scene
    mask_t = views["mask"][1]
    inner = ndimage.binary_erosion(mask_t, iterations=2)
    far = ~ndimage.binary_dilation(mask_t, iterations=3)
    keep = []
    for k, src in enumerate((0, 2)):
        near_src = ndimage.binary_dilation(views["mask"][src], iterations=3)
        rim = near_src & ~ndimage.binary_erosion(views["mask"][src], iterations=2)
        img = torch.from_numpy(np.stack([rim] * 3).astype(np.float32))[None]
        T_pix = pixel_transforms(batch["T_src_tgt"][:, k], pseudo[:, None, k],
                                 batch["instances"][:, 1].long())
        hit, _ = warp(img, depth, batch["K"], T_pix)
        clean = (hit[0, 0].numpy() == 0) & (inner | far)
        keep.append(torch.from_numpy(clean)[None, None])
    return keep


def test_ssim_dissimilarity_zero_for_identical_images():
    x = torch.rand(2, 3, 16, 20)
    assert float(ssim_dissimilarity(x, x).abs().max()) < 1e-6
    assert float(ssim_dissimilarity(x, 1 - x).mean()) > 0.3


def test_photometric_error_matches_formula_on_constant_images():
    a, b = torch.full((1, 3, 8, 8), 0.4), torch.full((1, 3, 8, 8), 0.6)
    mu = 2 * 0.4 * 0.6 + 1e-4
    ssim = mu / (0.4**2 + 0.6**2 + 1e-4)  # variances are zero, the C2 terms cancel
    expected = 0.85 * (1 - ssim) / 2 + 0.15 * 0.2
    assert torch.allclose(photometric_error(a, b), torch.full((1, 1, 8, 8), expected), atol=2e-5)


def test_photometric_loss_sums_static_and_dynamic_means():
    target = torch.full((1, 3, 4, 6), 0.5)
    synth = target.clone()
    synth[..., :, :3] += 0.1  # static half
    synth[..., :, 3:] += 0.3  # dynamic half
    dynamic = torch.zeros(1, 1, 4, 6, dtype=torch.bool)
    dynamic[..., 3:] = True
    valid = torch.ones_like(dynamic)
    out = photometric_loss(target, [synth], [valid], dynamic)
    pe = photometric_error(target, synth)
    assert float(out["L_p_static"]) == pytest.approx(float(pe[~dynamic].mean()), rel=1e-6)
    assert float(out["L_p_dynamic"]) == pytest.approx(float(pe[dynamic].mean()), rel=1e-6)
    assert float(out["L_p"]) == pytest.approx(float(out["L_p_static"] + out["L_p_dynamic"]))


def test_photometric_loss_ignores_invalid_pixels():
    target = torch.zeros(1, 3, 4, 4)
    synth = torch.ones(1, 3, 4, 4)
    valid = torch.zeros(1, 1, 4, 4, dtype=torch.bool)
    assert float(photometric_loss(target, [synth], [valid])["L_p"]) == 0.0


def test_photometric_loss_at_floor_with_true_depth_and_motions(scene):
    batch, views, left, _ = scene
    depth = torch.from_numpy(views["depth_left"][1]).float()[None, None]
    pseudo = torch.from_numpy(views["pseudo"]).float()[None]
    dynamic = batch["instances"][:, 1:2] > 0
    synth, valid = _synthesise(scene, depth, pseudo)
    clean = _clean_pixels(scene, depth, pseudo)
    true = photometric_loss(left[:, 1], synth, [v & c for v, c in zip(valid, clean)], dynamic)
    assert float(true["L_p_static"]) < 2e-3
    assert float(true["L_p_dynamic"]) < 2e-3
    # the object warped with the ego-motion only (treated as static) is far off
    ego = batch["T_src_tgt"][:, None].expand(1, 1, 2, 4, 4)
    synth_s, valid_s = _synthesise(scene, depth, ego[:, 0])
    wrong = photometric_loss(left[:, 1], synth_s, [v & c for v, c in zip(valid_s, clean)], dynamic)
    assert float(wrong["L_p_dynamic"]) > 20 * float(true["L_p_dynamic"])
    # and a wrong depth spoils the static part
    synth_d, valid_d = _synthesise(scene, depth * 0.6, pseudo)
    wrong_d = photometric_loss(left[:, 1], synth_d, [v & c for v, c in zip(valid_d, clean)],
                               dynamic)
    assert float(wrong_d["L_p_static"]) > 10 * float(true["L_p_static"])


def test_left_right_loss_at_floor_with_true_disparity(scene):
    batch, views, left, right = scene
    depth = torch.from_numpy(views["depth_left"][1]).float()[None, None]
    disp = float(batch["K"][0, 0, 0]) * BASELINE / depth
    true = float(left_right_loss(left[:, 1], right[:, 1], disp))
    assert true < 0.012  # the object's occlusion edges only
    assert float(left_right_loss(left[:, 1], right[:, 1], disp * 1.5)) > 3 * true
    assert float(left_right_loss(left[:, 1], right[:, 1], disp * 0)) > 3 * true


def test_left_right_loss_zero_for_an_exact_integer_shift():
    right = torch.rand(1, 3, 10, 30)
    left = torch.zeros_like(right)
    left[..., 4:] = right[..., :-4]  # left(u) = right(u - 4)
    disp = torch.full((1, 1, 10, 30), 4.0)
    assert float(left_right_loss(left, right, disp)) < 1e-6


def test_right_left_loss_zero_for_an_exact_integer_shift_and_counts_used_images_only():
    left = torch.rand(2, 3, 10, 30)
    right = torch.zeros_like(left)
    right[..., :-4] = left[..., 4:]  # right(u) = left(u + 4)
    disp = torch.full((2, 1, 10, 30), 4.0)
    both = torch.tensor([True, True])
    assert float(right_left_loss(left, right, disp, both)) < 1e-6
    wrong = float(right_left_loss(left, right, disp * 0, both))
    assert wrong > 0.05
    assert float(right_left_loss(left, right, disp * 0, torch.tensor([True, False]))) == \
        pytest.approx(wrong / 2, rel=0.2)
    assert float(right_left_loss(left, right, disp * 0, torch.tensor([False, False]))) == 0.0


def _near_uniform_block_at_the_right_border(d_true=6, start=20, w=30):
    """A uniform surface at disparity ``d_true`` covering the left image's columns >= start,
    in front of a random background at disparity 0."""
    torch.manual_seed(3)
    back = torch.rand(1, 3, 10, w)
    left, right = back.clone(), back.clone()
    left[..., start:] = 0.8
    right[..., start - d_true:] = 0.8
    return left, right


def _block_disparity(d_block, start, w=30):
    disp = torch.zeros(1, 1, 10, w)
    disp[..., start:] = d_block
    return disp


def test_a_too_far_uniform_surface_costs_nothing_in_the_left_view_but_does_in_the_right():
    """Why Depth-net predicts the right map too: at the right border of the left image, a
    uniform near surface keeps every too-small left disparity on itself, so the left view's
    loss is blind to it; the right view samples the background beside it."""
    left, right = _near_uniform_block_at_the_right_border()
    use = torch.tensor([True])
    true_l, far_l = (float(left_right_loss(left, right, _block_disparity(d, 20)))
                     for d in (6.0, 2.0))
    assert far_l == pytest.approx(true_l, abs=1e-6)
    true_r, far_r = (float(right_left_loss(left, right, _block_disparity(d, 14), use))
                     for d in (6.0, 2.0))
    assert true_r < 1e-6 and far_r > 0.03


def test_lr_consistency_zero_for_agreeing_maps_and_the_difference_otherwise():
    a = torch.full((2, 1, 8, 20), 0.1)
    use = torch.tensor([True, True])
    px = a * 20
    assert float(lr_consistency_loss(a, a.clone(), px, px.clone(), use)) == 0.0
    b = torch.full((2, 1, 8, 20), 0.05)
    assert float(lr_consistency_loss(a, b, a * 20, b * 20, use)) == pytest.approx(0.1, rel=1e-5)
    assert float(lr_consistency_loss(a, b, a * 20, b * 20, torch.tensor([False, True]))) == \
        pytest.approx(0.05, rel=1e-5)


def test_smoothness_loss_counts_used_images_only():
    image = torch.rand(2, 3, 12, 16)
    disp = torch.rand(2, 1, 12, 16)
    whole = float(smoothness_loss(disp, image))
    first = float(smoothness_loss(disp[:1], image[:1]))
    assert float(smoothness_loss(disp, image, torch.tensor([True, False]))) == \
        pytest.approx(first / 2, rel=1e-5)
    assert float(smoothness_loss(disp, image, torch.tensor([True, True]))) == \
        pytest.approx(whole, rel=1e-6)


def test_smoothness_loss_zero_for_constant_and_linear_in_disparity():
    image = torch.rand(2, 3, 12, 16)
    assert float(smoothness_loss(torch.full((2, 1, 12, 16), 0.3), image)) == 0.0
    disp = torch.rand(2, 1, 12, 16) + 0.1
    assert float(smoothness_loss(7 * disp, image)) == pytest.approx(
        7 * float(smoothness_loss(disp, image)), rel=1e-5)


def test_smoothness_loss_matches_monodepth_formula_on_a_ramp():
    # d = 0.01 * column on a flat image: |dx d| = 0.01 everywhere, |dy d| = 0
    disp = (0.01 * torch.arange(16.0)).expand(1, 1, 12, 16).contiguous()
    flat = torch.zeros(1, 3, 12, 16)
    assert float(smoothness_loss(disp, flat)) == pytest.approx(0.01, rel=1e-6)
    # an image step of 0.5 between every column pair damps it by exp(-0.5)
    stripes = (torch.arange(16.0) % 2 * 0.5).expand(1, 3, 12, 16).contiguous()
    assert float(smoothness_loss(disp, stripes)) == pytest.approx(0.01 * np.exp(-0.5), rel=1e-5)


def test_smoothness_loss_weaker_across_image_edges():
    disp = torch.ones(1, 1, 8, 8)
    disp[..., 4:] = 2.0
    flat = torch.zeros(1, 3, 8, 8)
    edge = flat.clone()
    edge[..., 4:] = 1.0
    assert float(smoothness_loss(disp, edge)) < 0.5 * float(smoothness_loss(disp, flat))


def test_geometric_constraint_zero_for_true_translation():
    K = torch.tensor([[50.0, 0, 20], [0, 50.0, 10], [0, 0, 1]])[None]
    z = 8.0
    depth = torch.full((1, 1, 24, 40), z)
    lab_t = torch.zeros(1, 24, 40, dtype=torch.long)
    lab_t[0, 5:12, 8:20] = 1
    lab_s = torch.zeros_like(lab_t)
    lab_s[0, 8:15, 13:25] = 1  # the object moved 5 px right and 3 px down at equal depth
    bi, ii = torch.tensor([0]), torch.tensor([1])
    mean_t, n_t = instance_mean_points(depth, K, lab_t, bi, ii)
    mean_s, n_s = instance_mean_points(depth, K, lab_s, bi, ii)
    true_t = torch.tensor([[5 * z / 50, 3 * z / 50, 0.0]])
    ok = (n_t > 0) & (n_s > 0)
    assert float(geometric_constraint_loss(mean_t + true_t, mean_s, ok)) < 1e-5
    off = true_t + torch.tensor([[0.1, -0.2, 0.3]])
    assert float(geometric_constraint_loss(mean_t + off, mean_s, ok)) == pytest.approx(0.6, abs=1e-5)
    assert float(geometric_constraint_loss(mean_t + off, mean_s, ok & False)) == 0.0


def test_median_centre_ignores_mask_pixels_on_the_background():
    # an object at 8 m whose mask spills 10 pixels onto a wall at 40 m: the mean moves by
    # metres, the coordinate-wise median stays on the object
    K = torch.tensor([[50.0, 0, 20], [0, 50.0, 10], [0, 0, 1]])[None]
    depth = torch.full((1, 1, 24, 40), 40.0)
    depth[0, 0, 5:12, 8:20] = 8.0
    labels = torch.zeros(1, 24, 40, dtype=torch.long)
    labels[0, 5:12, 8:20] = 1
    labels[0, 12, 8:18] = 1  # the spill
    bi, ii = torch.tensor([0]), torch.tensor([1])
    mean, n = instance_mean_points(depth, K, labels, bi, ii)
    median, n_med = instance_median_points(depth, K, labels, bi, ii)
    assert float(n[0]) == float(n_med[0]) == 7 * 12 + 10
    assert float(mean[0, 2]) == pytest.approx((84 * 8 + 10 * 40) / 94, abs=1e-4)
    assert float(median[0, 2]) == pytest.approx(8.0)
    # x: the median of the object's columns 8..19 (lower median, column 13) at 8 m
    assert float(median[0, 0]) == pytest.approx((13 - 20) * 8.0 / 50, abs=1e-5)
    empty, n_empty = instance_median_points(depth, K, labels, bi, torch.tensor([2]))
    assert float(n_empty[0]) == 0 and torch.equal(empty, torch.zeros(1, 3))


def test_geometric_term_rejects_an_unknown_centre():
    from kitti_prep.errors import ConfigError
    from kitti_prep.train.loss_terms import geometric_term

    with pytest.raises(ConfigError, match="unknown gc_centre 'mode'; valid: mean, median"):
        geometric_term(None, None, None, None, None, None, centre="mode")


def test_geometric_constraint_rotates_the_mean_point():
    # a pseudo motion that turns by 0.1 rad about y and moves 1 m forward: applied to the mean
    # point it lands on the mean at s exactly; the translation-only form of Eq. 5 would not
    R = torch.from_numpy(matrix_from_euler(np.array([0.0, 0.1, 0.0]))).float()
    t = torch.tensor([0.0, 0.0, 1.0])
    mean_t = torch.tensor([[2.0, 1.0, 20.0]])
    mean_s = (R @ mean_t[0] + t)[None]
    ok = torch.tensor([True])
    moved = (R @ mean_t[..., None])[..., 0] + t
    assert float(geometric_constraint_loss(moved, mean_s, ok)) < 1e-5
    assert float(geometric_constraint_loss(mean_t + t, mean_s, ok)) > 1.9


@pytest.mark.parametrize("centres", [instance_mean_points, instance_median_points])
def test_geometric_constraint_zero_for_scene_truth(scene, centres):
    batch, views, _, _ = scene
    # a pure translation of a fronto-parallel patch: compare its full-patch mean points
    K = batch["K"]
    labels = batch["instances"].long()
    bi, ii = torch.tensor([0]), torch.tensor([1])
    d = [torch.from_numpy(views["depth_left"][f]).float()[None, None] for f in range(3)]
    mean_t, _ = centres(d[1], K, labels[:, 1], bi, ii)
    mean_s, _ = centres(d[2], K, labels[:, 2], bi, ii)
    P = torch.from_numpy(views["pseudo"][1]).float()
    moved = (P[:3, :3] @ mean_t[0] + P[:3, 3])[None]
    # pixel sampling makes the mean points approximate: well under the 0.9 m motion
    err = float(geometric_constraint_loss(moved, mean_s, torch.tensor([True])))
    assert err < 0.15
    zero = float(geometric_constraint_loss(mean_t, mean_s, torch.tensor([True])))
    assert zero > 4 * err


def test_warp_identity_motion_reproduces_image():
    image = torch.rand(2, 3, 8, 12)
    K = torch.tensor([[10.0, 0, 6], [0, 10.0, 4], [0, 0, 1]]).expand(2, 3, 3)
    depth = torch.rand(2, 1, 8, 12) + 1
    out, valid = warp(image, depth, K, torch.eye(4).expand(2, 4, 4))
    assert bool(valid.all())
    assert torch.allclose(out, image, atol=1e-5)


def test_warp_marks_out_of_view_pixels_invalid():
    image = torch.rand(1, 3, 8, 12)
    K = torch.tensor([[10.0, 0, 6], [0, 10.0, 4], [0, 0, 1]])[None]
    T = torch.eye(4)[None].clone()
    T[0, 0, 3] = 0.3  # 3 px to the right at depth 1
    _, valid = warp(image, torch.ones(1, 1, 8, 12), K, T)
    assert bool(valid[..., :9].all()) and not bool(valid[..., 9:].any())


def test_backproject_matches_geometry_module():
    from kitti_prep.geometry import backproject as np_backproject

    K = np.array([[30.0, 0.5, 7.2], [0, 28.0, 3.9], [0, 0, 1]])
    depth = np.random.default_rng(0).uniform(1, 5, (6, 9))
    ours = backproject(torch.tensor(depth)[None, None], torch.tensor(K)[None])
    ref = np_backproject(K, depth).reshape(-1, 3).T
    assert np.allclose(ours[0].numpy(), ref)


def test_pixel_transforms_pick_instance_motion():
    ego = torch.eye(4)[None]
    inst = torch.eye(4).repeat(1, 2, 1, 1)
    inst[0, 1, 0, 3] = 5.0  # instance 2
    labels = torch.tensor([[[0, 2], [1, 2]]])
    T = pixel_transforms(ego, inst, labels)
    assert T.shape == (1, 4, 4, 4)
    assert [float(x) for x in T[0, :, 0, 3]] == [0.0, 5.0, 0.0, 5.0]


def test_motion_to_matrix_matches_geometry_conventions():
    rng = np.random.default_rng(1)
    v = rng.normal(0, 0.3, (5, 6))
    ref = make_transform(matrix_from_euler(v[:, 3:]), v[:, :3])
    assert np.allclose(motion_to_matrix(torch.tensor(v)).numpy(), ref)


def test_object_motion_undoes_ego_motion():
    ego = make_transform(matrix_from_euler([0.01, -0.02, 0.03]), [0.1, 0.0, 1.0])
    obj = make_transform(matrix_from_euler([0, 0.05, 0]), [0.5, 0, 2.0])
    pseudo = torch.tensor(ego @ obj)
    assert np.allclose(object_motion(torch.tensor(ego), pseudo).numpy(), obj)
    assert np.allclose(rigid_inverse(torch.tensor(ego)).numpy(), invert(ego))


def test_stereo_warp_convention_on_real_kitti_with_ground_truth(shared_data):
    """Real scene flow 2015 pair 000046_10: warping the right image with the GT disparity
    (``left(u) = right(u - d)``) reproduces the left image far better than a wrong disparity or
    the opposite direction."""
    from kitti_prep.io.gt import read_disparity
    from kitti_prep.io.images import read_rgb
    from kitti_prep.train.losses import erode_valid
    from kitti_prep.train.warp import warp_stereo

    folder = shared_data / "kitti_scene_flow_2015" / "training"
    left = torch.from_numpy(read_rgb(folder / "image_2" / "000046_10.png")).permute(2, 0, 1)
    right = torch.from_numpy(read_rgb(folder / "image_3" / "000046_10.png")).permute(2, 0, 1)
    left, right = left[None].float() / 255, right[None].float() / 255
    disp, valid = read_disparity(folder / "disp_occ_0" / "000046_10.png")
    disp = torch.from_numpy(disp)[None, None]
    valid = torch.from_numpy(valid)[None, None]

    def error(d):  # L1 only: the GT is sparse, so SSIM windows would mix in unmatched pixels
        synth, ok = warp_stereo(right, d)
        m = erode_valid(ok) & valid
        return float(photometric_error(left, synth, alpha=0.0)[m].mean())

    true = error(disp)
    assert true < 0.06
    assert error(disp * 0.8) > 1.5 * true
    assert error(-disp) > 3 * true  # the mirrored convention
    assert error(disp * 0) > 3 * true


def test_split_mean_gives_instances_a_mean_of_their_own():
    x = torch.zeros(1, 1, 2, 5)
    x[..., 0, 0] = 1.0  # one instance pixel of error 1
    x[..., 1, :] = 0.5  # a row of background at 0.5
    inst = torch.zeros_like(x, dtype=torch.bool)
    inst[..., 0, 0] = True
    everything = torch.ones_like(inst)
    assert float(split_mean(x, everything)) == pytest.approx(3.5 / 10)
    assert float(split_mean(x, everything, inst)) == pytest.approx(1.0 + 2.5 / 9)
    # an image without instance pixels counts its one mean
    assert float(split_mean(x, everything, torch.zeros_like(inst))) == pytest.approx(3.5 / 10)


def test_min_reprojection_takes_the_better_source_and_masks_static_pixels_that_do_not_move():
    target = torch.full((1, 3, 6, 8), 0.5)
    good, bad = target.clone(), target + 0.3
    good[..., :, 4:] += 0.1  # the first source is better on the left half only
    # pixel columns 0-3: source 1 exact; 4-7: source 2 at +0.3 vs source 1 at +0.1
    synth = [good, bad]
    valid = [torch.ones(1, 1, 6, 8, dtype=torch.bool)] * 2
    far = [target + 0.4, target + 0.4]  # the unwarped sources: worse everywhere
    out = photometric_loss(target, synth, valid, sources=far)
    best = torch.minimum(photometric_error(target, good), photometric_error(target, bad))
    assert float(out["L_p_static"]) == pytest.approx(float(best.mean()), rel=1e-6)
    # a static pixel that the unwarped sources already explain better is left out (auto-mask)
    near = [target.clone(), target + 0.4]
    masked = photometric_loss(target, synth, valid, sources=near)
    assert float(masked["L_p_static"]) == 0.0
    # but a dynamic pixel is kept: its motion is ObjMotion-net's to explain
    dynamic = torch.ones(1, 1, 6, 8, dtype=torch.bool)
    kept = photometric_loss(target, synth, valid, dynamic, sources=near)
    assert float(kept["L_p_dynamic"]) == pytest.approx(float(best.mean()), rel=1e-6)


def test_min_reprojection_lets_a_pixel_occluded_in_one_source_use_the_other():
    target = torch.full((1, 3, 6, 8), 0.5)
    exact = target.clone()
    occluded = target + 0.5
    valid = [torch.ones(1, 1, 6, 8, dtype=torch.bool)] * 2
    far = [target + 0.4] * 2
    mean_loss = photometric_loss(target, [exact, occluded], valid)["L_p_static"]
    min_loss = photometric_loss(target, [exact, occluded], valid, sources=far)["L_p_static"]
    assert float(mean_loss) > 0.05 and float(min_loss) == pytest.approx(0.0, abs=1e-6)
