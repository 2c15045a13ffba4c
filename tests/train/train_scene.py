"""An analytic stereo video for the trainer's tests: exact depth, ego-motion and object motion.

A textured background plane and a textured rectangular object (a small plane patch) are ray-cast
into a left and right camera at t-1, t, t+1. The texture is a sum of smooth sinusoids of the
plane's own coordinates, so bilinear resampling is nearly exact and the photometric loss with the
true depth and motions sits at a small floor. Everything is numpy; :func:`make_batch` returns a
collated batch in the format of ``kitti_prep.train.data.TripletDataset``.
"""

from __future__ import annotations

import numpy as np
import torch

from kitti_prep.geometry import invert, make_transform, matrix_from_euler

H, W = 64, 192
K = np.array([[100.0, 0, (W - 1) / 2 + 2.0], [0, 100.0, (H - 1) / 2 - 1.0], [0, 0, 1]])
BASELINE = 0.54


def _plane(n, d, e1, e2, origin, freq, phase, extent=None):
    return dict(n=np.asarray(n, float) / np.linalg.norm(n), d=float(d), e1=np.asarray(e1, float),
                e2=np.asarray(e2, float), o=np.asarray(origin, float), freq=np.asarray(freq),
                phase=np.asarray(phase), extent=extent)


BACKGROUND = _plane([0.1, -0.15, 1.0], 20.0, [1, 0, -0.1], [0, 1, 0.15], [0, 0, 20],
                    freq=[[0.45, 0.2], [0.25, -0.5], [-0.3, 0.35]], phase=[0.3, 1.1, 2.0])
OBJECT = _plane([0, 0, 1.0], 8.0, [1, 0, 0], [0, 1, 0], [0.6, 0.3, 8.0],
                freq=[[1.3, 0.4], [-0.6, 1.1], [0.9, -0.9]], phase=[0.5, 0.2, 1.7],
                extent=(1.2, 0.7))

T_EGO = np.stack([make_transform(matrix_from_euler([0.0, -0.01, 0.004]), [0.05, 0.0, 0.8]),
                  make_transform(matrix_from_euler([0.002, 0.012, -0.003]), [-0.04, 0.01, -0.9])])
"""Camera t -> camera t-1 and camera t -> camera t+1."""
T_OBJ = np.stack([make_transform(matrix_from_euler([0, 0.02, 0]), [-0.3, 0.0, -0.5]),
                  make_transform(matrix_from_euler([0, -0.02, 0]), [0.3, 0.0, 0.5])])
"""The object's own motion in camera-t coordinates, t -> t-1 and t -> t+1."""


def _cast(plane, T_c_t, K_=K, size=(H, W)):
    """Ray-cast one plane into camera c; returns colour (H,W,3), depth (H,W) (inf = miss)."""
    h, w = size
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    rays = np.stack([u, v, np.ones_like(u)], -1) @ np.linalg.inv(K_).T  # z = 1
    T_t_c = invert(T_c_t)
    C = T_t_c[:3, 3]
    dirs = rays @ T_t_c[:3, :3].T
    lam = (plane["d"] - plane["n"] @ C) / (dirs @ plane["n"])
    P = C + lam[..., None] * dirs
    a = (P - plane["o"]) @ plane["e1"]
    b = (P - plane["o"]) @ plane["e2"]
    col = np.stack([0.5 + 0.22 * np.sin(f[0] * np.pi * a + p) * np.cos(f[1] * np.pi * b + p / 2)
                    + 0.2 * np.sin(2.1 * f[0] * a + f[1] * b)
                    for f, p in zip(plane["freq"], plane["phase"])], -1)
    hit = lam > 0
    if plane["extent"] is not None:
        hit &= (np.abs(a) <= plane["extent"][0]) & (np.abs(b) <= plane["extent"][1])
    return np.clip(col, 0, 1), np.where(hit, lam, np.inf)


def render(T_c_t, T_pseudo_c=None, K_=K, size=(H, W)):
    """Render background (seen through ``T_c_t``) and object (through ``T_pseudo_c``).

    Returns:
        image (H, W, 3) float in [0, 1], depth (H, W) metres, object mask (H, W) bool.
    """
    bg, z_bg = _cast(BACKGROUND, T_c_t, K_, size)
    ob, z_ob = _cast(OBJECT, T_c_t if T_pseudo_c is None else T_pseudo_c, K_, size)
    front = z_ob < z_bg
    return np.where(front[..., None], ob, bg), np.where(front, z_ob, z_bg), front


def right_of(T_c_t, baseline=BASELINE):
    """Transform of the right camera: points of camera t into the right camera at that time."""
    C = np.eye(4)
    C[0, 3] = -baseline
    return C @ T_c_t


def intrinsics(size=(H, W)):
    """K of the scene's camera at another image size (same field of view)."""
    return np.array([[K[0, 0] * size[1] / W, 0, (K[0, 2] + 0.5) * size[1] / W - 0.5],
                     [0, K[1, 1] * size[0] / H, (K[1, 2] + 0.5) * size[0] / H - 0.5], [0, 0, 1]])


def scene_views(moving=True, size=(H, W)):
    """Left/right images, depths and masks of t-1, t, t+1 and the true pseudo motions."""
    K_ = intrinsics(size)
    pseudo = np.stack([T_EGO[k] @ (T_OBJ[k] if moving else np.eye(4)) for k in range(2)])
    cams = [T_EGO[0], np.eye(4), T_EGO[1]]
    obj = [pseudo[0], np.eye(4), pseudo[1]]
    views = {"left": [], "right": [], "depth_left": [], "depth_right": [], "mask": []}
    for c, o in zip(cams, obj):
        im, z, m = render(c, o, K_, size)
        imr, zr, _ = render(right_of(c), right_of(o), K_, size)
        views["left"].append(im)
        views["right"].append(imr)
        views["depth_left"].append(z)
        views["depth_right"].append(zr)
        views["mask"].append(m)
    views = {k: np.stack(v) for k, v in views.items()}
    views["pseudo"] = pseudo
    return views


def make_batch(moving=True, batch=1, with_instance=True, size=(H, W)):
    """A collated batch (as TripletDataset + default_collate) of the analytic scene."""
    v = scene_views(moving, size)
    to_u8 = lambda x: np.round(x * 255).astype(np.uint8)  # noqa: E731
    labels = v["mask"].astype(np.uint8) if with_instance else np.zeros_like(v["mask"], np.uint8)
    one = {
        "key": "scene/0000000001",
        "left": torch.from_numpy(to_u8(v["left"])),
        "right": torch.from_numpy(to_u8(v["right"])),
        "K": torch.tensor(intrinsics(size), dtype=torch.float32),
        "baseline": torch.tensor(BASELINE, dtype=torch.float32),
        "T_src_tgt": torch.tensor(T_EGO, dtype=torch.float32),
        "vo_ok": torch.ones(2, dtype=torch.bool),
        "instances": torch.from_numpy(labels),
        "instance_class": torch.tensor([3 if with_instance else 0, 0], dtype=torch.int64),
        "color": torch.tensor([1.0, 1.0, 1.0, 0.0]),
        "flipped": torch.tensor(False),
    }
    out = {k: (torch.stack([x] * batch) if torch.is_tensor(x) else [x] * batch)
           for k, x in one.items()}
    return out, v


def numpy_sample(moving=True, size=(H, W)):
    """The scene as one numpy sample dict (what ShardDataset returns), plus the views."""
    b, v = make_batch(moving, size=size)
    s = {k: (x[0].numpy() if torch.is_tensor(x) else x[0]) for k, x in b.items()}
    s["instance_class"] = s["instance_class"].astype(np.int16)
    return s, v


class SceneDataset(torch.utils.data.Dataset):
    """A few analytic samples (different colour jitter per stream seed) for loop tests."""

    def __init__(self, n=3, size=(64, 128)):
        b, _ = make_batch(size=size)
        self.sample = {k: (v[0] if torch.is_tensor(v) else v[0]) for k, v in b.items()}
        self.n = n

    def __len__(self):
        return self.n

    def __getitem__(self, item):
        index, seed = item if isinstance(item, tuple) else (item, 0)
        rng = np.random.default_rng([index, seed])
        color = torch.tensor([rng.uniform(0.8, 1.2), rng.uniform(0.8, 1.2), 1.0, 0.0],
                             dtype=torch.float32)
        return dict(self.sample, color=color, key=f"scene/{index:010d}")


def save_untrained(path, model, seed: int) -> None:
    """Write a checkpoint of freshly initialised networks of ``model`` (a ModelConfig), their
    weights drawn after ``torch.manual_seed(seed)``: the "before training" reference."""
    from dataclasses import asdict

    from kitti_prep.train.checkpoint import save_checkpoint

    torch.manual_seed(seed)
    depth_net, obj_net = model.build()
    save_checkpoint(path, {"step": 0, "stage": "depth", "model": asdict(model), "train": {},
                           "depth_net": depth_net.state_dict(),
                           "objmotion_net": obj_net.state_dict(), "rng": {}})
