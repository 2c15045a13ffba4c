"""Mask R-CNN runner and ``kitti-prep segment`` with randomly initialised local weights."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs the [maskrcnn] extra: pip install 'kitti-prep[maskrcnn]'")
pytest.importorskip("torchvision", reason="needs the [maskrcnn] extra: pip install 'kitti-prep[maskrcnn]'")

from kitti_prep.cli import main  # noqa: E402
from kitti_prep.errors import ConfigError, DataLayoutError, MaskError  # noqa: E402
from kitti_prep.instances.coco import MaskIndex
from kitti_prep.io.calib import write_calib_file  # noqa: E402
from kitti_prep.io.images import write_png  # noqa: E402

SMALL = {"min_size": 64, "max_size": 200, "detections_per_img": 3}
HW = (60, 160)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One torch thread: the CI machine is small and shared (restored afterwards)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def weights(tmp_path_factory) -> str:
    """A random maskrcnn_resnet50_fpn state_dict whose heads are biased to 'car' everywhere, so
    that a random network still returns detections (box logits: car; mask logits: inside)."""
    from torchvision.models.detection import maskrcnn_resnet50_fpn

    torch.manual_seed(0)
    model = maskrcnn_resnet50_fpn(weights=None, weights_backbone=None, num_classes=91)
    with torch.no_grad():
        cls = model.roi_heads.box_predictor.cls_score
        cls.weight.zero_()
        cls.bias.zero_()
        cls.bias[3] = 10.0
        logits = model.roi_heads.mask_predictor.mask_fcn_logits
        logits.weight.zero_()
        logits.bias.zero_()
        logits.bias[3] = 5.0
    path = tmp_path_factory.mktemp("weights") / "maskrcnn.pth"
    torch.save(model.state_dict(), path)
    return str(path)


def _odometry_tree(root, n=3):
    rng = np.random.default_rng(0)
    seq = root / "sequences" / "00"
    for cam in (2, 3):
        for i in range(n):
            write_png(seq / f"image_{cam}" / f"{i:06d}.png",
                      (rng.random((*HW, 3)) * 255).astype(np.uint8))
    P = np.array([[700.0, 0, 80, 0], [0, 700, 30, 0], [0, 0, 1, 0]])
    P3 = P.copy()
    P3[0, 3] = -700 * 0.54
    write_calib_file(seq / "calib.txt", {"P0": P, "P1": P3, "P2": P, "P3": P3})
    return root


def test_segment_to_coco_writes_masks_of_image_size_with_coco_ids(tmp_path, weights):
    from kitti_prep.instances.maskrcnn import segment_to_coco

    rng = np.random.default_rng(1)
    items = []
    for i, hw in enumerate([HW, HW, (48, 100)]):
        write_png(tmp_path / "split" / f"im{i}.png", (rng.random((*hw, 3)) * 255).astype(np.uint8))
        items.append((f"im{i}.png", str(tmp_path / "split" / f"im{i}.png")))
    out = tmp_path / "masks.json"
    summary = segment_to_coco(items, weights, out, batch=2, progress=False, model_options=SMALL)
    assert summary["images"] == 3 and summary["detections"] > 0
    data = json.loads(out.read_text())
    assert {a["category_id"] for a in data["annotations"]} == {3}  # torchvision label = COCO id
    index = MaskIndex(out, tmp_path / "split")
    for (rel, _), hw in zip(items, [HW, HW, (48, 100)]):
        masks = index.masks_for(rel, hw)
        assert 1 <= len(masks) <= 3
        assert all(m.mask.shape == hw and m.mask.any() and m.score > 0.5 for m in masks)


def test_segment_command_runs_over_a_split(tmp_path, weights, capsys):
    root = _odometry_tree(tmp_path / "odometry")
    out = tmp_path / "masks.json"
    rc = main(["segment", "--split", "odometry", "--root", str(root), "--weights", weights,
               "--batch", "3", "--min-size", "64", "--max-size", "200",
               "--detections-per-img", "2", "--out", str(out), "-q"])
    assert rc == 0
    assert "detections on 3 images" in capsys.readouterr().out
    index = MaskIndex(out, root)
    assert index.images == [f"sequences/00/image_2/{i:06d}.png" for i in range(3)]
    masks = index.masks_for("sequences/00/image_2/000001.png", HW)
    assert masks and all(m.category_id == 3 and m.mask.shape == HW for m in masks)


def test_segment_command_bad_options(tmp_path, weights, capsys):
    root = _odometry_tree(tmp_path / "odometry", n=1)
    base = ["segment", "--split", "odometry", "--root", str(root), "--out", str(tmp_path / "m.json")]
    assert main(base + ["--weights", weights, "--batch", "0"]) == 2
    assert "--batch must be >= 1" in capsys.readouterr().err
    assert main(base + ["--weights", weights, "--device", "tpu"]) == 2
    assert "--device must be cpu or cuda" in capsys.readouterr().err
    assert main(base + ["--weights", str(tmp_path / "none.pth")]) == 2
    assert "none.pth does not exist" in capsys.readouterr().err
    assert not (tmp_path / "m.json").exists()


def test_load_maskrcnn_rejects_bad_weight_files(tmp_path):
    from kitti_prep.instances.maskrcnn import load_maskrcnn, segment_to_coco

    with pytest.raises(DataLayoutError, match=r"weights file .*missing\.pth does not exist"):
        load_maskrcnn(tmp_path / "missing.pth")
    (tmp_path / "junk.pth").write_bytes(b"not a torch file")
    with pytest.raises(ConfigError, match=r"cannot read Mask R-CNN weights .*junk\.pth"):
        load_maskrcnn(tmp_path / "junk.pth")
    torch.save({"model": {"conv.weight": torch.zeros(1)}}, tmp_path / "other.pth")
    with pytest.raises(ConfigError, match=r"other\.pth is not a maskrcnn_resnet50_fpn state_dict"):
        load_maskrcnn(tmp_path / "other.pth")
    torch.save([1, 2], tmp_path / "list.pth")
    with pytest.raises(ConfigError, match=r"list\.pth does not hold a state_dict"):
        load_maskrcnn(tmp_path / "list.pth")
    with pytest.raises(MaskError, match="no images to segment"):
        segment_to_coco([], tmp_path / "missing.pth", tmp_path / "m.json")


def test_base_package_imports_without_torch():
    code = ("import sys; import kitti_prep.instances.coco, kitti_prep.instances.align, "
            "kitti_prep.instances.stage, kitti_prep.instances.struct2depth, "
            "kitti_prep.commands.segment, kitti_prep.cli; kitti_prep.cli.make_parser(); "
            "print(sorted(m for m in ('torch', 'torchvision') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
