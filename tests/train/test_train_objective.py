"""One step's forward pass: the stage's terms, gradients into both networks, a short overfit."""

import pytest
import torch

from kitti_prep.errors import ConfigError
from kitti_prep.train.loop import train
from kitti_prep.train.run_config import ModelConfig, TrainConfig
from kitti_prep.train.instance_input import (CROP_MARGIN, CROP_MIN_PX, instance_boxes,
                                             instance_crops, select_instances)
from kitti_prep.train.loss_weights import stage_weights
from kitti_prep.train.objective import forward_losses
from .train_scene import SceneDataset, make_batch

TINY = ModelConfig("resnet18", base_width=8, obj_width=4)


@pytest.fixture(scope="module")
def batch():
    return make_batch(batch=2, size=(64, 128))[0]


def _nets(seed=0):
    torch.manual_seed(seed)
    return TINY.build()


def test_forward_losses_depth_stage_computes_stereo_terms_only(batch):
    depth_net, obj_net = _nets()
    terms, extra = forward_losses(batch, depth_net, None, "depth", stage_weights("depth"))
    assert set(terms) == {"L_lrp", "L_disp", "L_lr", "L_hint", "total"}
    t = {k: float(v.detach()) for k, v in terms.items()}
    assert t["L_lr"] > 0 and t["L_hint"] > 0
    assert t["total"] == pytest.approx(t["L_lrp"] + 0.5 * t["L_disp"] + t["L_lr"] + t["L_hint"],
                                       rel=1e-6)
    assert extra["depth_t"].shape == (2, 1, 64, 128)


def test_lambda_hint_zero_gives_the_paper_loss_without_hints(batch):
    depth_net, _ = _nets()
    weights = stage_weights("depth", lambda_hint=0)
    terms, _ = forward_losses(batch, depth_net, None, "depth", weights)
    assert "L_hint" not in terms


def test_a_one_map_depth_net_has_no_right_view_terms(batch):
    torch.manual_seed(0)
    depth_net, _ = ModelConfig("resnet18", base_width=8, obj_width=4, disparity_maps=1).build()
    terms, _ = forward_losses(batch, depth_net, None, "depth", stage_weights("depth"))
    assert set(terms) == {"L_lrp", "L_disp", "L_hint", "total"}


@pytest.mark.parametrize("stage", ["depth", "joint"])
def test_a_batch_gradient_is_the_mean_of_its_halves(stage):
    """Every term is a mean of per-image means, the right-view ones included (a mirrored
    sample counting 0), so a batch split over processes gives the whole batch's gradient
    (BatchNorm in eval mode here, so that the halves use the same statistics)."""
    samples = [SceneDataset(n=4)[i] for i in range(4)]
    # a mirrored sample (second camera on the left) has no right view: its terms count 0
    samples[1] = dict(samples[1], baseline=-samples[1]["baseline"])
    depth_net, obj_net = _nets()
    depth_net.eval(), obj_net.eval()

    def grads(part):
        depth_net.zero_grad(), obj_net.zero_grad()
        terms, _ = forward_losses(torch.utils.data.default_collate(part), depth_net, obj_net,
                                  stage, stage_weights(stage))
        terms["total"].backward()
        return [p.grad.clone() for p in depth_net.parameters()]

    whole, first, second = grads(samples), grads(samples[:2]), grads(samples[2:])
    for g, a, b in zip(whole, first, second):
        assert torch.allclose(g, (a + b) / 2, rtol=1e-4, atol=1e-5 * float(g.abs().max()))


def test_forward_losses_joint_gradients_reach_both_networks(batch):
    depth_net, obj_net = _nets()
    terms, extra = forward_losses(batch, depth_net, obj_net, "joint", stage_weights("joint"))
    assert set(terms) == {"L_p", "L_p_static", "L_p_dynamic", "L_lrp", "L_disp", "L_lr", "L_hint",
                          "L_gc", "total"}
    assert float(terms["L_p_dynamic"].detach()) > 0 and len(extra["batch_index"]) == 2
    terms["total"].backward()
    grads = [p.grad for p in depth_net.parameters()]
    assert all(g is not None and float(g.abs().sum()) > 0 for g in grads)
    # ObjMotion-net's prediction layer starts at zero: only it has a gradient at the first step
    assert float(obj_net.pred.weight.grad.abs().sum()) > 0


def test_forward_losses_objmotion_stage_keeps_depth_net_frozen(batch):
    depth_net, obj_net = _nets()
    depth_net.eval()
    terms, _ = forward_losses(batch, depth_net, obj_net, "objmotion", stage_weights("objmotion"))
    assert "L_lrp" not in terms and "L_disp" not in terms
    terms["total"].backward()
    assert all(p.grad is None for p in depth_net.parameters())
    assert all(p.grad is not None for p in obj_net.parameters())


def test_l_gc_gradient_reaches_objmotion_net_only(batch):
    depth_net, obj_net = _nets()
    terms, _ = forward_losses(batch, depth_net, obj_net, "joint", stage_weights("joint"))
    terms["L_gc"].backward()
    assert float(obj_net.pred.bias.grad.abs().sum()) > 0
    assert all(p.grad is None for p in depth_net.parameters())  # depths are detached in L_gc


def test_untrained_objmotion_net_warps_objects_with_the_ego_motion(batch):
    depth_net, obj_net = _nets()
    with torch.no_grad():
        _, extra = forward_losses(batch, depth_net, obj_net, "joint", stage_weights("joint"))
    T = batch["T_src_tgt"][extra["batch_index"]]
    assert torch.allclose(extra["pseudo_motion"], T, atol=1e-6)


def test_lambda_gc_zero_is_the_ablation(batch):
    w = stage_weights("joint", lambda_gc=0)
    assert w.lambda_gc == 0.0 and stage_weights("joint").lambda_gc == 1.0
    depth_net, obj_net = _nets()
    with torch.no_grad():
        terms, _ = forward_losses(batch, depth_net, obj_net, "joint", w)
    t = {k: float(v) for k, v in terms.items()}
    assert t["total"] == pytest.approx(t["L_p"] + t["L_lrp"] + 25 * t["L_disp"] + t["L_lr"]
                                       + t["L_hint"], rel=1e-6)
    with pytest.raises(ConfigError, match="lambda_gc must be >= 0"):
        stage_weights("joint", lambda_gc=-1)


def test_forward_losses_without_instances_has_no_dynamic_term():
    b, _ = make_batch(with_instance=False, size=(64, 128))
    depth_net, obj_net = _nets()
    terms, extra = forward_losses(b, depth_net, obj_net, "joint", stage_weights("joint"))
    assert float(terms["L_p_dynamic"].detach()) == 0.0 and float(terms["L_gc"].detach()) == 0.0
    assert extra["pseudo_motion"] is None


def test_select_instances_needs_class_and_pixels():
    labels = torch.zeros(2, 4, 4, dtype=torch.long)
    labels[0, 0, 0], labels[1, 1, 1] = 1, 2
    classes = torch.tensor([[3, 3], [0, 8]])  # instance 2 of image 0 has no pixels
    bi, ii = select_instances(labels, classes, limit=10)
    assert bi.tolist() == [0, 1] and ii.tolist() == [1, 2]
    assert select_instances(labels, classes, limit=1)[0].tolist() == [0]


def test_stage_weights_follow_the_paper():
    j = stage_weights("joint")
    assert (j.lambda_p, j.lambda_lrp, j.lambda_disp, j.lambda_gc) == (1, 1, 25, 1)
    d = stage_weights("depth")
    assert (d.lambda_p, d.lambda_lrp, d.lambda_disp, d.lambda_gc) == (0, 1, 0.5, 0)  # pre-training
    assert stage_weights("depth", lambda_disp=25).lambda_disp == 25
    with pytest.raises(ConfigError, match="unknown stage 'pose'"):
        stage_weights("pose")


def test_forward_losses_rejects_missing_objmotion_net(batch):
    depth_net, _ = _nets()
    with pytest.raises(ConfigError, match="needs an ObjMotion-net"):
        forward_losses(batch, depth_net, None, "joint", stage_weights("joint"))


def test_train_overfits_one_sample(tmp_path):
    """The paper's four losses alone (no hints) fit one sample within 24 steps."""
    cfg = TrainConfig(stage="joint", steps=24, batch=1, lr_depth=3e-3, lr_objmotion=1e-3,
                      lambda_hint=0.0, model=TINY)
    result = train(SceneDataset(n=1), tmp_path / "run", cfg, quiet=True)
    import csv

    rows = list(csv.DictReader(open(result.log)))
    first, last = float(rows[0]["total"]), float(rows[-1]["total"])
    assert len(rows) == 24
    assert last < first / 3
    assert float(rows[-1]["L_lrp"]) < 0.3 * float(rows[0]["L_lrp"])
    assert float(rows[-1]["L_p"]) < 0.5 * float(rows[0]["L_p"])
    assert float(rows[-1]["L_gc"]) < 0.5 * float(rows[0]["L_gc"])


def test_forward_losses_returns_both_pseudo_and_own_object_motion(batch):
    depth_net, obj_net = _nets()
    with torch.no_grad():
        _, extra = forward_losses(batch, depth_net, obj_net, "joint", stage_weights("joint"))
    P, O = extra["pseudo_motion"], extra["object_motion"]
    T = batch["T_src_tgt"][extra["batch_index"]]
    assert torch.allclose(T @ O, P, atol=1e-5)


def test_forward_losses_treats_ids_beyond_the_class_slots_as_background():
    b, _ = make_batch(size=(64, 128))
    b["instances"] = b["instances"] * 7  # id 7, but only two class slots
    depth_net, obj_net = _nets()
    with torch.no_grad():
        terms, extra = forward_losses(b, depth_net, obj_net, "joint", stage_weights("joint"))
    assert len(extra["batch_index"]) == 0 and float(terms["L_p_dynamic"]) == 0.0


def test_depth_stage_trains_on_the_drawn_frame_of_each_sample(batch):
    # frame 0 of sample 0 and frame 2 of sample 1, against a batch whose frame t holds those
    depth_net, _ = _nets()
    drawn = dict(batch, depth_frame=torch.tensor([0, 2]))
    moved = dict(batch)
    for key in ("left", "right"):
        x = batch[key].clone()
        x[0, 1], x[1, 1] = batch[key][0, 0], batch[key][1, 2]
        moved[key] = x
    w = stage_weights("depth")
    a, ea = forward_losses(drawn, depth_net, None, "depth", w)
    b, eb = forward_losses(moved, depth_net, None, "depth", w)
    assert a["total"].item() == pytest.approx(b["total"].item(), rel=1e-6)
    assert torch.allclose(ea["depth_t"], eb["depth_t"])
    c, _ = forward_losses(batch, depth_net, None, "depth", w)
    assert c["total"].item() != pytest.approx(a["total"].item(), rel=1e-4)


def test_instance_boxes_cover_every_frame_with_a_margin():
    masks = torch.zeros(3, 3, 20, 40, dtype=torch.bool)
    masks[0, 0, 4:8, 10:20] = True  # rows 4..7, columns 10..19
    masks[0, 2, 6:12, 16:30] = True  # the union spans rows 4..11, columns 10..29
    masks[1, 1, 5, 7] = True  # one pixel: the smallest box
    box = instance_boxes(masks)
    m = 0.5 + CROP_MARGIN
    assert torch.allclose(box[0], torch.tensor([20 - 20 * m, 8 - 8 * m, 20 + 20 * m, 8 + 8 * m]))
    half = CROP_MIN_PX / 2
    assert torch.allclose(box[1], torch.tensor([7.5 - half, 5.5 - half, 7.5 + half, 5.5 + half]))
    assert box[2].tolist() == [0.0, 0.0, 40.0, 20.0]  # no pixel: the whole image


def test_instance_crops_resample_the_box_and_give_each_pixel_its_ray():
    h, w = 24, 48
    labels = torch.zeros(1, 3, h, w, dtype=torch.long)
    labels[0, :, 6:18, 8:32] = 1  # a 12 x 24 box; with the margin 14.4 x 28.8
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32),
                          torch.arange(w, dtype=torch.float32), indexing="ij")
    left = torch.stack([u, v, u + v]).expand(1, 3, 3, h, w).clone()  # channels: u, v, u + v
    K = torch.tensor([[[30.0, 0, 20.0], [0, 25.0, 11.0], [0, 0, 1]]])
    size = (12, 24)
    x = instance_crops(left, labels, K, torch.tensor([0]), torch.tensor([1]), size=size)
    assert x.shape == (1, 11, *size)
    x0, y0, x1, y1 = instance_boxes(labels == 1).squeeze(0).tolist()
    uc = x0 + (torch.arange(size[1]) + 0.5) * (x1 - x0) / size[1] - 0.5  # crop pixel centres
    vc = y0 + (torch.arange(size[0]) + 0.5) * (y1 - y0) / size[0] - 0.5
    assert torch.allclose(x[0, 9], ((uc - 20.0) / 30.0).expand(*size), atol=1e-6)
    assert torch.allclose(x[0, 10], ((vc - 11.0) / 25.0)[:, None].expand(*size), atol=1e-6)
    inside = (uc >= 8) & (uc <= 31)  # bilinear samples between mask pixels only
    rows = (vc >= 6) & (vc <= 17)
    for f in range(3):
        assert torch.allclose(x[0, 3 * f][rows][:, inside], uc[inside].expand(int(rows.sum()), -1),
                              atol=1e-4)
        assert torch.allclose(x[0, 3 * f + 1][rows][:, inside],
                              vc[rows][:, None].expand(-1, int(inside.sum())), atol=1e-4)
    assert float(x[0, :9, :, 0].abs().max()) == 0.0  # the margin is outside the mask


def _depth_net_gets_a_gradient(batch, instance_depth: str, term: str) -> bool:
    depth_net, obj_net = _nets()
    w = stage_weights("joint", instance_depth=instance_depth)
    terms, _ = forward_losses(batch, depth_net, obj_net, "joint", w)
    terms[term].backward()
    return any(p.grad is not None and float(p.grad.abs().sum()) > 0
               for p in depth_net.parameters())


@pytest.mark.parametrize("instance_depth, gc_trains_depth", [("joint", True),
                                                             ("photometric", False),
                                                             ("detached", False)])
def test_instance_depth_says_whether_l_gc_trains_depth_net(batch, instance_depth,
                                                           gc_trains_depth):
    assert _depth_net_gets_a_gradient(batch, instance_depth, "L_gc") == gc_trains_depth


def test_instance_depth_photometric_trains_depth_net_through_l_p_on_instance_pixels(batch):
    """L_p's static pixels train Depth-net in every variant; on instance pixels only where
    asked: the gradient with 'photometric' is the detached one plus the instance pixels'."""
    grads = {}
    for variant in ("detached", "photometric"):
        depth_net, obj_net = _nets()
        terms, _ = forward_losses(batch, depth_net, obj_net, "joint",
                                  stage_weights("joint", instance_depth=variant))
        terms["L_p"].backward()
        grads[variant] = torch.cat([p.grad.flatten() for p in depth_net.parameters()
                                    if p.grad is not None])
    assert float((grads["photometric"] - grads["detached"]).abs().max()) > 0


@pytest.mark.parametrize("detach", [True, False])
def test_photometric_term_detaches_the_depth_of_dynamic_pixels_only_when_asked(detach):
    """Every pixel dynamic: detached, no gradient reaches the depth; joint, it does."""
    from kitti_prep.train.depth_net import SCALES
    from kitti_prep.train.depth_pass import DepthPass
    from kitti_prep.train.loss_terms import photometric_term

    torch.manual_seed(0)
    b, h, w = 1, 16, 32
    left = torch.rand(b, 3, 3, h, w)
    depth = [torch.full((3 * b, 1, h // 2**s, w // 2**s), 8.0, requires_grad=True)
             for s in SCALES]
    dp = DepthPass([0, 1, 2], depth, depth, depth)
    K = torch.tensor([[[20.0, 0, 16], [0, 20.0, 8], [0, 0, 1]]])
    T = torch.eye(4).repeat(b, 2, 1, 1)
    T[:, 0, 2, 3], T[:, 1, 2, 3] = 0.5, -0.5
    table = T[:, None].clone()  # one instance slot, moving with the ego-motion
    labels_t = torch.ones(b, h, w, dtype=torch.long)
    dynamic = torch.ones(b, 1, h, w, dtype=torch.bool)
    out = photometric_term(left, dp, K, T, table, labels_t, dynamic, None, 0.85,
                           detach_dynamic=detach)
    out["L_p"].backward()
    grads = [d.grad for d in depth]
    if detach:
        assert all(g is None or float(g.abs().sum()) == 0.0 for g in grads)
    else:
        assert float(grads[0].abs().sum()) > 0


@torch.no_grad()
def test_instance_stereo_separate_weighs_instances_as_much_as_the_rest(batch):
    depth_net, _ = _nets()
    pooled, _ = forward_losses(batch, depth_net, None, "depth", stage_weights("depth"))
    depth_net, _ = _nets()
    separate, _ = forward_losses(batch, depth_net, None, "depth",
                                 stage_weights("depth", instance_stereo="separate"))
    # the batch's frames hold instances: two means (about twice one mean) instead of one
    assert float(separate["L_lrp"]) > 1.2 * float(pooled["L_lrp"])
    assert float(separate["L_disp"]) == pytest.approx(float(pooled["L_disp"]), rel=1e-6)


@torch.no_grad()
def test_instance_stereo_separate_without_instances_is_the_pooled_loss():
    b = make_batch(batch=2, size=(64, 128))[0]
    b = dict(b, instances=torch.zeros_like(b["instances"]))
    depth_net, _ = _nets()
    pooled, _ = forward_losses(b, depth_net, None, "depth", stage_weights("depth"))
    depth_net, _ = _nets()
    separate, _ = forward_losses(b, depth_net, None, "depth",
                                 stage_weights("depth", instance_stereo="separate"))
    for k in ("L_lrp", "L_hint", "total"):
        assert float(separate[k]) == pytest.approx(float(pooled[k]), rel=1e-6)


@pytest.mark.parametrize("name, value", [("instance_stereo", "both"),
                                         ("instance_depth", "attached")])
def test_stage_weights_rejects_unknown_switch_values(name, value):
    with pytest.raises(ConfigError, match=f"unknown {name} '{value}'; valid: "):
        stage_weights("joint", **{name: value})


def test_min_reprojection_changes_only_l_p(batch):
    depth_net, obj_net = _nets()
    with torch.no_grad():
        mean, _ = forward_losses(batch, depth_net, obj_net, "joint", stage_weights("joint"))
        best, _ = forward_losses(batch, depth_net, obj_net, "joint",
                                 stage_weights("joint", min_reprojection=True))
    assert float(best["L_p"]) < float(mean["L_p"])
    for k in ("L_lrp", "L_disp", "L_gc"):
        assert float(best[k]) == pytest.approx(float(mean[k]), rel=1e-6)


@pytest.mark.parametrize("flag, values", [("--instance-depth", "INSTANCE_DEPTH"),
                                          ("--instance-stereo", "INSTANCE_STEREO")])
def test_train_command_offers_every_value_of_the_switch(flag, values):
    import argparse

    from kitti_prep.commands import train as train_command
    from kitti_prep.train import loss_weights

    parser = argparse.ArgumentParser()
    train_command.add_parser(parser.add_subparsers())
    sub = parser._subparsers._group_actions[0].choices["train"]
    action = next(a for a in sub._actions if flag in a.option_strings)
    assert tuple(action.choices) == getattr(loss_weights, values)
