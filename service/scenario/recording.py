"""Preallocated time-series recording of a scenario run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from service.model.snapshot import FloatArray


class Recording:
    """Fixed-capacity arrays, one row per recorded cycle.

    Channels are created on first use with the shape of the first sample; later samples must
    have the same shape.

    Args:
        capacity: Maximum number of rows.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.rows = 0
        self._data: dict[str, FloatArray] = {}

    def begin_row(self) -> int:
        """Open the next row; returns its index."""
        if self.rows >= self.capacity:
            raise IndexError(f"recording full ({self.capacity} rows)")
        self.rows += 1
        return self.rows - 1

    def put(self, row: int, name: str, value: FloatArray | float) -> None:
        """Store ``value`` in channel ``name`` at ``row``."""
        arr = self._data.get(name)
        if arr is None:
            v = np.asarray(value, dtype=float)
            arr = np.full((self.capacity, *v.shape), np.nan)
            self._data[name] = arr
        arr[row] = value

    def __getitem__(self, name: str) -> FloatArray:
        return self._data[name][: self.rows]

    def __contains__(self, name: str) -> bool:
        return name in self._data

    def channels(self) -> list[str]:
        """Names of the recorded channels."""
        return sorted(self._data)

    def save(self, path: Path) -> None:
        """Write all channels to a compressed ``.npz`` (no pickle)."""
        arrays: dict[str, Any] = {k: v[: self.rows] for k, v in self._data.items()}
        np.savez_compressed(path, allow_pickle=False, **arrays)

    @classmethod
    def load(cls, path: Path) -> Recording:
        """Read a recording written by `save` (no pickle)."""
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: np.array(data[name]) for name in data.files}
        rows = len(next(iter(arrays.values()))) if arrays else 0
        rec = cls(rows)
        rec.rows = rows
        rec._data = arrays
        return rec
