"""Predictions to evaluate: a ``preds.h5`` from ``kitti-prep predict``, or KITTI-format PNG folders.

``preds.h5`` (the brief's contract; N triplets, arrays padded to the largest native size):
``key`` (N,) str (key of frame t), ``size`` (N, 2) int32 native (H, W), ``disp`` (N, Hmax, Wmax)
float32 left disparity of frame t in **native** pixels, ``depth`` (N, Hmax, Wmax) float32 metres,
``K`` (N, 3, 3) native, ``baseline`` (N,), ``T_src_tgt`` (N, 2, 4, 4) (t -> t-1, t -> t+1),
``instances`` (N, Hmax, Wmax) uint8, ``instance_class`` (N, M) int16, ``pseudo_motion``
(N, M, 2, 4, 4) (points of instance k = slot k-1 in camera t -> camera s), ``obj_motion``.

A file whose ``disp`` is smaller than the native size (e.g. the network's 192 x 640 output) is
accepted too: disparity is resized bilinearly and multiplied by ``W_native / W_small``
(disparity scales with width), depth is resized bilinearly (metres do not scale), the instance
map with nearest neighbour; ``K`` is still read as native. Rows that ``predict`` wrote at the
shard's size because the shard did not know the native one (file attribute ``size_source`` =
``"shard"``, or ``"mixed"`` with the keys in ``shard_size_keys``) are brought to the ground
truth's size the same way, with ``K`` rescaled (:func:`resize_prediction`).

A submission folder holds ``disp_0/``, ``disp_1/`` and ``flow/`` with ``NNNNNN_10.png`` files in
the GT encodings (docs/kitti_formats.md §3.2), as the KITTI server takes them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kitti_prep.errors import CorruptFileError, DataLayoutError, ShapeError


@dataclass
class Prediction:
    """One triplet of a ``preds.h5`` at native size (see the module docstring for the fields)."""

    key: str
    size: tuple[int, int]
    disp: np.ndarray
    depth: np.ndarray | None = None
    K: np.ndarray | None = None
    baseline: float | None = None
    T_src_tgt: np.ndarray | None = None
    instances: np.ndarray | None = None
    instance_class: np.ndarray | None = None
    pseudo_motion: np.ndarray | None = None
    native: bool = True
    """False when ``predict`` stored this row at the shard's size (native size unknown)."""


def _to_native(arr: np.ndarray, size: tuple[int, int], kind: str) -> np.ndarray:
    import cv2

    h, w = size
    if arr.shape[0] >= h and arr.shape[1] >= w:
        return arr[:h, :w]
    small_w = arr.shape[1]
    if kind == "labels":
        return cv2.resize(arr, (w, h), interpolation=cv2.INTER_NEAREST)
    out = cv2.resize(arr.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    return out * np.float32(w / small_w) if kind == "disp" else out


class PredictionFile:
    """Read-only access to a ``preds.h5``: ``len(f)``, ``f.keys``, ``f[i] -> Prediction``.

    Args:
        path: the file.

    Raises:
        DataLayoutError: the file does not exist.
        CorruptFileError: not an HDF5 file, or ``key``/``size``/``disp`` missing or inconsistent.
    """

    REQUIRED = ("key", "size", "disp")

    def __init__(self, path: str | Path):
        import h5py

        self.path = Path(path)
        if not self.path.is_file():
            raise DataLayoutError(f"predictions file {self.path} not found (write it with "
                                  f"kitti-prep predict)")
        try:
            self._h5 = h5py.File(self.path, "r")
        except OSError as exc:
            raise CorruptFileError(f"predictions file {self.path} is not a readable HDF5 file "
                                   f"({exc})") from None
        missing = [k for k in self.REQUIRED if k not in self._h5]
        if missing:
            self.close()
            raise CorruptFileError(f"predictions file {self.path} lacks the dataset(s) "
                                   f"{', '.join(missing)} of the preds.h5 format")
        self.keys = [k.decode() if isinstance(k, bytes) else str(k) for k in self._h5["key"][()]]
        source = self._h5.attrs.get("size_source", "native")
        source = source.decode() if isinstance(source, bytes) else str(source)
        if source == "shard":
            self._shard_keys = set(self.keys)
        elif source == "mixed":
            self._shard_keys = set(json.loads(self._h5.attrs.get("shard_size_keys", "[]")))
        else:
            self._shard_keys = set()
        n = len(self.keys)
        for name in self._h5:
            ds = self._h5[name]
            rows = ds.shape[0] if isinstance(ds, h5py.Dataset) and ds.ndim else None
            if rows is not None and rows != n:
                self.close()
                raise CorruptFileError(f"predictions file {self.path}: dataset {name} has {rows} "
                                       f"rows but key has {n}")

    def __len__(self) -> int:
        return len(self.keys)

    def __enter__(self) -> "PredictionFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._h5.close()

    def has(self, name: str) -> bool:
        return name in self._h5

    def require(self, names: tuple[str, ...], purpose: str) -> None:
        """Raise CorruptFileError naming the datasets missing for ``purpose``."""
        missing = [n for n in names if n not in self._h5]
        if missing:
            raise CorruptFileError(f"predictions file {self.path} lacks {', '.join(missing)}, "
                                   f"needed for {purpose}")

    def __getitem__(self, i: int) -> Prediction:
        h5 = self._h5
        size = tuple(int(x) for x in h5["size"][i])
        pred = Prediction(key=self.keys[i], size=size,
                          disp=_to_native(np.asarray(h5["disp"][i], np.float32), size, "disp"),
                          native=self.keys[i] not in self._shard_keys)
        if "depth" in h5:
            pred.depth = _to_native(np.asarray(h5["depth"][i], np.float32), size, "depth")
        if "instances" in h5:
            pred.instances = _to_native(np.asarray(h5["instances"][i], np.uint8), size, "labels")
        for name in ("K", "T_src_tgt", "instance_class", "pseudo_motion"):
            if name in h5:
                setattr(pred, name, np.asarray(h5[name][i]))
        if "baseline" in h5:
            pred.baseline = float(h5["baseline"][i])
        return pred


def resize_prediction(pred: Prediction, size: tuple[int, int]) -> Prediction:
    """A prediction brought to another image size (the ground truth's).

    Disparity is resized bilinearly and multiplied by ``W_new / W_old``; depth is resized
    bilinearly; the instance map with nearest neighbour; ``K`` with
    :func:`kitti_prep.geometry.scale_intrinsics` (pixel-centre convention). Motions are metric
    and unchanged.

    Args:
        pred: the prediction at ``pred.size``.
        size: target ``(H, W)``.

    Returns:
        A new :class:`Prediction` of size ``size``, marked native.
    """
    import cv2

    from kitti_prep.geometry import resize_labels, scale_intrinsics

    h, w = size
    if tuple(pred.size) == (h, w):
        return pred

    def linear(a):
        return cv2.resize(np.asarray(a, np.float32), (w, h), interpolation=cv2.INTER_LINEAR)

    return Prediction(
        key=pred.key, size=(h, w), disp=linear(pred.disp) * np.float32(w / pred.size[1]),
        depth=None if pred.depth is None else linear(pred.depth),
        K=None if pred.K is None else scale_intrinsics(pred.K, pred.size, (h, w)),
        baseline=pred.baseline, T_src_tgt=pred.T_src_tgt,
        instances=None if pred.instances is None else resize_labels(pred.instances, (h, w)),
        instance_class=pred.instance_class, pseudo_motion=pred.pseudo_motion, native=True)


def read_submission(folder: str | Path, scene: str, names: tuple[str, ...],
                    size: tuple[int, int]) -> dict[str, np.ndarray]:
    """Read one scene of a KITTI-format result folder.

    Args:
        folder: holds ``disp_0/``, ``disp_1/``, ``flow/``.
        scene: 6-digit scene id.
        names: which of ``disp_0``, ``disp_1``, ``flow`` to read.
        size: the GT's native ``(H, W)``; every file must have it.

    Returns:
        ``name`` and ``name + "_valid"`` arrays per name read.

    Raises:
        DataLayoutError: a file is missing. CorruptFileError: wrong encoding (as the devkit:
            disparity 1-channel 16-bit, flow 3-channel 16-bit). ShapeError: wrong size.
    """
    from kitti_prep.io.gt import read_disparity, read_flow

    out = {}
    for name in names:
        path = Path(folder) / name / f"{scene}_10.png"
        if not path.is_file():
            raise DataLayoutError(f"result file {path} not found (a KITTI result folder holds "
                                  f"disp_0/, disp_1/ and flow/ with NNNNNN_10.png files)")
        value, valid = (read_flow if name == "flow" else read_disparity)(path)
        if valid.shape != tuple(size):
            raise ShapeError(f"result file {path} is {valid.shape[1]} x {valid.shape[0]} px but "
                             f"the ground truth is {size[1]} x {size[0]} px; write results at the "
                             f"native image size")
        out[name], out[name + "_valid"] = value, valid
    return out


def submission_scenes(folder: str | Path, name: str) -> list[str]:
    """Scene ids with a ``<name>/NNNNNN_10.png`` in a result folder, sorted.

    Raises:
        DataLayoutError: the sub-folder does not exist or holds no result.
    """
    sub = Path(folder) / name
    scenes = sorted(p.name[:6] for p in sub.glob("[0-9][0-9][0-9][0-9][0-9][0-9]_10.png"))
    if not scenes:
        raise DataLayoutError(f"result folder {sub} not found or empty (expected "
                              f"{name}/NNNNNN_10.png files in the KITTI result format)")
    return scenes


def estimate_from_prediction(pred: Prediction, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Estimates of one ``preds.h5`` triplet in the devkit's terms.

    ``disp_0`` is the predicted disparity; ``flow`` and ``disp_1`` come from view synthesis
    (:func:`kitti_prep.evaluate.flow_from_motion.synthesize_flow`) with the predicted depth (or
    ``fx * b / disp`` when the file has no depth), ``K``, ``T_src_tgt[1]`` and
    ``pseudo_motion[:, 1]`` (instance id k uses slot k-1; ids of slots with class 0 are static);
    ``depth`` the predicted depth.

    Raises:
        CorruptFileError: a field needed for ``names`` is absent.
    """
    from kitti_prep.evaluate.flow_from_motion import synthesize_flow

    out: dict[str, np.ndarray] = {}
    disp = pred.disp
    out["disp_0"] = disp
    out["disp_0_valid"] = np.isfinite(disp) & (disp >= 0)
    depth = pred.depth
    if depth is None and (pred.K is not None and pred.baseline is not None):
        with np.errstate(divide="ignore"):
            depth = np.where(disp > 0, pred.K[0, 0] * pred.baseline / disp, np.inf)
        depth = depth.astype(np.float32)
    if "depth" in names:
        if depth is None:
            raise CorruptFileError(f"prediction {pred.key} has neither depth nor K and baseline")
        out["depth"] = depth
    if "flow" in names or "disp_1" in names:
        if depth is None or pred.K is None or pred.baseline is None or pred.T_src_tgt is None:
            raise CorruptFileError(f"prediction {pred.key} lacks depth, K, baseline or T_src_tgt, "
                                   f"needed to synthesise its flow")
        motions = None if pred.pseudo_motion is None else pred.pseudo_motion[:, 1]
        syn = synthesize_flow(depth, pred.K, pred.baseline, pred.T_src_tgt[1],
                              _used_instances(pred), motions)
        out.update({k: syn[k] for k in ("flow", "flow_valid", "disp_1", "disp_1_valid")})
    return out


def _used_instances(pred: Prediction) -> np.ndarray | None:
    """The instance map with ids of unused slots (class 0, or beyond the motions) set to 0, so
    those pixels move with the ego-motion."""
    if pred.instances is None or pred.pseudo_motion is None:
        return None
    m = len(pred.pseudo_motion)
    used = np.zeros(256, bool)
    if pred.instance_class is None:
        used[1:m + 1] = True
    else:
        cls = np.asarray(pred.instance_class).ravel()[:m]
        used[1:len(cls) + 1] = cls != 0
    return np.where(used[pred.instances], pred.instances, 0).astype(np.uint8)
