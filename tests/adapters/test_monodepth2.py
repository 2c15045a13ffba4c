"""The monodepth2 drop-in: its sample dict, and monodepth2's own warping path on true depth."""

import random

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs the [train] extra: pip install 'kitti-prep[train]'")
import torch.nn.functional as F  # noqa: E402
import torch.multiprocessing  # noqa: E402,F401  (registers the shared-memory reducers)
from multiprocessing.reduction import ForkingPickler  # noqa: E402
from torch.utils.data import DataLoader, default_collate  # noqa: E402

from kitti_prep.adapters import monodepth2  # noqa: E402
from kitti_prep.adapters.monodepth2 import FULL_RES_SHAPE, KittiPrepMonoDataset, parse_line  # noqa: E402
from kitti_prep.train.transport import SLOT_KEY, ShippedSample  # noqa: E402
from kitti_prep.errors import ConfigError
from kitti_prep.shards import ShardDataset

NATIVE = (96, 320)  # the build96 fixture (conftest.py)

FRAMES = [0, -1, 1, "s"]


def _dataset(build, lines=None, **kw):
    lines = lines or ["000000 10 l", "000001 10 l", "000000 10 r"]
    return KittiPrepMonoDataset(build, lines, NATIVE[0], NATIVE[1], FRAMES, 4, **kw)


# --- monodepth2's warping path, re-created from its layers.py / trainer.py ------------------

def _disp_to_depth(disp, min_depth=0.1, max_depth=100.0):
    min_disp, max_disp = 1 / max_depth, 1 / min_depth
    return 1 / (min_disp + (max_disp - min_disp) * disp)


def _depth_to_disp(depth, min_depth=0.1, max_depth=100.0):
    min_disp, max_disp = 1 / max_depth, 1 / min_depth
    return (1 / depth - min_disp) / (max_disp - min_disp)


def _backproject(depth, inv_K):
    b, _, h, w = depth.shape
    xs, ys = np.meshgrid(range(w), range(h), indexing="xy")
    pix = torch.from_numpy(np.stack([xs, ys, np.ones_like(xs)]).reshape(1, 3, -1).astype(np.float32))
    cam = torch.matmul(inv_K[:, :3, :3], pix.repeat(b, 1, 1)) * depth.view(b, 1, -1)
    return torch.cat([cam, torch.ones(b, 1, h * w)], 1)


def _project(points, K, T, h, w, eps=1e-7):
    P = torch.matmul(K, T)[:, :3, :]
    cam = torch.matmul(P, points)
    pix = cam[:, :2, :] / (cam[:, 2, :].unsqueeze(1) + eps)
    pix = pix.view(points.shape[0], 2, h, w).permute(0, 2, 3, 1)
    pix[..., 0] /= w - 1
    pix[..., 1] /= h - 1
    return (pix - 0.5) * 2


def _warp_stereo(batch, depth):
    h, w = NATIVE
    cam = _backproject(depth, batch[("inv_K", 0)])
    grid = _project(cam, batch[("K", 0)], batch["stereo_T"], h, w)
    # monodepth2's normalisation is the align_corners=True one (torch < 1.3 default)
    warped = F.grid_sample(batch[("color", "s", 0)], grid, padding_mode="border", align_corners=True)
    inside = (grid.abs() <= 1).all(-1)
    return warped, inside


def _true_depth(build, key, flip=False):
    s = ShardDataset(build)[key]
    disp, valid = s["gt"]["disp_noc_0"], s["gt"]["disp_noc_0_valid"] & (s["gt"]["disp_noc_0"] > 0)
    depth = np.where(valid, s["K_native"][0, 0] * s["baseline"] / np.where(valid, disp, 1), 50.0)
    if flip:
        depth, valid = depth[:, ::-1], valid[:, ::-1]
    return torch.from_numpy(np.ascontiguousarray(depth, np.float32))[None, None], \
        torch.from_numpy(np.ascontiguousarray(valid))[None]


def test_sample_has_monodepth2_keys_shapes_and_dtypes(build96):
    item = _dataset(build96)[0]
    for f in FRAMES:
        for s in range(4):
            hw = (NATIVE[0] // 2 ** s, NATIVE[1] // 2 ** s)
            for name in ("color", "color_aug"):
                t = item[(name, f, s)]
                assert t.shape == (3, *hw) and t.dtype == torch.float32
                assert 0.0 <= float(t.min()) and float(t.max()) <= 1.0
    for s in range(4):
        assert item[("K", s)].shape == (4, 4) and item[("K", s)].dtype == torch.float32
        assert torch.allclose(item[("K", s)] @ item[("inv_K", s)], torch.eye(4), atol=1e-5)
    assert item["stereo_T"].dtype == torch.float32 and float(item["stereo_T"][0, 3]) < 0
    assert item["depth_gt"].shape == (1, *FULL_RES_SHAPE) and item["depth_gt"].dtype == torch.float32
    assert item["kp_T_src_tgt"].shape == (2, 4, 4) and item["kp_instances"].shape == (3, *NATIVE)
    assert all(isinstance(v, torch.Tensor) for v in item.values())  # monodepth2 calls .to() on each


def test_colour_and_K_match_the_shards(build96):
    item = _dataset(build96)[0]
    ref = ShardDataset(build96)["000000/0000000010"]
    assert torch.equal((item[("color", -1, 0)] * 255).round().byte().permute(1, 2, 0),
                       torch.from_numpy(ref["left"][0]))
    assert torch.equal((item[("color", "s", 0)] * 255).round().byte().permute(1, 2, 0),
                       torch.from_numpy(ref["right"][1]))
    assert torch.equal(item[("color", 1, 0)],  # torchvision's ToTensor, exactly
                       torch.from_numpy(ref["left"][2]).permute(2, 0, 1).float().div_(255.0))
    assert np.allclose(item[("K", 0)][:3, :3].numpy(), ref["K"], atol=1e-4)
    # scale 1 by the pixel-centre rule: cx' = (cx + 0.5) / 2 - 0.5
    assert np.isclose(float(item[("K", 1)][0, 2]), (ref["K"][0, 2] + 0.5) / 2 - 0.5, atol=1e-4)


@pytest.mark.parametrize("flip", [False, True])
def test_stereo_warp_with_true_depth_reproduces_the_target(build96, flip, monkeypatch):
    ds = _dataset(build96, ["000000 10 l"], is_train=flip)
    if flip:  # draws: colour aug off (<= 0.5), flip on (> 0.5)
        draws = iter([0.1, 0.9])
        monkeypatch.setattr(random, "random", lambda: next(draws))
    batch = next(iter(DataLoader(ds, batch_size=1)))
    depth, valid = _true_depth(build96, "000000/0000000010", flip)
    depth = _disp_to_depth(_depth_to_disp(depth))
    warped, inside = _warp_stereo(batch, depth)
    target = batch[("color", 0, 0)]
    keep = (valid & inside)[:, None].expand_as(target)
    err = (warped - target).abs()[keep].mean()
    identity = (batch[("color", "s", 0)] - target).abs()[keep].mean()
    assert keep.float().mean() > 0.5
    assert float(err) < 0.01 and float(err) < 0.2 * float(identity)
    assert (float(batch["stereo_T"][0, 0, 3]) > 0) == flip


def test_flip_mirrors_images_depth_and_principal_point(build96, monkeypatch):
    plain = _dataset(build96, ["000000 10 l"])[0]
    draws = iter([0.1, 0.9])
    monkeypatch.setattr(random, "random", lambda: next(draws))
    flipped = _dataset(build96, ["000000 10 l"], is_train=True)[0]
    assert torch.equal(flipped[("color", 1, 2)], plain[("color", 1, 2)].flip(-1))
    assert torch.equal(flipped["depth_gt"], plain["depth_gt"].flip(-1))
    w = NATIVE[1]
    assert np.isclose(float(flipped[("K", 0)][0, 2]), w - 1 - float(plain[("K", 0)][0, 2]))
    assert torch.equal(flipped[("color_aug", 0, 0)], flipped[("color", 0, 0)])  # no jitter drawn


def test_colour_jitter_is_one_draw_for_all_frames_and_scales(build96, monkeypatch):
    draws = iter([0.9, 0.1])  # colour aug on, flip off
    monkeypatch.setattr(random, "random", lambda: next(draws))
    item = _dataset(build96, ["000000 10 l"], is_train=True)[0]
    ratios = []
    for f in FRAMES:
        assert not torch.equal(item[("color_aug", f, 0)], item[("color", f, 0)])
        ratios.append(float(item[("color_aug", f, 3)].mean() / item[("color", f, 3)].mean()))
    assert max(ratios) - min(ratios) < 0.05


def _assert_same_batches(got, expected):
    assert type(got) is dict and list(got) == list(expected)
    for key, value in expected.items():
        assert got[key].dtype == value.dtype and got[key].shape == value.shape, key
        assert torch.equal(got[key], value), key


@pytest.mark.parametrize("draws", [(0.9, 0.9), (0.9, 0.1), (0.1, 0.1)])  # jitter, flip
@pytest.mark.parametrize("together", [True, False])  # __getitems__, or __getitem__ per sample
def test_a_worker_batch_arrives_as_the_main_process_batch(build96, draws, together, monkeypatch):
    ds = _dataset(build96, is_train=True)
    expected_draws, worker_draws = iter(draws * 2), iter(draws * 2)
    random.seed(7)
    monkeypatch.setattr(random, "random", lambda: next(expected_draws))
    expected = default_collate([ds[0], ds[2]])
    random.seed(7)
    monkeypatch.setattr(random, "random", lambda: next(worker_draws))
    monkeypatch.setattr(monodepth2, "get_worker_info", lambda: object())  # as in a worker
    batch = default_collate(ds.__getitems__([0, 2]) if together else [ds[0], ds[2]])
    assert isinstance(batch, ShippedSample) and set(batch) == {SLOT_KEY}  # all in the regions
    assert batch[SLOT_KEY] == (["0:0", "0:1"] if together else ["0:0", "1:0"])
    arrived = ForkingPickler.loads(ForkingPickler.dumps(batch))
    _assert_same_batches(arrived, expected)
    busy = [int(r[0]) for r in ds._kp_worker_slots.regions]
    assert busy == ([1] if together else [0, 0])  # a batch of views holds its region
    del arrived
    assert [int(r[0]) for r in ds._kp_worker_slots.regions] == [0] * len(busy)


@pytest.mark.parametrize("batch_size", [2, None])
def test_two_workers_deliver_the_batches_of_the_main_process(build96, batch_size):
    ds = _dataset(build96, ["000000 10 l", "000001 10 l", "000000 10 r"] * 12)
    kept = []  # held batches keep their buffers and slots: the next ones take others
    for workers_batch, main_batch in zip(DataLoader(ds, batch_size=batch_size, num_workers=2),
                                         DataLoader(ds, batch_size=batch_size), strict=True):
        _assert_same_batches(workers_batch, main_batch)
        kept = (kept + [workers_batch])[-3:]


def test_right_lines_swap_cameras_and_baseline_sign(build96):
    item = _dataset(build96, ["000000 10 r"])[0]
    ref = ShardDataset(build96)["000000/0000000010"]
    assert torch.equal((item[("color", 0, 0)] * 255).round().byte().permute(1, 2, 0),
                       torch.from_numpy(ref["right"][1]))
    assert float(item["stereo_T"][0, 3]) == pytest.approx(float(ref["baseline"]))
    assert int(item["kp_instances"].max()) == 0 and float(item["depth_gt"].max()) == 0.0


def test_bad_split_line_names_the_format(build96):
    with pytest.raises(ConfigError, match="is not '<sequence> <frame index> <l|r>'"):
        _dataset(build96, ["000000 10 x"])
    with pytest.raises(ConfigError, match="is not '<sequence> <frame index> <l|r>'"):
        parse_line("2011_09_26/drive 7")


def test_unknown_triplet_names_the_key_and_build(build96):
    with pytest.raises(ConfigError, match="has no triplet 000000/0000000011"):
        _dataset(build96, ["000000 11 l"])


def test_unsupported_frame_ids_and_scales_are_refused(build96):
    with pytest.raises(ConfigError, match=r"frame_idxs \[2\]"):
        KittiPrepMonoDataset(build96, ["000000 10 l"], 96, 320, [0, 2], 4)
    with pytest.raises(ConfigError, match="9 scales do not fit"):
        KittiPrepMonoDataset(build96, ["000000 10 l"], 96, 320, [0], 9)
