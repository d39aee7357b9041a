"""Critical points fed from outside the control core (the geometry process on the bus).

The controller node decodes each critical-points message and hands its rows to `feed`; the
obstacle constraint reads the newest ones every cycle. The source holds no bus: it only keeps the
newest rows and converts their timestamps from robot time to controller time (``origin``, the
robot time of controller time 0). Before the first message every row has a point of unknown age
(see `ObstacleConstraint`: no data counts as stale from controller time 0).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from service.constraints.critical_point import CriticalPoint, CriticalPointSource
from service.errors import ConfigError, check_shape
from service.model.snapshot import FloatArray, ModelSnapshot

ROW_FIELDS = 12
"""Values per row: valid, distance, timestamp, robot point (3), obstacle point (3), velocity (3)."""


def row_point(row: FloatArray, frame: str, origin: float) -> CriticalPoint:
    """The critical point of one valid row (`ROW_FIELDS`), its timestamp in controller time.

    Args:
        row: One row, shape (12,) (its arrays are views of it).
        frame: The row's robot frame.
        origin: Robot time of controller time 0 [s].
    """
    return CriticalPoint(frame, row[3:6], row[6:9], row[9:12], float(row[1]), float(row[2]) - origin)


class BusCriticalPointSource(CriticalPointSource):
    """The newest critical points received for a fixed list of pairs.

    Args:
        pairs: Pair names in row order (``CollisionScene.pair_names`` of the robot).
        row_frames: Robot frame of every row.

    Attributes:
        origin: Robot time of controller time 0 [s] (set by the node every cycle).
        received: Messages fed so far.
        seq: Sequence counter of the robot state of the newest message (-1: none).
        t_state: Robot time of the robot state of the newest message [s] (-inf: none).
    """

    def __init__(self, pairs: Sequence[str], row_frames: Sequence[str]) -> None:
        if len(pairs) != len(row_frames):
            raise ConfigError(f"bus source: {len(pairs)} pairs but {len(row_frames)} row frames")
        self._pairs = tuple(pairs)
        self._row_frames = tuple(row_frames)
        self._frames = tuple(dict.fromkeys(row_frames))
        self._rows = np.zeros((len(pairs), ROW_FIELDS))
        self.origin = 0.0
        self.received = 0
        self.seq = -1
        self.t_state = -math.inf

    @property
    def pairs(self) -> tuple[str, ...]:
        """Pair names in row order."""
        return self._pairs

    @property
    def frames(self) -> tuple[str, ...]:
        """Robot frames of the rows."""
        return self._frames

    @property
    def has_data(self) -> bool:
        """True once a message was fed."""
        return self.received > 0

    def feed(self, rows: FloatArray, *, seq: int, t_state: float) -> None:
        """Take the rows of a new message (timestamps in robot time).

        Args:
            rows: Shape (m, 12), see `ROW_FIELDS`.
            seq: Sequence counter of the robot state the rows were computed from.
            t_state: Robot time of that state [s].
        """
        check_shape("critical point rows", rows, (len(self._pairs), ROW_FIELDS))
        np.copyto(self._rows, rows)
        self.received += 1
        self.seq = seq
        self.t_state = t_state

    def data_time(self) -> float:
        """Controller time of the robot state of the newest message [s] (-inf before any)."""
        return self.t_state - self.origin

    def row_table(self) -> tuple[FloatArray, tuple[str, ...], float] | None:
        """The newest rows as they were fed (None before the first message)."""
        return (self._rows, self._row_frames, self.origin) if self.received else None

    def critical_points(self, snap: ModelSnapshot) -> list[CriticalPoint | None]:
        """The newest rows as critical points, timestamps in controller time."""
        out: list[CriticalPoint | None] = []
        if not self.received:
            return [None] * len(self._pairs)
        for i, r in enumerate(self._rows):
            out.append(None if r[0] == 0.0 else row_point(r, self._row_frames[i], self.origin))
        return out
