"""What a shard folder holds, as a plain dict (the data behind ``kitti-prep inspect``).

Reads the manifest and, per shard, only metadata and the small per-triplet datasets (keys,
instance classes, VO quality): memory stays small whatever the folder size.
"""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import numpy as np

from kitti_prep.errors import ShardError
from kitti_prep.shards.damage import dataset_names, reading
from kitti_prep.shards.manifest import Manifest, egomotion_quality, format_counts
from kitti_prep.shards.reader import open_shard

TOP_REASONS = 5
DEPTH_SAMPLE_ROWS = 16
"""Rows of ``gt/depth_gt`` per shard that ``inspect`` decodes for the density (evenly spaced)."""


def _depth_gt_density(f, acc: dict) -> None:
    """Add one shard's ``gt/depth_gt`` counts to ``acc``: triplets with a map, and the
    nonzero fraction of up to :data:`DEPTH_SAMPLE_ROWS` of them."""
    if "gt/depth_gt" not in f:
        return
    sizes = f["gt/size"][:]
    with_map = np.flatnonzero((sizes > 0).all(axis=1))
    acc["with_map"] += int(with_map.size)
    step = max(1, -(-with_map.size // DEPTH_SAMPLE_ROWS))
    for i in with_map[::step]:
        h, w = (int(v) for v in sizes[i])
        acc["density"].append(float((f["gt/depth_gt"][i, :h, :w] > 0).mean()))


def _reason_counts(records: list[dict]) -> list[list]:
    counts = Counter(str(r.get("reason", "?")) for r in records)
    return [[reason, n] for reason, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))[:TOP_REASONS]]


def _raw_bytes(ds) -> int:
    if ds.dtype.kind == "O":  # variable-length strings: count what is stored
        return int(ds.id.get_storage_size())
    return int(ds.size) * ds.dtype.itemsize


_FILTER_NAMES = {1: "gzip", 2: "shuffle", 3: "fletcher32", 4: "szip", 6: "scaleoffset", 32000: "lzf"}
"""HDF5 filter ids by the names h5py gives them; other (plugin) filters go by their id."""


def _filter_names(ds) -> list[str]:
    """Names of a dataset's HDF5 filters, in pipeline order (from its creation property list)."""
    plist = ds.id.get_create_plist()
    return [_FILTER_NAMES.get(code, str(code))
            for code in (plist.get_filter(i)[0] for i in range(plist.get_nfilters()))]


def _codec(ds) -> str:
    if ds.compression is None:
        plugin = [k for k in _filter_names(ds) if k not in ("shuffle", "fletcher32")]
        return plugin[0] if plugin else "none"
    return ds.compression if ds.compression_opts is None else f"{ds.compression}-{ds.compression_opts}"


def summarize(folder: str | os.PathLike) -> dict:
    """Summarise a shard folder.

    Args:
        folder: a shard folder with ``manifest.json``.

    Returns:
        A JSON-serialisable dict: ``split``, ``shards``, ``samples`` (triplets), ``frames``,
        ``sequences``, ``subsets`` (triplets and sequences per train/val/unassigned),
        ``fields`` (name, total shape, dtype, codec), ``disk_bytes``, ``raw_bytes``,
        ``compression_ratio`` (raw / disk), ``egomotion`` (source, exact quality over the
        shards), ``instances`` (per-sample statistics and the manifest's drop counts),
        ``depth_gt`` (None, or triplets with a ``gt/depth_gt`` map and their mean fraction of
        nonzero pixels over up to :data:`DEPTH_SAMPLE_ROWS` maps a shard) and ``skipped``
        (counts and the most common reasons).

    Raises:
        ShardError: no manifest, or a shard that cannot be opened.
    """
    folder = Path(folder)
    manifest = Manifest.read(folder / "manifest.json")
    fields: dict[str, dict] = {}
    subsets = {k: {"samples": 0, "sequences": set()} for k in ("train", "val", "unassigned")}
    per_sample_instances: list[np.ndarray] = []
    vo = {"inliers": [], "rmse": [], "ok": []}
    depth_gt = {"with_map": 0, "density": []}
    raw = disk = 0
    sequences: set[str] = set()
    codecs: set[str] = set()
    for entry in manifest.shards:
        path = folder / entry.file
        if not path.is_file():
            raise ShardError(f"shard {path} is listed in {folder / 'manifest.json'} but missing; "
                             "rerun the build (it rebuilds only what is missing) or run "
                             "`kitti-prep verify` for every problem")
        disk += path.stat().st_size
        with open_shard(path) as f, reading(path, "its datasets"):
            raw += _add_fields(f, fields)
            codec, level = str(f.attrs.get("compression", "?")), int(f.attrs.get("compression_opts", -1))
            codecs.add(codec if level < 0 else f"{codec}-{level}")
            for key in f["triplets/key"].asstr()[:]:
                seq = key.split("/", 1)[0]
                sequences.add(seq)
                sub = subsets[manifest.subset_of(seq) or "unassigned"]
                sub["samples"] += 1
                sub["sequences"].add(seq)
            per_sample_instances.append((f["triplets/instance_class"][:] > 0).sum(axis=1))
            _depth_gt_density(f, depth_gt)
            vo["inliers"].append(f["triplets/vo_inliers"][:])
            vo["rmse"].append(f["triplets/vo_rmse"][:])
            vo["ok"].append(f["triplets/vo_ok"][:])
    counts = np.concatenate(per_sample_instances) if per_sample_instances else np.zeros(0, int)
    quality = (egomotion_quality(*(np.concatenate(vo[k]) for k in ("inliers", "rmse", "ok")))
               if vo["ok"] else egomotion_quality([], [], []))
    return {
        "folder": str(folder),
        "split": manifest.split,
        "schema_version": manifest.schema_version,
        "shards": len(manifest.shards),
        "samples": manifest.n_triplets,
        "frames": manifest.n_frames,
        "sequences": len(sequences),
        "subsets": {k: {"samples": v["samples"], "sequences": len(v["sequences"])}
                    for k, v in subsets.items()},
        "fields": [fields[k] for k in sorted(fields)],
        "compression": sorted(codecs),
        "disk_bytes": disk,
        "raw_bytes": raw,
        "compression_ratio": raw / disk if disk else None,
        "egomotion": {"source": manifest.egomotion_source, **quality,
                      **_vs_gt(manifest.info.get("egomotion_vs_gt"))},
        "instances": _instances_summary(counts, manifest),
        "depth_gt": ({"samples": depth_gt["with_map"], "sampled": len(depth_gt["density"]),
                      "density_mean": float(np.mean(depth_gt["density"]))}
                     if depth_gt["density"] else None),
        "counts": manifest.info.get("counts") if isinstance(manifest.info, dict) else None,
        "pairs": (manifest.info.get("flow2015_tracking") if isinstance(manifest.info, dict)
                  else None),
        "skipped": {
            "frames": len(manifest.skipped_frames),
            "triplets": len(manifest.skipped_triplets),
            "frame_reasons": _reason_counts(manifest.skipped_frames),
            "triplet_reasons": _reason_counts(manifest.skipped_triplets),
        },
    }


def _add_fields(f, fields: dict[str, dict]) -> int:
    """Add one open shard's datasets to ``fields`` (name, total shape, dtype, codec); return
    their uncompressed size in bytes."""
    raw = 0
    for name in dataset_names(f):
        ds = f[name]
        raw += _raw_bytes(ds)
        rec = fields.setdefault(name, {"name": name, "shape": [0, *ds.shape[1:]],
                                       "dtype": str(ds.dtype) if ds.dtype.kind != "O" else "str",
                                       "codec": _codec(ds)})
        rec["shape"][0] += ds.shape[0]
        rec["shape"][1:] = [max(a, b) for a, b in zip(rec["shape"][1:], ds.shape[1:])]
    return raw


def _instances_summary(counts: np.ndarray, manifest: Manifest) -> dict:
    """Instances per sample (``counts``) and the manifest's drop counts per rule."""
    inst_info = manifest.info.get("instances", {}) if isinstance(manifest.info, dict) else {}
    dropped = inst_info.get("dropped", inst_info) if isinstance(inst_info, dict) else {}
    return {
        "per_sample_mean": float(counts.mean()) if counts.size else None,
        "per_sample_max": int(counts.max()) if counts.size else None,
        "samples_with_instances": int((counts > 0).sum()),
        "dropped": {k: v for k, v in sorted(dropped.items()) if isinstance(v, (int, float))},
    }


def _vs_gt(sums: dict | None) -> dict:
    """Means of the build's ego-motion error against ground-truth poses (manifest info sums)."""
    if not sums or not sums.get("pairs"):
        return {}
    n = sums["pairs"]
    dist = sums.get("gt_dist_sum_m") or 0.0
    return {"vs_gt_pairs": n, "vs_gt_t_err_mean_m": sums["t_err_sum_m"] / n,
            "vs_gt_t_err_pct": 100.0 * sums["t_err_sum_m"] / dist if dist else None,
            "vs_gt_r_err_mean_deg": sums["r_err_sum_deg"] / n}


def _fmt(value, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def format_summary(s: dict) -> str:
    """Render :func:`summarize`'s dict as an aligned text table."""
    mb = 1024 * 1024
    rows = [
        ("folder", s["folder"]),
        ("split", s["split"]),
        ("schema version", s["schema_version"]),
        ("shards", s["shards"]),
        ("samples (triplets)", s["samples"]),
        ("frames stored", s["frames"]),
        ("sequences", s["sequences"]),
    ]
    for name, sub in s["subsets"].items():
        if name != "unassigned" or sub["samples"]:
            rows.append((f"  {name}", f"{sub['samples']} samples, {sub['sequences']} sequences"))
    ratio = s["compression_ratio"]
    rows += [
        ("disk size", f"{s['disk_bytes'] / mb:.1f} MiB"),
        ("raw size", f"{s['raw_bytes'] / mb:.1f} MiB"),
        ("compression", f"{', '.join(s['compression'])} (ratio raw/disk {_fmt(ratio, 2)})"),
    ]
    e = s["egomotion"]
    rows += [
        ("ego-motion source", e["source"]),
        ("  vo_ok rate", _fmt(e["vo_ok_rate"])),
        ("  inliers median", _fmt(e["inliers_median"], 1)),
        ("  rmse median (px)", _fmt(e["rmse_median"])),
    ]
    if e.get("vs_gt_pairs"):
        rows += [
            ("  vs ground truth", f"{e['vs_gt_pairs']} pairs: translation error mean "
                                  f"{_fmt(e['vs_gt_t_err_mean_m'], 4)} m "
                                  f"({_fmt(e['vs_gt_t_err_pct'], 2)} % of the motion), rotation "
                                  f"{_fmt(e['vs_gt_r_err_mean_deg'], 4)} deg"),
        ]
    i = s["instances"]
    rows += [
        ("instances per sample", f"mean {_fmt(i['per_sample_mean'], 2)}, max {_fmt(i['per_sample_max'])}"),
        ("  samples with any", i["samples_with_instances"]),
    ]
    for rule, n in i["dropped"].items():
        rows.append((f"  dropped: {rule}", _fmt(n)))
    d = s.get("depth_gt")
    if d:
        rows.append(("depth_gt", f"{d['samples']} of {s['samples']} samples with a map; density "
                                 f"{100 * d['density_mean']:.2f} % of the pixels (mean over "
                                 f"{d['sampled']} sampled maps)"))
    k = s["skipped"]
    rows.append(("skipped frames", k["frames"]))
    rows += [(f"  {n} x", reason[:90]) for reason, n in k["frame_reasons"]]
    rows.append(("skipped triplets", k["triplets"]))
    rows += [(f"  {n} x", reason[:90]) for reason, n in k["triplet_reasons"]]
    width = max(len(r[0]) for r in rows)
    lines = [f"{label:<{width}}  {value}" for label, value in rows]
    if s.get("counts"):
        lines += ["", format_counts(s["counts"])]
    if s.get("pairs"):
        from kitti_prep.io.flow2015_tracking import format_report

        lines += ["", format_report(s["pairs"])]
    lines.append("")
    lines.append("fields")
    fw = max((len(f["name"]) for f in s["fields"]), default=0)
    for f in s["fields"]:
        shape = str(tuple(f["shape"]))
        lines.append(f"  {f['name']:<{fw}}  {shape:<22} {f['dtype']:<8} {f['codec']}")
    return "\n".join(lines)
