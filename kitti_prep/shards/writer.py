"""Write one schema-v1 HDF5 shard incrementally, atomically and deterministically.

Usage::

    with ShardWriter(out / "shard-00000.h5", attrs={"config": cfg, "egomotion_source": "gt",
                                                    "created": "2026-01-01T00:00:00Z"}) as w:
        for triplet in triplets:
            w.add(triplet)
    info = w.info          # ShardInfo: file, n_frames, n_triplets, sequences, sha256

The file is written as ``<name>.<pid>-<hex>.tmp`` beside the target (the writing process's id
and 8 random hex digits, so that two writers of one shard never share a temporary), fsynced and
renamed onto ``<name>`` only when the ``with`` block ends without an exception; otherwise the
temporary file is removed and nothing is left behind. Rows are appended one at a time to resizable datasets, so memory does not
grow with the shard. The same input gives a byte-identical file: no wall-clock time is written
(``created`` comes from the caller) and object time stamps are off.

One module on purpose: it is the one class that writes a shard, and its parts (the datasets it
creates, the row appends, the atomic close) share the open file's state. The layout it writes
is :mod:`kitti_prep.shards.schema`; reading is :mod:`kitti_prep.shards.reader`.
"""

from __future__ import annotations

import json
import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kitti_prep import SCHEMA_VERSION, __version__
from kitti_prep.errors import ConfigError, ShapeError, ShardError
from kitti_prep.sample import Frame, Triplet
from kitti_prep.shards import schema
from kitti_prep.shards.digests import write_digests
from kitti_prep.shards.files import LEAKED_FILES, fsync_dir, is_write_failure, sha256_file
from kitti_prep.shards.gt import check_gt
from kitti_prep.shards.schema import IMAGE_SIZE, SMALL_CHUNK, STR_DTYPE

LIBVER = ("v110", "latest")
"""HDF5 format bounds: files stay readable by HDF5 >= 1.10 (and h5py built on it)."""


@dataclass(frozen=True)
class ShardInfo:
    """What a finished shard holds; the manifest entry of that shard.

    Attributes:
        file: file name (no folder), e.g. ``shard-00000.h5``.
        n_frames: rows of ``frames/``.
        n_triplets: rows of ``triplets/``.
        sequences: sorted sequence ids present in the shard.
        sha256: hex digest of the final file.
        size_bytes: size of the final file.
        instance_drops: per-rule sums of ``triplet.info["instances"]`` (numeric values only).
    """

    file: str
    n_frames: int
    n_triplets: int
    sequences: tuple[str, ...]
    sha256: str
    size_bytes: int = 0
    instance_drops: dict[str, float] = field(default_factory=dict)


def _attr_value(value: Any):
    """Map a caller attribute to something HDF5 stores deterministically."""
    if isinstance(value, (dict, list, tuple)):
        return json.dumps(value, sort_keys=True, separators=(",", ":"))
    if isinstance(value, (str, bool, int, float, np.integer, np.floating)):
        return value
    raise ConfigError(
        f"shard attribute value {value!r} of type {type(value).__name__} is not storable; "
        "use str, int, float, bool, or a JSON-serialisable dict/list"
    )


class ShardWriter:
    """Incremental, atomic, deterministic writer of one schema-v1 shard.

    Args:
        path: final file path (its folder must exist); written as ``<path>.<pid>-<random>.tmp``
            first (one per writer, so two copies of a task never share one).
        attrs: file attributes; must hold ``config`` (the resolved pipeline config, a dict or a
            JSON string), ``egomotion_source`` (``"gt"``, ``"vo"``, ``"none"``) and ``created``
            (a string chosen by the caller, e.g. the build's start time, so that rebuilds can be
            byte-identical). Other str/number/dict entries are stored too (dicts as JSON);
            ``schema_version``, ``package_version``, ``compression``, ``compression_opts``,
            ``image_size`` and ``max_instances`` are always the writer's own.
        compression: image codec, one of ``none`` (default: fastest to write and read, see
            tests/bench/bench_compression.py), ``gzip``, ``lzf``, ``blosc-lz4``, ``blosc-zstd``.
            Only ``none`` and ``gzip`` are readable without plugins. Recorded in the file.
            Instances and GT are always compressed (gzip 1 when images are ``none``).
        compression_opts: codec level (gzip 0-9, Blosc clevel 0-9); None for the default.
        image_size: (height, width) every frame must have, pixels.
        max_instances: instance slots M per triplet; None lets M grow to the largest count
            seen in the shard (older rows padded with class 0 / score NaN).

    Raises:
        ConfigError: missing attrs, bad codec, bad ``image_size`` or ``max_instances``.
        ShardError: the target folder does not exist.

    Use it as a context manager; without ``with``, call :meth:`close` on success and
    :meth:`abort` on any failure other than a :class:`ShapeError` from :meth:`add`.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        attrs: dict,
        compression: str = schema.DEFAULT_COMPRESSION,
        compression_opts: int | None = None,
        image_size: tuple[int, int] = IMAGE_SIZE,
        max_instances: int | None = None,
    ):
        self.path = Path(path)
        # one temporary per writer: a cluster may run the same task twice at once
        self.tmp_path = self.path.with_name(
            f"{self.path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
        if not self.path.parent.is_dir():
            raise ShardError(f"shard folder {self.path.parent} does not exist; create it first")
        if not isinstance(attrs, dict):
            raise ConfigError(f"shard attrs must be a dict, got {type(attrs).__name__}")
        missing = [k for k in schema.REQUIRED_ATTRS if k not in attrs]
        if missing:
            raise ConfigError(
                f"shard attrs for {self.path.name} lack {', '.join(missing)} "
                f"(required: {', '.join(schema.REQUIRED_ATTRS)})"
            )
        self.compression, self.level = schema.resolve_compression(compression, compression_opts)
        size = tuple(image_size) if isinstance(image_size, (tuple, list)) else ()
        if len(size) != 2 or not all(isinstance(s, (int, np.integer)) and s > 0 for s in size):
            raise ConfigError(f"image_size must be (height, width) positive ints, got {image_size!r}")
        self.image_size = (int(size[0]), int(size[1]))
        if max_instances is not None and (
            isinstance(max_instances, bool)
            or not isinstance(max_instances, (int, np.integer))
            or not 0 <= max_instances <= 255
        ):
            raise ConfigError(f"max_instances must be None or an int in 0..255, got {max_instances!r}")
        self.max_instances = None if max_instances is None else int(max_instances)
        self.attrs = {k: _attr_value(v) for k, v in attrs.items()}
        self.info: ShardInfo | None = None
        self._file = None
        self._closed = False
        self._frame_rows: dict[str, int] = {}
        self._sequences: set[str] = set()
        self._n_triplets = 0
        self._m = self.max_instances or 0
        self._gt_specs: dict[str, tuple] | None = None
        self._gt_hw = (0, 0)
        self._drops: dict[str, float] = {}
        self._datasets: dict[str, object] = {}
        self._pending: dict[str, list] = {
            fld.name: []
            for fld in schema.REQUIRED_FIELDS
            if fld.name not in schema.IMAGE_LIKE
        }

    # -- context manager -------------------------------------------------------------------

    def __enter__(self) -> "ShardWriter":
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort(failed=is_write_failure(exc))

    @property
    def n_frames(self) -> int:
        """Frames written so far."""
        return len(self._frame_rows)

    @property
    def n_triplets(self) -> int:
        """Triplets written so far."""
        return self._n_triplets

    def open(self) -> None:
        """Create the temporary file and the fixed datasets (called by ``with`` or ``add``)."""
        if self._file is not None:
            return
        if self._closed:
            raise ShardError(f"shard writer for {self.path} is already closed")
        import h5py

        self._file = h5py.File(self.tmp_path, "w", libver=LIBVER)
        try:
            f = self._file
            for key in sorted(self.attrs):
                f.attrs[key] = self.attrs[key]
            # the writer's own facts win over caller attrs of the same name
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["package_version"] = __version__
            f.attrs["compression"] = self.compression
            f.attrs["compression_opts"] = -1 if self.level is None else self.level
            f.attrs["image_size"] = np.asarray(self.image_size, np.int32)
            f.attrs["max_instances"] = -1 if self.max_instances is None else self.max_instances
            for fld in schema.REQUIRED_FIELDS:
                self._create(fld.name, fld.shape_for(self.image_size, self._m), fld.dtype)
        except BaseException:
            self.abort()
            raise

    def _filters(self, name: str, itemsize: int) -> dict:
        if name in ("frames/left", "frames/right"):
            return schema.filter_kwargs(self.compression, self.level, itemsize)
        small_gt = tuple(f.name for f in schema.GT_FIELDS)
        if name == "triplets/instances" or (name.startswith("gt/") and name not in small_gt):
            if self.compression == "none":
                return schema.filter_kwargs(*schema.AUX_COMPRESSION, itemsize)
            return schema.filter_kwargs(self.compression, self.level, itemsize)
        return {}

    def _create(self, name: str, row_shape: tuple, dtype, rows: int = 0, chunk_shape=None):
        """Create a resizable dataset; ``chunk_shape`` (a row's chunk) makes the row dims growable."""
        dt = schema.h5_dtype(dtype) if isinstance(dtype, str) else np.dtype(dtype)
        if chunk_shape is not None:
            maxshape = (None,) * (len(row_shape) + 1)
            chunks = (1,) + tuple(chunk_shape)
        elif name.endswith(("instance_class", "instance_score")):
            maxshape = (None, None)
            chunks = (SMALL_CHUNK, 8)
        else:
            maxshape = (None,) + row_shape
            chunks = (1 if name in schema.IMAGE_LIKE else SMALL_CHUNK,) + row_shape
        fill = {}
        if name.endswith("instance_score"):
            fill = {"fillvalue": np.float32(np.nan)}
        itemsize = 1 if dtype == STR_DTYPE else dt.itemsize
        return self._file.create_dataset(
            name,
            shape=(rows,) + row_shape,
            maxshape=maxshape,
            chunks=chunks,
            dtype=dt,
            track_times=False,
            **fill,
            **self._filters(name, itemsize),
        )

    # -- writing ---------------------------------------------------------------------------

    def add(self, triplet: Triplet) -> None:
        """Append one triplet and those of its frames that this shard does not hold yet.

        Args:
            triplet: a resized :class:`~kitti_prep.sample.Triplet`: frames with ``left``/``right``
                (H, W, 3) uint8 at ``image_size``, ``calib.K`` of the resized image and
                ``calib.baseline`` (m); ``T_src_tgt`` (2, 4, 4) or None (stored as identity);
                ``vo_*`` (2,); ``instances`` (3, H, W) integer ids <= M or None (zeros);
                ``instance_class``/``instance_score`` (M,); ``gt`` a dict of native-size arrays
                sharing one (h, w) (optionally ``K_native`` (3, 3); derived from the resized K
                otherwise) or None. Frames are deduplicated by key.

        Raises:
            ShapeError: an array of the wrong shape, size or dtype (message names the triplet).
                Every check runs before anything is written, so the caller may catch it, record
                the triplet as skipped and go on adding to the same shard.
            ShardError: the writer is closed.
        """
        if self._closed:
            raise ShardError(f"shard writer for {self.path} is already closed")
        if not isinstance(triplet, Triplet) or len(triplet.frames) != 3:
            raise ShapeError(f"ShardWriter.add needs a Triplet of 3 frames, got {type(triplet).__name__}")
        row = self._triplet_row(triplet)
        gt = self._check_gt(triplet)  # every check runs before the first write
        self.open()
        rows = [self._add_frame(fr) for fr in triplet.frames]
        i = self._n_triplets
        m = len(row["instance_class"])
        if m > self._m:
            for name in ("triplets/instance_class", "triplets/instance_score"):
                self._ds(name).resize(m, axis=1)
            self._m = m
        values = {
            "triplets/key": triplet.key,
            "triplets/frames": np.asarray(rows, np.int32),
            "triplets/T_src_tgt": row["T_src_tgt"],
            "triplets/vo_inliers": row["vo_inliers"],
            "triplets/vo_rmse": row["vo_rmse"],
            "triplets/vo_ok": row["vo_ok"],
            "triplets/instances": row["instances"],
            "triplets/instance_class": row["instance_class"],
            "triplets/instance_score": row["instance_score"],
        }
        self._append(values, i)
        if gt is not None:
            self._write_gt(gt, i)
        elif self._gt_specs is not None:
            for name in self._file["gt"]:
                self._ds(f"gt/{name}").resize(i + 1, axis=0)
        self._n_triplets = i + 1
        self._sequences.add(triplet.sequence)
        for rule, count in (triplet.info.get("instances") or {}).items():
            if isinstance(count, (int, float, np.integer, np.floating)) and not isinstance(count, bool):
                self._drops[str(rule)] = self._drops.get(str(rule), 0) + count

    def _append(self, values: dict, i: int) -> None:
        """Write row ``i`` of each dataset: large rows at once, small rows buffered per chunk."""
        for name, value in values.items():
            if name in self._pending:
                buf = self._pending[name]
                buf.append(value)
                if len(buf) == SMALL_CHUNK:
                    self._flush(name)
                continue
            ds = self._ds(name)
            ds.resize(i + 1, axis=0)
            ds[i] = value

    def _ds(self, name: str):
        ds = self._datasets.get(name)
        if ds is None:
            ds = self._datasets[name] = self._file[name]
        return ds

    def _flush(self, name: str | None = None) -> None:
        """Write the buffered rows of one (or every) small dataset: one whole chunk at a time."""
        for key in [name] if name else list(self._pending):
            buf = self._pending[key]
            if not buf:
                continue
            ds = self._ds(key)
            start = ds.shape[0]
            if key.endswith(("instance_class", "instance_score")):
                fill = np.float32(np.nan) if key.endswith("score") else 0
                block = np.full((len(buf), self._m), fill, ds.dtype)
                for j, row in enumerate(buf):
                    block[j, : len(row)] = row
            elif ds.dtype.kind == "O":
                block = np.asarray(buf, dtype=object)
            else:
                block = np.asarray(buf, dtype=ds.dtype)
            ds.resize(start + len(buf), axis=0)
            ds[start:] = block
            buf.clear()

    def _triplet_row(self, t: Triplet) -> dict:
        key = t.key
        h, w = self.image_size
        for fr in t.frames:
            self._check_frame(fr, key)
        T = np.eye(4, dtype=np.float32)[None].repeat(2, 0) if t.T_src_tgt is None else t.T_src_tgt
        out = {
            "T_src_tgt": self._shaped(T, (2, 4, 4), "T_src_tgt", key).astype(np.float32),
            "vo_inliers": self._shaped(t.vo_inliers, (2,), "vo_inliers", key).astype(np.int32),
            "vo_rmse": self._shaped(t.vo_rmse, (2,), "vo_rmse", key).astype(np.float32),
            "vo_ok": self._shaped(t.vo_ok, (2,), "vo_ok", key).astype(bool),
        }
        cls = np.asarray(t.instance_class)
        score = np.asarray(t.instance_score)
        if cls.ndim != 1 or score.shape != cls.shape:
            raise ShapeError(
                f"triplet {key}: instance_class {cls.shape} and instance_score {score.shape} "
                "must both have shape (M,)"
            )
        m = cls.shape[0]
        if self.max_instances is not None and m > self.max_instances:
            raise ShapeError(
                f"triplet {key} has {m} instances, more than this shard's max_instances "
                f"{self.max_instances}"
            )
        if m > 255:
            raise ShapeError(f"triplet {key} has {m} instances; uint8 label maps hold at most 255")
        out["instance_class"] = cls.astype(np.int16)
        out["instance_score"] = score.astype(np.float32)
        if t.instances is None:
            out["instances"] = np.zeros((3, h, w), np.uint8)
        else:
            inst = np.asarray(t.instances)
            if inst.shape != (3, h, w) or not np.issubdtype(inst.dtype, np.integer):
                raise ShapeError(
                    f"triplet {key}: instances must be (3, {h}, {w}) integer label maps, "
                    f"got {inst.shape} {inst.dtype}"
                )
            top = int(inst.max()) if inst.size else 0
            if top > m or int(inst.min()) < 0:
                raise ShapeError(
                    f"triplet {key}: instances use label id {top} but instance_class has "
                    f"{m} entries (ids must be 0..M)"
                )
            out["instances"] = inst.astype(np.uint8, copy=False)
        return out

    @staticmethod
    def _shaped(value, shape: tuple, name: str, key: str) -> np.ndarray:
        arr = np.asarray(value)
        if arr.shape != shape:
            raise ShapeError(f"triplet {key}: {name} must have shape {shape}, got {arr.shape}")
        return arr

    def _check_frame(self, fr: Frame, key: str) -> None:
        h, w = self.image_size
        for side in ("left", "right"):
            img = getattr(fr, side)
            if img is None:
                raise ShapeError(
                    f"triplet {key}: frame {fr.key} has no {side} image (decode it before writing)"
                )
            if img.shape != (h, w, 3) or img.dtype != np.uint8:
                raise ShapeError(
                    f"triplet {key}: frame {fr.key} {side} image is {img.shape} {img.dtype}, "
                    f"the shard stores ({h}, {w}, 3) uint8 (resize it first)"
                )
        if np.asarray(fr.calib.K).shape != (3, 3):
            raise ShapeError(f"triplet {key}: frame {fr.key} calib.K must be (3, 3)")

    def _add_frame(self, fr: Frame) -> int:
        row = self._frame_rows.get(fr.key)
        if row is not None:
            return row
        row = len(self._frame_rows)
        ts = -1 if fr.timestamp_ns is None else int(fr.timestamp_ns)
        self._append(
            {
                "frames/key": fr.key,
                "frames/left": fr.left,
                "frames/right": fr.right,
                "frames/K": np.asarray(fr.calib.K, np.float32),
                "frames/baseline": np.float32(fr.calib.baseline),
                "frames/timestamp_ns": np.int64(ts),
            },
            row,
        )
        self._frame_rows[fr.key] = row
        return row

    def _check_gt(self, t: Triplet) -> dict | None:
        """Validate ``t.gt`` against this shard's GT layout before anything is written."""
        return check_gt(t, self._gt_specs, self.image_size)

    def _write_gt(self, gt: dict, i: int) -> None:
        arrays, (gh, gw) = gt["arrays"], gt["hw"]
        if self._gt_specs is None:
            self._gt_specs = gt["specs"]
            for fld in schema.GT_FIELDS:
                self._create(fld.name, fld.sample_shape, fld.dtype, rows=i)
            ch, cw = -(-gh // 8) * 8, -(-gw // 8) * 8
            for name, (rest, dtype) in self._gt_specs.items():
                self._create(f"gt/{name}", (gh, gw) + rest, dtype, rows=i, chunk_shape=(ch, cw) + rest)
            self._gt_hw = (gh, gw)
        H, W = max(self._gt_hw[0], gh), max(self._gt_hw[1], gw)
        for name in self._gt_specs:
            ds = self._ds(f"gt/{name}")
            if (H, W) != self._gt_hw:
                ds.resize(H, axis=1)
                ds.resize(W, axis=2)
            ds.resize(i + 1, axis=0)
            ds[i, :gh, :gw] = arrays[name]
        self._gt_hw = (H, W)
        self._append(
            {"gt/size": np.asarray([gh, gw], np.int32), "gt/K_native": gt["K_native"].astype(np.float32)},
            i,
        )

    # -- finishing -------------------------------------------------------------------------

    def close(self) -> ShardInfo:
        """Finish the shard: flush, fsync, rename ``<name>.<pid>-<hex>.tmp`` to ``<name>``.

        Returns:
            The :class:`ShardInfo` of the final file (also kept as ``self.info``).
        """
        if self._closed:
            if self.info is None:
                raise ShardError(f"shard writer for {self.path} was aborted; nothing to close")
            return self.info
        self.open()
        try:
            self._flush()
            self._file.attrs["instance_drops"] = json.dumps(self._drops, sort_keys=True)
            write_digests(self._file)
            self._file.close()
            self._file = None
            with open(self.tmp_path, "rb+") as fh:
                os.fsync(fh.fileno())
            digest = sha256_file(self.tmp_path)
            size = self.tmp_path.stat().st_size
            os.replace(self.tmp_path, self.path)
            fsync_dir(self.path.parent)
        except BaseException as exc:
            self.abort(failed=is_write_failure(exc))
            raise
        self._closed = True
        self.info = ShardInfo(
            file=self.path.name,
            n_frames=self.n_frames,
            n_triplets=self._n_triplets,
            sequences=tuple(sorted(self._sequences)),
            sha256=digest,
            size_bytes=size,
            instance_drops=dict(sorted(self._drops.items())),
        )
        return self.info

    def abort(self, failed: bool = False) -> None:
        """Drop the shard: close and delete the temporary file; the target is untouched.

        Args:
            failed: an HDF5 write failed (full disk, I/O error): the file is not closed, since
                HDF5 would crash, but kept referenced for the process's lifetime (see
                :func:`kitti_prep.shards.files.poisoned`).
        """
        self._closed = True
        if failed and self._file is not None:
            LEAKED_FILES.append(self._file)
            self._file = None
        if self._file is not None:
            try:
                self._file.close()
            except Exception:  # noqa: BLE001 - the file is being thrown away
                pass
            self._file = None
        self.tmp_path.unlink(missing_ok=True)
