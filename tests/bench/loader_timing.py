"""One shuffled epoch through torch's DataLoader, timed: shared by bench_loading.py and
bench_monodepth2.py (imported from the scripts' own folder, not a benchmark itself).

Two CPU figures per item, each the main process and the workers together:
- ``cpu_ms_per_item``: the whole epoch, worker start-up included (``getrusage`` of this process
  and of its joined children), as a short epoch pays it;
- ``steady_cpu_ms_per_item``: from the end of the warm-up batches to the last batch, read from
  ``/proc/<pid>/stat`` of the running workers: what each further item costs once the workers
  run, which is what an epoch of a real training set (tens of thousands of items) pays.
"""

from __future__ import annotations

import os
import resource
import time

import torch
from torch.utils.data import DataLoader, RandomSampler

_TICK = os.sysconf("SC_CLK_TCK")


def _proc_cpu(pid: int) -> tuple[float, float]:
    """(user + system, system) CPU seconds so far of a running process."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICK, int(fields[12]) / _TICK


def _own_cpu(who) -> tuple[float, float]:
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime, r.ru_stime


def epoch(ds, workers: int, samples: int, batch: int, count, warmup: int = 4) -> dict:
    """Run one epoch of ``samples + warmup * batch`` items (random sampler with replacement,
    seed 0) and time it.

    Args:
        ds: the dataset.
        workers: DataLoader ``num_workers``.
        samples: items after the warm-up.
        batch: batch size.
        count: ``count(batch) -> int``, a batch's number of items.
        warmup: batches before the timed window (workers start and fill their buffers).

    Returns:
        ``samples_per_s`` (wall clock over the timed window), ``cpu_ms_per_item``,
        ``main_cpu_ms_per_item``, ``main_sys_ms_per_item``, ``workers_cpu_ms_per_item``,
        ``workers_sys_ms_per_item`` (whole epoch), ``steady_cpu_ms_per_item``,
        ``steady_main_cpu_ms_per_item``, ``steady_workers_cpu_ms_per_item`` (timed window).
    """
    g = torch.Generator().manual_seed(0)
    n_all = samples + warmup * batch
    sampler = RandomSampler(ds, replacement=True, num_samples=n_all, generator=g)
    loader = DataLoader(ds, batch_size=batch, sampler=sampler, num_workers=workers, drop_last=True)
    whole0 = [_own_cpu(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    last = n_all // batch - 1
    it = iter(loader)
    seen = 0
    for j, b in enumerate(it):
        if j == warmup - 1:
            pids = [w.pid for w in getattr(it, "_workers", [])]
            start = (time.perf_counter(), _own_cpu(resource.RUSAGE_SELF)[0],
                     sum(_proc_cpu(p)[0] for p in pids))
        elif j >= warmup:
            seen += count(b)
            if j == last:  # before the loader joins its workers
                end = (time.perf_counter(), _own_cpu(resource.RUSAGE_SELF)[0],
                       sum(_proc_cpu(p)[0] for p in pids))
    del it, loader, b  # joins the workers: their CPU time is then counted in RUSAGE_CHILDREN
    (main, main_sys), (work, work_sys) = (
        [(after - before) / n_all * 1e3 for before, after in zip(c0, _own_cpu(w))]
        for w, c0 in zip((resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN), whole0))
    steady_main = (end[1] - start[1]) / seen * 1e3
    steady_workers = (end[2] - start[2]) / seen * 1e3
    return {"samples_per_s": seen / (end[0] - start[0]),
            "cpu_ms_per_item": main + work,
            "main_cpu_ms_per_item": main, "main_sys_ms_per_item": main_sys,
            "workers_cpu_ms_per_item": work, "workers_sys_ms_per_item": work_sys,
            "steady_cpu_ms_per_item": steady_main + steady_workers,
            "steady_main_cpu_ms_per_item": steady_main,
            "steady_workers_cpu_ms_per_item": steady_workers}
