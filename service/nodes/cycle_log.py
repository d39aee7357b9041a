"""Per-cycle records of a cell process, for finding out afterwards why a cycle went bad.

The driver and the controller can each keep one row per cycle (``--cycle-log FILE``) with the
wall-clock instants of what they did: the driver when it published the state, when the reply
arrived and when the controller says it sent it; the controller when it started waiting, when
it took the state and when its reply left. All instants are ``time.perf_counter()`` seconds,
which is ``CLOCK_MONOTONIC`` on Linux and so shared by every process of one host: the two logs
of a cell on one host can be joined on the sequence counter (`tools/cycle_report.py`). The file
is a structured ``.npy`` (column names included; it loads with ``allow_pickle=False``).

The table is preallocated; a row is written in place. Rows beyond the capacity are counted
(``dropped``) and logged once, never silently lost.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from service.errors import PhriError

log = logging.getLogger(__name__)

DRIVER_FIELDS = ("seq", "t_due", "t_pub", "t_reply", "t_sent", "session_state", "quality")
"""Driver row: state counter; when the cycle was due (realtime tick, NaN in lockstep), when the
state was published, when the reply for it arrived (NaN: none within the reply window), the
reply's sender stamp (NaN: none) [s]; session state and quality of the published state."""

CONTROLLER_FIELDS = ("t_wait", "t_take", "batch", "cpu_wait", "seq", "t_sent", "compute_us", "cpu_answer")
"""Controller row: when it started waiting for a state (NaN: callback dispatch), when it took
one [s]; states in the batch taken (0: a housekeeping wake-up); its main thread's CPU time during
the wait [s] (NaN: callback dispatch); the counter it answered (NaN: none), when sending the
reply returned (NaN: no reply; the reply may arrive before) [s]; ``Controller.step`` time [µs]
(NaN: not commanding); the answering thread's CPU time from taking the state to the end of
sending [s] (NaN: no reply): well below ``t_sent - t_take`` means the answer was preempted, not
slow. (A thread that moves between CPUs, as Zenoh's in callback dispatch, can read up to ~0.1 ms
over its wall time, from the kernel's per-CPU clocks; the pinned main thread of loop dispatch
reads true.)"""


class CycleLog:
    """A preallocated table of per-cycle rows with named float64 columns.

    Args:
        fields: Column names.
        capacity: Rows kept [cycles].

    Raises:
        PhriError: A capacity below 1 or no columns.
    """

    def __init__(self, fields: tuple[str, ...], capacity: int) -> None:
        if capacity < 1 or not fields:
            raise PhriError(f"cycle log: capacity {capacity} and {len(fields)} columns: "
                            "need at least 1 of each")
        self.fields = fields
        self.capacity = capacity
        self._rows = np.full((capacity, len(fields)), np.nan)
        self.rows = 0
        """Rows written."""
        self.dropped = 0
        """Rows not written because the table was full."""

    def add(self, *values: float) -> None:
        """Write one row (one value per column, in the order of ``fields``)."""
        if self.rows < self.capacity:
            self._rows[self.rows] = values
            self.rows += 1
            return
        if self.dropped == 0:
            log.warning("cycle log full (%d rows): further cycles are counted, not kept", self.capacity)
        self.dropped += 1

    def set_last(self, column: int, *values: float) -> None:
        """Overwrite columns ``column``, ``column + 1``, ... of the last written row.

        Nothing happens if no row was written or the table is full (the row was not kept).
        """
        if self.rows and not self.dropped:
            self._rows[self.rows - 1, column:column + len(values)] = values

    def table(self) -> np.ndarray:
        """The written rows as a structured array (one named float64 field per column; a copy)."""
        dtype = np.dtype([(f, "<f8") for f in self.fields])
        out = np.empty(self.rows, dtype=dtype)
        for i, f in enumerate(self.fields):
            out[f] = self._rows[: self.rows, i]
        return out

    def save(self, path: Path) -> None:
        """Write the rows to ``path`` (``.npy``, structured).

        The rows are written from the table itself, seen as records (no copy: a process that
        saves its log on exit does not grow by the log's size).
        """
        path.parent.mkdir(parents=True, exist_ok=True)
        dtype = np.dtype([(f, "<f8") for f in self.fields])
        records = self._rows[: self.rows].view(dtype).reshape(-1)
        np.save(path, records, allow_pickle=False)
        if self.dropped:
            log.warning("cycle log %s: %d rows kept, %d cycles beyond the capacity dropped", path, self.rows,
                        self.dropped)


def load(path: Path, fields: tuple[str, ...]) -> np.ndarray:
    """Read a cycle log written by `CycleLog.save` and check its columns.

    Raises:
        PhriError: Not a structured array with exactly ``fields``.
    """
    try:
        a: np.ndarray = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise PhriError(f"cycle log {path}: cannot read: {exc}") from exc
    names = a.dtype.names
    if names != fields:
        raise PhriError(f"cycle log {path}: columns {names}, expected {fields}")
    return a
