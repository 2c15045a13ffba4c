"""Batches from DataLoader workers to the main process through reused shared memory, unconverted.

torch's DataLoader moves a worker's batch by stacking every tensor key into new shared memory
that the main process maps anew: each 4 KiB page of each batch is faulted in twice (written in
the worker, read in the main process), and on the 2-core machines of tests/bench those faults
cost more than making the sample (tests/bench/bench_monodepth2.py and bench_loading.py measure
it); each small tensor of a batch also costs a shared-memory file and a descriptor passed
between the processes.

Here a worker writes a batch's tensors into a *region*: a block of shared memory it allocates
once and reuses, laid out key by key as the collated batch (each key's rows contiguous, shape
``(B, *shape)``), with chosen uint8 keys already converted to float32 ``x / 255``. The collated
batch that the DataLoader pickles carries only the region and row numbers, as strings (and any
values that are not tensors, e.g. keys), so it holds no tensor and passes no descriptor; a
region's shared-memory descriptor goes with the first batch written into it. When the main process unpickles it (the DataLoader's result
queue, or its pin-memory thread), the batch tensors are views of the region: nothing is copied
or converted there. The region stays busy while any of those tensors (or a view of one) lives,
and the worker reuses it once they are all gone; a worker adds regions while all of its own are
busy, so a trainer that holds batches costs memory, never wrong values. Regions live in shared
memory, so pages written once stay mapped in both processes.

A dataset opts in with ``__getitems__``, which the DataLoader calls with the indices of a whole
batch::

    def __getitems__(self, indices):
        samples = [... for i in indices]           # dicts of tensors
        if torch.utils.data.get_worker_info() is None:
            return samples
        return ship_batch(self, samples, bulk=list(samples[0]), to_float=[...])

(``ship`` does the same for one sample from ``__getitem__``: used when a wrapper such as
``ConcatDataset`` has no ``__getitems__``; such samples arrive copied into one batch.) The main
process receives exactly what ``default_collate`` of the samples would give (same keys in the
same order, shapes, dtypes and values, contiguous), with the ``to_float`` keys divided by 255
as float32. Any collate function that treats mappings as torch's default collate does (copy,
then update key by key) works; the region and row numbers travel under :data:`SLOT_KEY`.
"""

from __future__ import annotations

import mmap
import os
import sys
import threading
import weakref

import numpy as np
import torch

SLOT_KEY = "_kp_slot"
"""Key under which a shipped sample carries ``"region:row"`` (removed on arrival): a string,
which torch's collate gathers into a list, so a batch holds no tensor of its own that would cost
a shared-memory file and a descriptor per batch."""
_ALIGN = 64
_HEADER = _ALIGN
"""Bytes before a region's data: byte 0 is 1 while the region is busy, bytes 8-15 its rows."""
_POOL_SIZE = 4


def _aligned(nbytes: int) -> int:
    return -(-nbytes // _ALIGN) * _ALIGN


class _Layout:
    """Where each bulk tensor of a sample lies in a region (offsets in bytes)."""

    def __init__(self, sample: dict, bulk, to_float):
        self.order = list(sample)
        self.bulk = frozenset(bulk)
        self.to_float = frozenset(to_float)
        self.parts = []  # (key, dtype, region dtype, shape, bytes per row in the region)
        for key in bulk:
            t = sample[key]
            if key in self.to_float and t.dtype != torch.uint8:
                raise ValueError(f"to_float key {key!r} is {t.dtype}, not torch.uint8")
            out = torch.float32 if key in self.to_float else t.dtype
            self.parts.append((key, t.dtype, out, tuple(t.shape), t.numel() * out.itemsize))

    def offsets(self, rows: int) -> tuple[list[int], int]:
        """Each part's offset in a region of ``rows`` rows, and the region's size."""
        offsets, at = [], _HEADER
        for part in self.parts:
            offsets.append(at)
            at += _aligned(rows * part[4])
        return offsets, at

    def matches(self, sample: dict) -> bool:
        return list(sample) == self.order and all(
            sample[k].dtype == d and tuple(sample[k].shape) == s for k, d, _, s, _ in self.parts)


def _rows(region: torch.Tensor) -> int:
    return int(region[8:16].view(torch.int64))


class _WorkerRegions:
    """The regions of one worker process: shared uint8 tensors, header then data."""

    def __init__(self, layout: _Layout):
        self.layout = layout
        self.pid = os.getpid()
        self.regions: list[torch.Tensor] = []
        self.sent: set[int] = set()  # regions the main process has been given

    def put(self, samples: list[dict]) -> int:
        """Write the samples into a free region as rows 0..n-1; return the region's number."""
        n = len(samples)
        number = self._free_region(n)
        region = self.regions[number]
        region[0] = 1
        offsets, _ = self.layout.offsets(_rows(region))
        for (key, _, out, shape, nbytes), at in zip(self.layout.parts, offsets):
            block = region[at:at + n * nbytes].view(out).view((n,) + shape)
            if key in self.layout.to_float:  # one pass, the values of x.float().div_(255.0)
                for row, sample in zip(block, samples):
                    torch.div(sample[key], 255.0, out=row)
            else:
                torch.stack([sample[key] for sample in samples], out=block)
        return number

    def _free_region(self, n: int) -> int:
        free = [(_rows(r), i) for i, r in enumerate(self.regions) if r[0] == 0 and _rows(r) >= n]
        if free:
            return min(free)[1]
        region = _shared_bytes(self.layout.offsets(n)[1])
        region[:_HEADER] = 0
        region[8:16].view(torch.int64)[0] = n
        self.regions.append(region)
        return len(self.regions) - 1


def _shared_bytes(nbytes: int) -> torch.Tensor:
    """A uint8 tensor of ``nbytes`` in new shared memory, its pages untouched (``share_memory_``
    of a new tensor would fill private pages first and copy them over)."""
    new_shared = getattr(torch.UntypedStorage, "_new_shared", None)
    if new_shared is None:
        return torch.empty(nbytes, dtype=torch.uint8).share_memory_()
    return torch.empty(0, dtype=torch.uint8).set_(new_shared(nbytes))


class ShippedSample(dict):
    """A sample (or, after collation, a batch) whose bulk tensors wait in a worker's region.

    Unpickling it (in the main process) returns a plain dict with the bulk tensors in place
    (:func:`_arrive`); copying it (torch's collate does) keeps the regions.
    """

    __slots__ = ("_slots",)

    def __copy__(self) -> "ShippedSample":
        out = ShippedSample(self)
        out._slots = self._slots
        return out

    def __reduce__(self):
        # A region travels (as a shared-memory descriptor) with its first batch only: it is
        # reused only after the main process freed it, so after it arrived there.
        slots = self._slots
        numbers = {number for number, _ in _pairs(self[SLOT_KEY])}
        new = {i: slots.regions[i] for i in sorted(numbers - slots.sent)}
        slots.sent.update(new)
        return _arrive, (dict(self), (slots.pid, id(slots)), new, slots.layout)


def ship_batch(owner, samples: list[dict], bulk, to_float=()) -> list[ShippedSample]:
    """Move the ``bulk`` tensors of a batch's samples, made in a DataLoader worker, into one
    shared region laid out as their collated batch.

    Args:
        owner: the dataset; it keeps this worker's regions (attribute ``_kp_worker_slots``).
        samples: dicts of tensors, at least one; every sample of the worker has the same keys,
            and the bulk tensors the same shapes and dtypes.
        bulk: keys of the tensors to move through the region (all of them saves a
            shared-memory file per other key and batch).
        to_float: keys among ``bulk`` of uint8 tensors the main process receives as float32
            ``x / 255`` (converted here, in the worker).

    Returns:
        The samples without their bulk tensors and with :data:`SLOT_KEY`, for the DataLoader
        to collate into one batch and send (the region is freed as a whole, so its samples
        must not be split across batches; the DataLoader collates what ``__getitems__``
        returns as one batch).

    Raises:
        ValueError: no samples; a sample whose keys, shapes or dtypes differ from the worker's
            first one; a ``to_float`` key that is not uint8.
    """
    if not samples:
        raise ValueError("ship_batch needs at least one sample")
    slots = getattr(owner, "_kp_worker_slots", None)
    if slots is None or slots.pid != os.getpid():
        slots = _WorkerRegions(_Layout(samples[0], bulk, to_float))
        owner._kp_worker_slots = slots
    if not all(slots.layout.matches(s) for s in samples):
        raise ValueError("a worker's samples must share keys, shapes and dtypes to travel "
                         "through shared regions")
    number = slots.put(samples)
    out = []
    for row, sample in enumerate(samples):
        shipped = ShippedSample({k: v for k, v in sample.items() if k not in slots.layout.bulk})
        shipped[SLOT_KEY] = f"{number}:{row}"
        shipped._slots = slots
        out.append(shipped)
    return out


def ship(owner, sample: dict, bulk, to_float=()) -> ShippedSample:
    """:func:`ship_batch` for one sample (a region of its own), from ``__getitem__``.

    Args:
        owner, bulk, to_float: as :func:`ship_batch`.
        sample: a dict of tensors.

    Returns:
        The sample without its bulk tensors and with :data:`SLOT_KEY`.

    Raises:
        ValueError: as :func:`ship_batch`.
    """
    return ship_batch(owner, [sample], bulk, to_float)[0]


_pool: list[np.ndarray] = []
_received: dict[tuple[int, int], dict[int, torch.Tensor]] = {}
"""The regions of each sender, ``(worker pid, id of its _WorkerRegions)``: a worker may ship
for several datasets (e.g. a ``ConcatDataset``), each numbering its own regions."""
_lock = threading.Lock()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _keep_mapped(sender: tuple[int, int], regions: dict) -> dict:
    """Add a sender's newly sent regions to those it sent before (each region travels once,
    and later batches name it by number) and return them all; forget exited workers' regions.
    Held here, mapped regions are also found in torch's cache instead of being mapped anew."""
    with _lock:
        if sender not in _received:
            for old in [k for k in _received if not _alive(k[0])]:
                del _received[old]
            _received[sender] = {}
        _received[sender].update(regions)
        return _received[sender]


def _release(region: torch.Tensor) -> None:
    region[0] = 0


def _buffer(nbytes: int) -> np.ndarray:
    """A byte buffer: a pooled one no tensor views any more, else a new one. Pooled buffers are
    shared memory: reused, their pages stay mapped, and a fork (a DataLoader starting its
    workers) does not make them copy-on-write as it would private memory."""
    with _lock:
        for buf in _pool:
            if buf.size == nbytes and sys.getrefcount(buf) == 3:  # _pool, buf, the argument
                return buf
        buf = np.frombuffer(mmap.mmap(-1, nbytes), np.uint8)
        if len(_pool) == _POOL_SIZE:
            _pool.pop(0)
        _pool.append(buf)
        return buf


def _pairs(slot) -> list[tuple[int, int]]:
    """``(region, row)`` of each sample: ``slot`` is one ``"region:row"`` or a list of them."""
    return [tuple(int(v) for v in p.split(":")) for p in ([slot] if isinstance(slot, str) else slot)]


def _arrive(inputs: dict, sender: tuple[int, int], new_regions: dict, layout: _Layout) -> dict:
    """The batch (or sample) with its bulk tensors in place: views of the region when the
    rows are one region's 0..n-1 in order (a batch from ``ship_batch``), else copies."""
    regions = _keep_mapped(sender, new_regions)
    slot = inputs.pop(SLOT_KEY)
    lead = () if isinstance(slot, str) else (len(slot),)
    pairs = _pairs(slot)
    first = pairs[0][0]
    if pairs == [(first, row) for row in range(len(pairs))]:
        bulk = _views(regions[first], layout, len(pairs), lead)
    else:
        bulk = _copies(regions, layout, pairs, lead)
    return {key: bulk[key] if key in bulk else inputs[key] for key in layout.order}


def _views(region: torch.Tensor, layout: _Layout, n: int, lead: tuple) -> dict:
    holder = region.numpy().view()  # an object of its own: its end (no view left) frees the region
    weakref.finalize(holder, _release, region)
    flat = torch.from_numpy(holder)
    offsets, _ = layout.offsets(_rows(region))
    return {key: flat[at:at + n * nbytes].view(out).view(lead + shape)
            for (key, _, out, shape, nbytes), at in zip(layout.parts, offsets)}


def _copies(regions: dict, layout: _Layout, pairs: list, lead: tuple) -> dict:
    n = len(pairs)
    sizes = [_aligned(n * part[4]) for part in layout.parts]
    flat, at, outs = torch.from_numpy(_buffer(sum(sizes))), 0, []
    for (key, _, out, shape, nbytes), size in zip(layout.parts, sizes):
        outs.append(flat[at:at + n * nbytes].view(out).view((n,) + shape))
        at += size
    for b, (number, row) in enumerate(pairs):
        region = regions[number]
        offsets, _ = layout.offsets(_rows(region))
        for (key, _, out, shape, nbytes), start, dst in zip(layout.parts, offsets, outs):
            src = region[start + row * nbytes:start + (row + 1) * nbytes]
            dst[b].copy_(src.view(out).view(shape))
    for number in {number for number, _ in pairs}:
        _release(regions[number])
    return {part[0]: dst.view(lead + part[3]) for part, dst in zip(layout.parts, outs)}
