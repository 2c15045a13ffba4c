"""The output folder of a build: its lock, creation stamp and rerun checks, one clear error for a
full, read-only or forbidden folder, and a free-space check before a shard is started.

HDF5 cannot recover from a write that fails half way (h5py#914: closing that file crashes the
process), so a full disk is caught before a shard is started wherever possible: the check asks
for the task's estimated size (bytes per frame of the shards already in the folder, else the
uncompressed size) plus what the running tasks still have to write.
"""

from __future__ import annotations

import errno as errno_codes
import json
import os
import re
import shutil
import time
from pathlib import Path
from typing import Any

from kitti_prep.errors import ConfigError, KittiPrepError, OutputLockedError, ShardError

SPACE_MARGIN = 1.25
"""Estimated shard sizes are multiplied by this before the free-space check."""

_HDF5_ERRNO = re.compile(r"errno\s*=\s*(\d+)")
_NO_SPACE = (errno_codes.ENOSPC, errno_codes.EDQUOT, errno_codes.EFBIG)
_READ_ONLY = (errno_codes.EROFS,)
_FORBIDDEN = (errno_codes.EACCES, errno_codes.EPERM)


def _errno_of(exc: BaseException) -> int | None:
    """The OS error number behind ``exc``: ``OSError.errno`` or the one HDF5 puts in its text."""
    if isinstance(exc, OSError) and exc.errno:
        return exc.errno
    match = _HDF5_ERRNO.search(str(exc))
    return int(match.group(1)) if match else None


def output_error(out: str | os.PathLike, exc: BaseException) -> ShardError | None:
    """A one-line :class:`ShardError` for a failed write into ``out``, or None if it is not one.

    Args:
        out: the build's output folder.
        exc: what the write raised (``OSError`` or the ``RuntimeError`` h5py raises for HDF5's
            failed writes, which carries ``errno = N`` in its text).

    Returns:
        ShardError naming ``out`` for a full disk or quota ("no space left"), a read-only file
        system or missing permission; None for any other exception.
    """
    if isinstance(exc, KittiPrepError):
        return None
    code = _errno_of(exc)
    if code in _NO_SPACE:
        return ShardError(
            f"no space left on device in output folder {out}; free some space (or choose another "
            "--out) and run the same command again: finished shards are kept and reused")
    if code in _READ_ONLY:
        return ShardError(f"output folder {out} is on a read-only file system; choose a writable "
                          "--out (or remount it read-write)")
    if code in _FORBIDDEN:
        return ShardError(f"no permission to write in output folder {out}; choose another --out "
                          "or fix its permissions")
    return None


def _resized_size(config: dict[str, Any]) -> tuple[int, int]:
    for stage in config.get("stages", []):
        if stage.get("name") == "resize":
            size = stage.get("size", (192, 640))
            return int(size[0]), int(size[1])
    return 192, 640


def measured_bytes_per_frame(out: str | os.PathLike) -> float | None:
    """Largest bytes per frame among the finished shards in ``out`` (their partial manifests)."""
    best = None
    for partial in Path(out).glob("shard-*.json"):
        shard = partial.with_suffix(".h5")
        try:
            entry = json.loads(partial.read_text())["shards"][0]
            frames, size = int(entry["frames"]), shard.stat().st_size
        except (OSError, ValueError, KeyError, IndexError, TypeError):
            continue
        if frames > 0:
            best = max(best or 0.0, size / frames)
    return best


def estimate_task_bytes(task: Any, bytes_per_frame: float | None = None) -> int:
    """Upper estimate of the shard a task writes, bytes.

    Args:
        task: a :class:`kitti_prep.build.tasks.BuildTask`.
        bytes_per_frame: measured from earlier shards of the same build; None uses the
            uncompressed size of a stored stereo pair (2 x H x W x 3 at the resize size) plus
            native ground truth (about 20 bytes a pixel) for frames that have it.

    Returns:
        Estimated size in bytes, times :data:`SPACE_MARGIN`.
    """
    if bytes_per_frame is not None:
        return int(task.n_frames * bytes_per_frame * SPACE_MARGIN) + 65536
    h, w = _resized_size(task.config)
    total = task.n_frames * 2 * h * w * 3
    for spec, start, end in task.parts:
        gh, gw = spec.calib.size
        total += sum(20 * gh * gw for fs in spec.frames[start:end] if fs.gt_paths)
    return int(total * SPACE_MARGIN) + 65536


def check_free_space(out: str | os.PathLike, need: int, reserved: int = 0) -> None:
    """Raise ShardError when ``out`` has less than ``need + reserved`` bytes free.

    Args:
        out: the output folder (skipped when it is not visible here, e.g. on a remote worker).
        need: bytes the next task will write; reserved: bytes that running tasks still write.
    """
    try:
        free = shutil.disk_usage(out).free
    except OSError:
        return
    if free < need + reserved:
        raise ShardError(
            f"no space left on device in output folder {out}: the next shard needs about "
            f"{(need + reserved) / 1e6:.1f} MB, {free / 1e6:.1f} MB are free; free some space (or "
            "choose another --out) and run the same command again: finished shards are kept and "
            "reused")


def temporaries(out: Path, task: Any) -> list[Path]:
    """Temporary files of a task: its shard's and its partial manifest's (``<name>*.tmp``)."""
    stem = task.shard_name[: -len(".h5")]
    return sorted(out.glob(f"{stem}.h5*.tmp")) + sorted(out.glob(f"{stem}.json*.tmp"))


def remove_temporaries(task: Any) -> None:
    """Delete what unfinished attempts of ``task`` left in its output folder (each writer has
    its own temporary name)."""
    for tmp in temporaries(Path(task.out), task):
        tmp.unlink(missing_ok=True)


def check_task_space(task: Any, running: list) -> None:
    """Free-space check for ``task`` with room kept for the ``running`` tasks' unwritten bytes.

    Skipped where the output folder is not visible here (remote workers) and for a task whose
    finished shard is there to reuse.

    Raises:
        ShardError: not enough free space (see :func:`check_free_space`).
    """
    out = Path(task.out)
    if not out.is_dir() or (out / task.shard_name).is_file():
        return
    per_frame = measured_bytes_per_frame(out)
    reserved = 0
    for other in running:
        written = sum(file_size(tmp) for tmp in temporaries(out, other))
        reserved += max(0, estimate_task_bytes(other, per_frame) - written)
    check_free_space(out, estimate_task_bytes(task, per_frame), reserved)


def file_size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


# ------------------------------------------------- the folder of one build: lock, stamp, reruns
class OutputLock:
    """``out/.lock`` held for the build; a second build into the same folder refuses.

    The lock is an advisory ``flock`` on the open lock file, not the file's existence: the
    kernel drops it the moment the holder dies (a killed build that is still a zombie, or one
    that never removed its file, holds nothing), so a rerun takes over at once. The file holds
    the holder's pid, for the message only. Pool workers are spawned, so they do not inherit it.
    """

    def __init__(self, out: Path) -> None:
        self.path = out / ".lock"
        self._fd: int | None = None

    def __enter__(self) -> "OutputLock":
        import fcntl

        for _ in range(5):
            try:
                fd = os.open(self.path, os.O_RDWR)
            except FileNotFoundError:
                if self._create():
                    return self
                continue  # another build created it first: try to lock that one
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise OutputLockedError(
                    f"output folder {self.path.parent} is in use by another build "
                    f"(lock file {self.path}, pid {self._pid()}); wait for it or remove the lock "
                    f"if that build is gone") from None
            except BaseException:
                os.close(fd)
                raise
            if not self._is_current(fd):  # its holder removed it between our open and flock
                os.close(fd)
                continue
            os.ftruncate(fd, 0)  # a dead build's file: ours now
            os.write(fd, str(os.getpid()).encode())
            self._fd = fd
            return self
        raise OutputLockedError(f"could not take the lock {self.path}")

    def _create(self) -> bool:
        """Put a new lock file in place, already locked and holding our pid (a hard link of a
        temporary, so no one sees it empty or unlocked); False if one appeared meanwhile."""
        import fcntl

        tmp = self.path.with_name(f".lock.{os.getpid()}.tmp")
        fd = os.open(tmp, os.O_CREAT | os.O_TRUNC | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            os.write(fd, str(os.getpid()).encode())
            try:
                os.link(tmp, self.path)
            except OSError as exc:  # a file system without hard links: create it in place
                if exc.errno not in (errno_codes.EPERM, errno_codes.ENOTSUP, errno_codes.EMLINK):
                    raise
                direct = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o644)
                os.close(fd)
                fd = direct
                fcntl.flock(fd, fcntl.LOCK_EX)
                os.write(fd, str(os.getpid()).encode())
        except FileExistsError:
            os.close(fd)
            return False
        except BaseException:
            os.close(fd)
            raise
        finally:
            tmp.unlink(missing_ok=True)
        self._fd = fd
        return True

    def _is_current(self, fd: int) -> bool:
        """Whether ``fd`` is still the file at :attr:`path` (not one unlinked since)."""
        try:
            return os.path.samestat(os.fstat(fd), os.stat(self.path))
        except FileNotFoundError:
            return False

    def _pid(self) -> int | None:
        try:
            return int(self.path.read_text().strip() or 0)
        except (OSError, ValueError):
            return None

    def __exit__(self, *exc) -> None:
        self.path.unlink(missing_ok=True)  # before the lock is released: no one takes a doomed file
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def created_stamp(out: Path, config_hash: str) -> str:
    """Keep the first build's creation time on reruns, so resumed shards are identical."""
    stamp = out / ".created"
    if stamp.is_file():
        data = stamp.read_text().split()
        if len(data) == 2 and data[0] == config_hash:
            return data[1]
    epoch = os.environ.get("SOURCE_DATE_EPOCH")  # the reproducible-builds convention
    value = time.strftime("%Y-%m-%dT%H:%M:%SZ",
                          time.gmtime(int(epoch) if epoch and epoch.isdigit() else None))
    tmp = stamp.with_name(".created.tmp")
    tmp.write_text(f"{config_hash} {value}\n")
    os.replace(tmp, stamp)
    return value


def check_output_path(out: Path) -> None:
    """ShardError when ``out`` exists but is not a folder (a file, say)."""
    if out.exists() and not out.is_dir():
        raise ShardError(f"output folder {out} is a file, not a folder; choose another --out "
                         "(or remove that file)")


def check_previous(out: Path, config_hash: str, overwrite: bool,
                   config: dict[str, Any] | None = None) -> None:
    """Refuse to mix two configurations in one folder; clear it when ``overwrite``.

    Args:
        out: the output folder.
        config_hash: hash of the resolved config of this build.
        overwrite: delete the earlier build instead of refusing.
        config: the resolved config (``PipelineConfig.to_dict()``), to name what changed.

    Raises:
        ConfigError: ``out`` holds a build of another configuration; the message names the
            settings that differ where the earlier build recorded its config.
    """
    from kitti_prep.build.identity import config_changes
    from kitti_prep.shards import Manifest

    old = sorted(out.glob("shard-*.h5")) + sorted(out.glob("shard-*.json")) + \
        sorted(out.glob("shard-*.tmp")) + sorted(out.glob("manifest.json*"))
    if overwrite:
        for path in old:
            path.unlink(missing_ok=True)
        (out / ".created").unlink(missing_ok=True)
        return
    for path in sorted(out.glob("shard-*.json")) + [out / "manifest.json"]:
        if not path.is_file():
            continue
        try:
            other = Manifest.read(path)
        except KittiPrepError:
            continue
        if other.config_hash != config_hash:
            recorded = other.identity.get("config")
            changes = config_changes(recorded, config) if recorded and config else []
            what = ("; changed: " + "; ".join(changes)) if changes else ""
            raise ConfigError(
                f"output folder {out} holds a build of another configuration ({path.name}{what}); "
                "choose a new --out or pass --overwrite")
    for tmp in out.glob("*.tmp"):  # leftovers of a killed build
        tmp.unlink(missing_ok=True)


_SHARD_FILE = re.compile(r"shard-(\d{5,})\.(h5|json)")


def remove_stale(out: Path, n_tasks: int) -> None:
    """Remove what a rerun must not keep: ``manifest.json`` (written again at the end) and the
    shards (with their partial manifests) of task numbers ``>= n_tasks``."""
    (out / "manifest.json").unlink(missing_ok=True)
    for path in out.iterdir():
        match = _SHARD_FILE.fullmatch(path.name)
        if match and int(match.group(1)) >= n_tasks:
            path.unlink(missing_ok=True)


def write_timings(out: Path, timings: dict[str, float], seconds: float) -> None:
    """``timings.json``: seconds per stage; kept out of the manifest, which stays byte-identical
    between a build and its resumed rerun."""
    path = out / "timings.json"
    tmp = path.with_name("timings.json.tmp")
    tmp.write_text(json.dumps({"stages": timings, "wall_seconds": round(seconds, 3)},
                              sort_keys=True, indent=1) + "\n")
    os.replace(tmp, path)
