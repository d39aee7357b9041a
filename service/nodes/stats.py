"""Per-cycle timing statistics kept by the cell processes (preallocated, no per-cycle allocation)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from service.bus.presence import status_json
from service.model.snapshot import FloatArray


class TimingLog:
    """A ring of the most recent samples, running totals, and optionally every sample.

    Args:
        recent: Ring size [samples]; `summary` reports over it.
        keep_all: Also keep every sample (in chunks of ``recent``) for `all`.
    """

    def __init__(self, recent: int = 10_000, *, keep_all: bool = False) -> None:
        self._ring = np.zeros(recent)
        self._pos = 0
        self._filled = 0
        self.count = 0
        self.max = 0.0
        self._keep_all = keep_all
        self._chunks: list[FloatArray] = []

    def add(self, value: float) -> None:
        """Add one sample."""
        self._ring[self._pos] = value
        self._pos += 1
        self.count += 1
        if value > self.max:
            self.max = value
        if self._pos == self._ring.size:
            if self._keep_all:
                self._chunks.append(self._ring.copy())
            self._pos = 0
        if self._filled < self._ring.size:
            self._filled += 1

    def recent(self) -> FloatArray:
        """The samples of the ring (unordered copy)."""
        return self._ring[: self._filled].copy()

    def all(self) -> FloatArray:
        """Every sample in order (needs ``keep_all``)."""
        return np.concatenate([*self._chunks, self._ring[: self._pos]])

    def summary(self) -> dict[str, float]:
        """``p50``, ``p99``, ``max`` of the ring, the all-time ``max_all`` and ``count``."""
        r = self._ring[: self._filled]
        if r.size == 0:
            return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"), "max_all": float("nan"),
                    "count": 0}
        p50, p99 = np.percentile(r, [50, 99])
        return {"p50": float(p50), "p99": float(p99), "max": float(r.max()), "max_all": self.max,
                "count": self.count}


def write_exit_files(
    summary_path: Path | None,
    status: Callable[[], dict[str, Any]],
    compute_path: Path | None = None,
    compute: TimingLog | None = None,
) -> None:
    """What a cell process leaves at its stop: its status as JSON and, if asked, every compute sample.

    Args:
        summary_path: JSON file for ``status()`` (none: not written).
        status: The process's status (the same dict its status queryable answers).
        compute_path: ``.npy`` file for the compute samples [µs] (none: not written).
        compute: The samples (a `TimingLog` with ``keep_all``).
    """
    if summary_path is not None:
        summary_path.parent.mkdir(parents=True, exist_ok=True)
        summary_path.write_text(status_json(status()), encoding="utf-8")
    if compute_path is not None and compute is not None:
        compute_path.parent.mkdir(parents=True, exist_ok=True)
        np.save(compute_path, compute.all())
