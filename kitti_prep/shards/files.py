"""File helpers of the shard writer and verifier: checksums, durable renames, and the record of
HDF5 files whose write failed."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def sha256_file(path: str | os.PathLike, block: int = 1 << 20) -> str:
    """Return the hex sha256 of a file, read in blocks of ``block`` bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(block):
            h.update(chunk)
    return h.hexdigest()


def fsync_dir(folder: Path) -> None:
    """fsync a folder so that a rename inside it survives a crash (best effort)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


LEAKED_FILES: list = []
"""HDF5 files of this process whose write failed. HDF5 cannot close such a file (h5py#914: it
segfaults), so they are kept referenced and never closed; see :func:`poisoned`."""


def poisoned() -> bool:
    """True once an HDF5 write of this process failed (e.g. a full disk): the process must then
    end with ``os._exit`` instead of a normal interpreter shutdown (the CLI does)."""
    return bool(LEAKED_FILES)


def is_write_failure(exc: BaseException | None) -> bool:
    """An HDF5 write that failed at the file level (full disk, I/O error), after which HDF5
    cannot close the file; other errors (bad input, bugs) leave it closable."""
    import errno

    from kitti_prep.errors import KittiPrepError

    if not isinstance(exc, (OSError, RuntimeError)) or isinstance(exc, KittiPrepError):
        return False
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EIO, errno.EDQUOT):
        return True
    text = str(exc)
    return "write failed" in text or "No space left" in text or "errno = 28" in text
