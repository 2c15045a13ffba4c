"""SIGKILL a build process at a chosen point (shared by test_kill.py and bench_scale.py)."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import time
from pathlib import Path


def children(pid: int) -> list[int]:
    """Direct child processes of ``pid`` (Linux /proc), e.g. the workers of a local pool."""
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _lock_pid(out: Path) -> int | None:
    try:
        return int((out / ".lock").read_text().strip())
    except (OSError, ValueError):
        return None


def kill_build(command: list[str], out: Path, point: tuple, env: dict, cwd: Path,
               timeout: float = 60.0) -> dict:
    """Start ``command`` (a build into ``out``), SIGKILL it at ``point``, reap it.

    Args:
        point: ``("lock", seconds)``: that long after this build takes the output lock;
            ``("tmp", k)``: while a shard is being written and at least ``k`` shards are done;
            ``("frame", n)``: the build kills itself at its n-th decoded frame (in-process
            builds only: the fault hook of kitti_prep.build.executors, deterministic).

    Returns:
        ``{"killed": bool (False: the build finished first), "at": seconds since start,
        "finished_shards": int, "children": child processes seen, "orphans": pids of those
        still alive 2 s after the kill}``.
    """
    kind, arg = point
    if kind == "frame":  # the build SIGKILLs itself at its N-th decoded frame (fault hook)
        from kitti_prep.build.executors import FAULT_ENV

        marker = out.parent / f".kill-marker-{time.monotonic_ns()}"
        env = {**env, FAULT_ENV: f"{arg}:{marker}"}
    start = time.perf_counter()
    proc = subprocess.Popen(command, env=env, cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    armed_at = None
    workers: set[int] = set()
    try:
        while proc.poll() is None:
            if time.perf_counter() - start > timeout:
                raise TimeoutError(f"build {command} did not reach {point} in {timeout} s")
            workers.update(children(proc.pid))
            if kind == "frame":
                fire = False
            elif kind == "lock":
                if armed_at is None and _lock_pid(out) == proc.pid:  # not a stale lock
                    armed_at = time.perf_counter()
                fire = armed_at is not None and time.perf_counter() - armed_at >= arg
            else:
                done = len(list(out.glob("shard-*.h5"))) if out.is_dir() else 0
                fire = done >= arg and any(out.glob("shard-*.h5*.tmp"))
            if fire:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait()
                break
            time.sleep(0.002)
        else:
            if kind == "frame" and proc.returncode == -signal.SIGKILL:
                return {"killed": True, "at": round(time.perf_counter() - start, 3),
                        "finished_shards": len(list(out.glob("shard-*.h5"))),
                        "children": len(workers), "orphans": []}
            return {"killed": False, "at": time.perf_counter() - start,
                    "finished_shards": len(list(out.glob("shard-*.h5"))), "children": len(workers),
                    "orphans": []}
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    deadline = time.perf_counter() + 2.0
    while any(alive(p) for p in workers) and time.perf_counter() < deadline:
        time.sleep(0.02)
    return {"killed": True, "at": round(time.perf_counter() - start, 3),
            "finished_shards": len(list(out.glob("shard-*.h5"))), "children": len(workers),
            "orphans": [p for p in workers if alive(p)]}


def random_point(rng: random.Random, n_shards: int) -> tuple:
    """A random kill point: half at a random time after the lock, half in a shard write."""
    if rng.random() < 0.5:
        return ("lock", rng.uniform(0.0, 1.5))
    return ("tmp", rng.randrange(n_shards))
