"""Stages and the tiny runner that chains them (in the spirit of webdataset).

A stage is a function from an iterator of records to an iterator of records. A per-record step
is a plain function lifted by :func:`per_record`; window stages (triplets) keep their own small
buffer. :func:`run` chains stages and times each one, so the build can report where time goes.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

Stage = Callable[[Iterator[Any]], Iterator[Any]]


def per_record(fn: Callable[[Any], Any]) -> Stage:
    """Lift ``fn(record) -> record | None`` to a stage; ``None`` drops the record."""

    def stage(records: Iterator[Any]) -> Iterator[Any]:
        for record in records:
            out = fn(record)
            if out is not None:
                yield out

    stage.__name__ = getattr(fn, "__name__", "per_record")
    return stage


class StageTimer:
    """Accumulates the wall time spent inside each stage (exclusive of its upstream)."""

    def __init__(self) -> None:
        self.inclusive: dict[str, float] = {}
        self.extra: dict[str, float] = {}
        self._order: list[str] = []

    def wrap(self, name: str, records: Iterator[Any]) -> Iterator[Any]:
        """Return ``records`` with the time of each ``next()`` added to stage ``name``."""
        self.inclusive.setdefault(name, 0.0)
        if name not in self._order:
            self._order.append(name)
        return self._timed(name, iter(records))

    def _timed(self, name: str, it: Iterator[Any]) -> Iterator[Any]:
        while True:
            start = time.perf_counter()
            try:
                record = next(it)
            except StopIteration:
                self.inclusive[name] += time.perf_counter() - start
                return
            self.inclusive[name] += time.perf_counter() - start
            yield record

    def add(self, name: str, seconds: float) -> None:
        """Add time spent outside the chain (e.g. the sink) to stage ``name``."""
        self.extra[name] = self.extra.get(name, 0.0) + seconds

    def exclusive(self) -> dict[str, float]:
        """Seconds per stage, each without the time of the stages before it."""
        out, upstream = {}, 0.0
        for name in self._order:
            total = self.inclusive[name]
            out[name] = max(total - upstream, 0.0)
            upstream = total
        for name, seconds in self.extra.items():
            out[name] = out.get(name, 0.0) + seconds
        return out


def run(source: Iterable[Any], stages: list[tuple[str, Stage]],
        timer: StageTimer | None = None) -> Iterator[Any]:
    """Chain ``stages`` over ``source``; return the final iterator.

    Args:
        source: the first records (e.g. frames with paths, no pixels).
        stages: ``(name, stage)`` pairs, applied in order.
        timer: when given, records each stage's time under its name (``"source"`` first).
    """
    records: Iterator[Any] = iter(source)
    if timer is not None:
        records = timer.wrap("source", records)
    for name, stage in stages:
        records = stage(records)
        if timer is not None:
            records = timer.wrap(name, records)
    return records
