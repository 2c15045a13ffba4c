"""HDF5 shards, schema version 1: writer, reader, manifest and verification (numpy only).

- :class:`ShardWriter` writes one shard from :class:`~kitti_prep.sample.Triplet` records,
  atomically and deterministically; its :class:`ShardInfo` becomes a :class:`ShardEntry`.
- :class:`Manifest` is ``manifest.json``; :func:`merge` combines per-task partial manifests.
- :class:`ShardDataset` reads a folder as a sequence of sample dicts.
- :func:`verify` checks a folder against its manifest and the schema.

The schema itself is documented in :mod:`kitti_prep.shards.schema`.
"""

from kitti_prep.shards.files import sha256_file
from kitti_prep.shards.manifest import (
    Manifest,
    ShardEntry,
    egomotion_quality,
    merge,
)
from kitti_prep.shards.reader import ShardDataset, folder_egomotion_quality, open_shard, read_sample
from kitti_prep.shards.schema import COMPRESSIONS, DEFAULT_COMPRESSION, IMAGE_SIZE
from kitti_prep.shards.verify import Problem, VerifyReport, verify
from kitti_prep.shards.writer import ShardInfo, ShardWriter

__all__ = [
    "COMPRESSIONS",
    "DEFAULT_COMPRESSION",
    "IMAGE_SIZE",
    "Manifest",
    "Problem",
    "ShardDataset",
    "ShardEntry",
    "ShardInfo",
    "ShardWriter",
    "VerifyReport",
    "egomotion_quality",
    "folder_egomotion_quality",
    "merge",
    "open_shard",
    "read_sample",
    "sha256_file",
    "verify",
]
