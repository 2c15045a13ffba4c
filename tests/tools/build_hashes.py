"""Byte-identity of the build outputs: build small outputs, hash every output file.

Re-record the hashes (after a change that is meant to change the outputs, e.g. instance
alignment) with the one command, from the repository root::

    nice -n 19 .venv/bin/python tests/tools/build_hashes.py --record

It writes ``tests/data/build_hashes.json``; ``tests/test_build_hashes.py`` rebuilds and compares.
Without ``--record`` the script rebuilds and prints the differences (exit 1 when any).

The same sources can give other bytes on another machine: the synthetic images, VO and the
shards hold floats whose last bits depend on the CPU's vector instructions and the installed
OpenCV / NumPy builds. So the file holds one or more *variants* (each with the environment it
was recorded on), and a build passes when each group equals that group in one variant.
``--record`` replaces every variant by this machine's (after an intended change, record again
on each kind of machine CI runs on with ``--add-variant``); ``--add-variant`` keeps the recorded
ones and adds this machine's, which is how a new kind of machine, with the same sources, is
admitted.

What is built (all from the synthetic generator, seed 0):

- ``demo``: what ``kitti-prep demo`` builds with its defaults (4 scene flow 2015 scenes of 5
  frames with their noisy masks, split ``flow2015``, VO ego-motion) and its preview PNG;
- ``raw``: two raw drives of 6 frames at 128x416, split ``raw`` with the drives' ``masks.json``
  and ``--hash-inputs``;
- ``odometry``: ``kitti-prep odometry --split raw`` over the first raw drive (a VO pose file).

What is hashed: every shard (``shard-*.h5``), every partial manifest (``shard-*.json``),
``manifest.json``, the preview PNG and the pose file. HDF5 shards are byte-identical from one
build to the next as they are (the writer disables HDF5's dataset times and takes its
``created`` attribute from the folder's stamp, here fixed by ``SOURCE_DATE_EPOCH=0``). The JSON
files are not: they name the build's (temporary) split root, and the demo's task identities
hold the input files' modification times. So the inputs' times are set to a fixed value before
each build, JSON files are hashed after replacing the root's and the output's paths by
``<ROOT>`` and ``<OUT>``, and the per-task identity digests of ``manifest.json`` (digests of
identities that hold the absolute root) are replaced by ``<digest>``. ``timings.json`` (wall
times) and the lock and stamp files are not outputs and are not hashed.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

HASHES = Path(__file__).resolve().parents[1] / "data" / "build_hashes.json"
"""Where the recorded hashes live."""

FIXED_MTIME_NS = 1_500_000_000 * 10**9
"""Modification time given to every input file before a build (2017-07-14)."""

RAW_SEQUENCES, RAW_FRAMES, RAW_SIZE = 2, 6, (128, 416)
"""The raw build: drives, frames per drive, image size (small, so that it is quick)."""


@contextlib.contextmanager
def _fixed_epoch() -> Iterator[None]:
    old = os.environ.get("SOURCE_DATE_EPOCH")
    os.environ["SOURCE_DATE_EPOCH"] = "0"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("SOURCE_DATE_EPOCH", None)
        else:
            os.environ["SOURCE_DATE_EPOCH"] = old


def _fix_mtimes(root: Path) -> None:
    for path in sorted(root.rglob("*")):
        if path.is_file():
            os.utime(path, ns=(FIXED_MTIME_NS, FIXED_MTIME_NS))


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _canonical_json(path: Path, paths: dict[str, str]) -> bytes:
    """The JSON file's bytes with location-dependent values replaced (see the module doc)."""
    text = path.read_text()
    for real, placeholder in sorted(paths.items(), key=lambda kv: -len(kv[0])):
        text = text.replace(real, placeholder)
    data = json.loads(text)
    tasks = data.get("identity", {}).get("tasks") if isinstance(data, dict) else None
    if isinstance(tasks, dict):
        data["identity"]["tasks"] = {k: "<digest>" for k in tasks}
    if isinstance(data, dict) and isinstance(data.get("timings"), dict):
        data["timings"] = {k: "<seconds>" for k in data["timings"]}
    return json.dumps(data, indent=1, sort_keys=True).encode()


def _hash_folder(out: Path, root: Path) -> dict[str, str]:
    paths = {str(root.resolve()): "<ROOT>", str(root): "<ROOT>",
             str(out.resolve()): "<OUT>", str(out): "<OUT>"}
    hashes = {}
    for path in sorted(out.glob("shard-*.h5")):
        hashes[path.name] = _sha256(path.read_bytes())
    for path in sorted(out.glob("shard-*.json")) + [out / "manifest.json"]:
        hashes[path.name] = _sha256(_canonical_json(path, paths))
    return hashes


def _build_function():
    """``kitti_prep.build``: the function, or on trees from before issue 14 (where
    ``kitti_prep.build`` was the module) that module's ``build``, so that the hashes can be
    re-recorded on either."""
    import kitti_prep

    fn = getattr(kitti_prep, "build", None)
    if fn is None or not callable(fn):
        from kitti_prep.build import build as fn
    return fn


def _build_demo(work: Path) -> dict[str, str]:
    """The steps of ``kitti_prep.commands.demo.run`` with its default arguments."""
    from kitti_prep.io.images import write_png
    from kitti_prep.shards import ShardDataset
    from kitti_prep.shards.preview import render_preview
    from kitti_prep.synth import generate

    root, shards, preview = work / "scene_flow", work / "shards", work / "preview.png"
    generate("flow2015", root, seed=0, sequences=4, frames=5, testing=0, overwrite=True)
    _fix_mtimes(root)
    _build_function()("flow2015", root, shards, masks=root / "masks.json", workers=1)
    with ShardDataset(shards) as ds:
        write_png(preview, render_preview(ds[0]))
    hashes = _hash_folder(shards, root)
    hashes["preview.png"] = _sha256(preview.read_bytes())
    return hashes


def _build_raw(work: Path) -> tuple[dict[str, str], dict[str, str]]:
    """A two-drive raw build with its masks, and the VO pose file of its first drive."""
    from kitti_prep.cli import main
    from kitti_prep.synth import generate

    root, shards, poses = work / "raw", work / "raw_shards", work / "poses.txt"
    report = generate("raw", root, seed=0, sequences=RAW_SEQUENCES, frames=RAW_FRAMES,
                      size=RAW_SIZE)
    _fix_mtimes(root)
    _build_function()("raw", root, shards, masks=root / "masks.json", hash_inputs=True)
    with contextlib.redirect_stdout(sys.stderr):
        rc = main(["odometry", "--split", "raw", "--root", str(root),
                   "--sequence", report.sequences[0], "--out", str(poses), "-q"])
    if rc != 0:
        raise RuntimeError(f"kitti-prep odometry exited {rc}")
    return _hash_folder(shards, root), {"poses.txt": _sha256(poses.read_bytes())}


def build_hashes(work: Path, groups: tuple[str, ...] = ("demo", "raw")) -> dict[str, dict[str, str]]:
    """Build ``groups`` (``"demo"``, ``"raw"``: the raw build and its pose file) under ``work``.

    Returns:
        ``{group: {file name: sha256}}`` with the groups ``demo``, ``raw`` and ``odometry``.
    """
    hashes = {}
    with _fixed_epoch():
        if "demo" in groups:
            hashes["demo"] = _build_demo(work / "demo")
        if "raw" in groups:
            hashes["raw"], hashes["odometry"] = _build_raw(work / "raw")
    return hashes


def environment() -> dict[str, str]:
    """What a variant was recorded on: CPU, Python and the packages whose floats reach the
    outputs."""
    import platform

    import cv2
    import numpy
    import scipy

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "python": platform.python_version(), "numpy": numpy.__version__,
            "opencv": cv2.__version__, "scipy": scipy.__version__}


def load_variants(path: Path = HASHES) -> list[dict]:
    """The recorded variants, each ``{"environment": {...}, "hashes": {group: {file: sha}}}``
    (a file of the earlier single-variant form ``{group: {file: sha}}`` is one variant)."""
    data = json.loads(path.read_text())
    if "variants" not in data:
        return [{"environment": {}, "hashes": data}]
    return data["variants"]


def closest_differences(variants: list[dict], actual: dict) -> list[str]:
    """Differences of each group of ``actual`` from the variant whose same group is nearest;
    empty when every group equals that group of some variant."""
    lines = []
    for group, got in sorted(actual.items()):
        options = [differences({group: v["hashes"].get(group, {})}, {group: got})
                   for v in variants]
        lines += min(options, key=len)
    return lines


def differences(expected: dict, actual: dict) -> list[str]:
    """One line per file whose hash differs, is missing or is new."""
    lines = []
    for group in sorted(set(expected) | set(actual)):
        want, got = expected.get(group, {}), actual.get(group, {})
        for name in sorted(set(want) | set(got)):
            if want.get(name) != got.get(name):
                lines.append(f"{group}/{name}: recorded {want.get(name)}, built {got.get(name)}")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--record", action="store_true",
                      help=f"replace every variant in {HASHES} by this machine's hashes")
    mode.add_argument("--add-variant", action="store_true",
                      help="keep the recorded variants and add this machine's")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="kitti-prep-hashes-") as tmp:
        actual = build_hashes(Path(tmp))
    if args.record or args.add_variant:
        variants = load_variants() if args.add_variant and HASHES.is_file() else []
        if any(v["hashes"] == actual for v in variants):
            print(f"this machine's hashes are already one of the {len(variants)} variants")
            return 0
        variants.append({"environment": environment(), "hashes": actual})
        HASHES.parent.mkdir(parents=True, exist_ok=True)
        HASHES.write_text(json.dumps({"variants": variants}, indent=1, sort_keys=True) + "\n")
        print(f"recorded {sum(map(len, actual.values()))} hashes in {HASHES} "
              f"({len(variants)} variant(s))")
        return 0
    lines = closest_differences(load_variants(), actual)
    print("\n".join(lines) or "all outputs byte-identical to the recorded hashes")
    return 1 if lines else 0


if __name__ == "__main__":
    raise SystemExit(main())
