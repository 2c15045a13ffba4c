"""Depth-net and ObjMotion-net: shapes, ranges, initial state and input checks."""

import pytest
import torch

from kitti_prep.errors import ConfigError, ShapeError
from kitti_prep.train.depth_net import MAX_DISPARITY, DepthNet, disparity_to_depth
from kitti_prep.train.objmotion_net import ObjMotionNet, matrix_to_motion, motion_to_matrix
from kitti_prep.train.resnet import ResNetEncoder


def test_resnet_encoder_standard_channels_and_strides():
    x = torch.rand(1, 3, 64, 96)
    for name, channels in (("resnet18", (64, 64, 128, 256, 512)),
                           ("resnet50", (64, 256, 512, 1024, 2048))):
        enc = ResNetEncoder(name)
        assert enc.channels == channels
        if name == "resnet18":
            feats = enc(x)
            assert [f.shape[1] for f in feats] == list(channels)
            assert [f.shape[-1] for f in feats] == [48, 24, 12, 6, 3]


def test_resnet50_parameter_count_matches_the_standard_net():
    enc = ResNetEncoder("resnet50")
    n = sum(p.numel() for p in enc.parameters())
    assert n == 23_508_032  # torchvision resnet50 without its fc layer


def test_resnet_encoder_rejects_unknown_name():
    with pytest.raises(ConfigError, match="unknown encoder 'vgg'"):
        ResNetEncoder("vgg")
    with pytest.raises(ConfigError, match="base_width"):
        ResNetEncoder("resnet18", base_width=0)


def test_depth_net_four_scales_at_the_initial_disparity():
    net = DepthNet("resnet50", base_width=8, init_disparity=0.05).eval()
    with torch.no_grad():
        out = net(torch.rand(2, 3, 64, 128))
    assert [tuple(o.shape) for o in out] == [(2, 1, 64 // 2**s, 128 // 2**s) for s in range(4)]
    for o in out:
        assert float(o.min()) > 0 and float(o.max()) < MAX_DISPARITY
        # the untrained net sits near its initial disparity, not on a saturated plateau
        assert 0.02 < float(o.median()) < 0.12


@pytest.mark.parametrize("mode", ["residual", "concat", "none"])
def test_two_map_depth_net_starts_its_right_map_as_the_left_one(mode):
    torch.manual_seed(0)
    net = DepthNet("resnet18", base_width=8, coarse_to_fine=mode, disparity_maps=2).eval()
    with torch.no_grad():
        out = net(torch.rand(2, 3, 64, 128))
    assert [tuple(o.shape) for o in out] == [(2, 2, 64 // 2**s, 128 // 2**s) for s in range(4)]
    for o in out:
        assert torch.equal(o[:, 0], o[:, 1])


def test_depth_net_eval_mode_output_varies_with_the_image():
    # no decoder normalisation: eval-mode outputs are not one clamped value over large areas
    torch.manual_seed(0)
    net = DepthNet("resnet18", base_width=8).eval()
    with torch.no_grad():
        out = net(torch.rand(1, 3, 64, 128))[0]
    _, counts = torch.unique(out, return_counts=True)
    assert int(counts.max()) < 0.01 * out.numel()


def test_disparity_to_depth_is_fx_baseline_over_pixels():
    disp = torch.tensor([0.1, 0.01]).view(2, 1, 1, 1)
    fx, base = torch.tensor([720.0, 720.0]), torch.tensor([0.54, -0.54])
    depth = disparity_to_depth(disp, fx, base, 1242.0)
    expected = 720 * 0.54 / (torch.tensor([0.1, 0.01]) * 1242)
    assert torch.allclose(depth.flatten(), expected)


def test_depth_net_rejects_bad_inputs_and_settings():
    net = DepthNet("resnet18", base_width=8)
    with pytest.raises(ShapeError, match="divisible by 32"):
        net(torch.rand(1, 3, 50, 64))
    with pytest.raises(ShapeError, match=r"\(B, 3, H, W\)"):
        net(torch.rand(1, 1, 64, 64))
    with pytest.raises(ConfigError, match="max_disparity must be in"):
        DepthNet(max_disparity=0.0)
    with pytest.raises(ConfigError, match="init_disparity 0.5 must lie inside"):
        DepthNet(init_disparity=0.5)
    with pytest.raises(ConfigError, match="disparity_maps must be 1 or 2, got 3"):
        DepthNet(disparity_maps=3)


def test_depth_net_normalises_only_in_the_encoder():
    net = DepthNet("resnet18", base_width=8)
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in net.encoder.modules())
    for part in (net.up0, net.up1, net.heads):
        assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in part.modules())


@pytest.mark.parametrize("mode, channels", [("crop", 11), ("full", 9)])
def test_objmotion_net_starts_static_and_scales_translation_and_rotation_apart(mode, channels):
    net = ObjMotionNet(width=4, input_mode=mode)
    ego = torch.rand(3, 2, 6)
    with torch.no_grad():
        out = net(torch.rand(3, channels, 64, 96), ego)
    assert out.shape == (3, 2, 6)
    assert float(out.abs().max()) == 0.0  # zero prediction layer: every object static at start
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
    with torch.no_grad():
        net.pred.bias.fill_(1.0)
        out = net(torch.rand(1, channels, 64, 96), ego[:1])
    assert torch.allclose(out[0, :, :3], torch.ones(2, 3))  # metres
    assert torch.allclose(out[0, :, 3:], torch.full((2, 3), 0.01))  # radians
    with pytest.raises(ShapeError, match=rf"'{mode}' input\) expects \(N, {channels}, H, W\)"):
        net(torch.rand(1, 3, 64, 96), ego[:1])
    with pytest.raises(ShapeError, match=r"ego-motion vectors \(N, 2, 6\)"):
        net(torch.rand(1, channels, 64, 96), ego)


def test_objmotion_net_rejects_an_unknown_input_mode():
    with pytest.raises(ValueError, match="input_mode must be one of crop, full, got 'box'"):
        ObjMotionNet(input_mode="box")


@pytest.mark.parametrize("mode, channels", [("crop", 11), ("full", 9)])
def test_objmotion_net_sees_the_ego_motion(mode, channels):
    torch.manual_seed(0)
    net = ObjMotionNet(width=4, input_mode=mode)
    torch.nn.init.normal_(net.pred.weight)
    x = torch.rand(1, channels, 64, 96)
    with torch.no_grad():
        a = net(x, torch.zeros(1, 2, 6))
        b = net(x, torch.full((1, 2, 6), 0.5))
    assert float((a - b).abs().max()) > 1e-4


def test_matrix_to_motion_inverts_motion_to_matrix():
    v = torch.tensor([[0.3, -0.1, 1.2, 0.02, -0.3, 0.1], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    assert torch.allclose(matrix_to_motion(motion_to_matrix(v)), v, atol=1e-6)


def test_encoder_loads_torchvision_weights(tmp_path):
    torchvision = pytest.importorskip("torchvision", reason="needs the [maskrcnn] extra: pip install 'kitti-prep[maskrcnn]'")
    from kitti_prep.errors import CheckpointError
    from kitti_prep.train.resnet import load_encoder_weights

    ref = torchvision.models.resnet18(weights=None).eval()
    path = tmp_path / "r18.pth"
    torch.save(ref.state_dict(), path)
    enc = ResNetEncoder("resnet18").eval()
    assert load_encoder_weights(enc, path) == ["fc.weight", "fc.bias"]
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        f = enc(x)
        y = ref.maxpool(ref.relu(ref.bn1(ref.conv1(x))))
        y = ref.layer4(ref.layer3(ref.layer2(ref.layer1(y))))
    assert torch.allclose(f[-1], y, atol=1e-5)
    with pytest.raises(CheckpointError, match="do not fit this encoder"):
        load_encoder_weights(ResNetEncoder("resnet18", base_width=8), path)
    with pytest.raises(CheckpointError, match="do not exist"):
        load_encoder_weights(enc, tmp_path / "none.pth")


@pytest.mark.parametrize("mode", ["residual", "concat", "none"])
def test_depth_net_coarse_to_fine_modes_start_at_the_initial_disparity(mode):
    torch.manual_seed(0)
    net = DepthNet("resnet18", base_width=8, init_disparity=0.05, coarse_to_fine=mode).eval()
    with torch.no_grad():
        out = net(torch.rand(1, 3, 64, 128))
    for o in out:  # the residual mode starts closest: its heads start with small weights
        assert (0.04 < float(o.median()) < 0.065) if mode == "residual" else \
            (0.02 < float(o.median()) < 0.12)


def test_depth_net_residual_starts_as_the_upsampled_coarsest_scale():
    # the finer heads start with small corrections of the coarsest logit, upsampled
    torch.manual_seed(0)
    net = DepthNet("resnet18", base_width=8, coarse_to_fine="residual").eval()
    with torch.no_grad():
        out = net(torch.rand(1, 3, 64, 128))
    up = torch.logit(out[3] / net.max_disparity)
    for s in (2, 1, 0):
        up = torch.nn.functional.interpolate(up, scale_factor=2, mode="bilinear",
                                             align_corners=False)
        logit = torch.logit(out[s] / net.max_disparity)
        assert float((logit - up).abs().mean()) < 0.1 * float(up.abs().mean())
        up = logit


def test_depth_net_rejects_unknown_coarse_to_fine():
    with pytest.raises(ConfigError, match="unknown coarse_to_fine 'sideways'"):
        DepthNet(coarse_to_fine="sideways")


def test_objmotion_net_starts_with_he_weights_and_zero_biases():
    torch.manual_seed(0)
    net = ObjMotionNet()
    for conv in (m for m in net.convs if isinstance(m, torch.nn.Conv2d)):
        fan_in = conv.weight[0].numel()
        assert float(conv.weight.detach().std()) == pytest.approx((2 / fan_in) ** 0.5, rel=0.1)
        assert float(conv.bias.detach().abs().max()) == 0.0


def test_untrained_objmotion_net_tells_instances_apart():
    """Pooled features of different crops differ by a good part of their size (with torch's
    default initialisation the biases dominate and they differ by under 1 %)."""
    torch.manual_seed(0)
    net = ObjMotionNet()
    x = torch.rand(16, 11, 64, 128) * (torch.rand(16, 1, 1, 1) > 0.3)
    ego = torch.rand(1, 12, 1, 1).expand(16, 12, 64, 128)
    with torch.no_grad():
        f = net.convs(torch.cat([x, ego], 1)).mean(dim=(2, 3))  # (16, C)
        for m in net.convs:
            if isinstance(m, torch.nn.Conv2d):
                m.reset_parameters()  # torch's default
        g = net.convs(torch.cat([x, ego], 1)).mean(dim=(2, 3))
    assert float(f.std(0).mean() / f.abs().mean()) > 0.2
    assert float(g.std(0).mean() / g.abs().mean()) < 0.05
