"""Bus message of the geometry process: the critical points of one robot's pairs.

Layout (little endian) after the common 32-byte header of `drivers.fri.wire` (type
CRITICAL_POINTS, robot id of the controlled robot, n = 0, sequence = the sequence counter of that
robot's state the points were computed from, stamp = the geometry process's monotonic clock at
publication [ns])::

    size  field
    4     m, number of rows (pairs of the robot, in `CollisionScene.pair_names` order)
    4     flags: bit 0 `UNPAIRED` (no rows computed: the robots' states are out of step)
    8     geometry cycle counter
    8     t_state: robot time of the robot's state used [s]
    8     compute time of the geometry cycle [µs]
    4     near pairs of the cycle (broad phase)
    4     states the process rejected so far
    12·8·m per row: valid (1/0), distance [m], timestamp [s, robot time], robot point (3) [m],
          obstacle point (3) [m], obstacle point velocity (3) [m/s]; points in the robot's base frame

Rows out of range have ``valid = 0`` (their other values are 0). A message flagged `UNPAIRED`
answers a robot's state without critical points (every row 0): in lockstep, the other robots'
newest states are of other robot times (the cell ran on while the geometry process was down), so
no rows may be computed from them; the controller takes it as no new data (its obstacle rows
keep their conservative hold), and its lockstep wait for the state's counter ends.

Decode validates length, type, the row count, ``valid ∈ {0, 1}``, the flags and finiteness, like
every message of the project.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from drivers.fri.wire import HEADER_SIZE, DecodeError, MessageType, pack_header, read_header
from service.constraints.critical_point import CriticalPoint
from service.model.snapshot import FloatArray

_FIXED = struct.Struct("<IIQddII")
UNPAIRED = 1
"""Flag: no critical points in this message (the robots' newest states are out of step)."""
ROW_FIELDS = 12
"""Float64 values per row."""


def critical_points_size(m: int) -> int:
    """Encoded size [bytes] of a message with ``m`` rows."""
    return HEADER_SIZE + _FIXED.size + 8 * ROW_FIELDS * m


@dataclass(slots=True)
class CriticalPointsMessage:
    """A decoded critical-points message.

    Attributes:
        robot_id: Controlled robot's id.
        seq: Sequence counter of the robot's state used.
        stamp_ns: Publication time on the geometry process's monotonic clock [ns].
        cycle: Geometry cycle counter.
        t_state: Robot time of the robot's state used [s].
        compute_us: Compute time of the cycle [µs].
        near: Pairs that passed the broad phase.
        rejected: States the geometry process rejected so far.
        rows: Row values, shape (m, 12) (see the module docstring).
        flags: Flags (`UNPAIRED`).
    """

    robot_id: int
    seq: int
    stamp_ns: int
    cycle: int
    t_state: float
    compute_us: float
    near: int
    rejected: int
    rows: FloatArray
    flags: int = 0

    @property
    def unpaired(self) -> bool:
        """True if the message carries no critical points (states out of step)."""
        return bool(self.flags & UNPAIRED)

    @property
    def m(self) -> int:
        """Number of rows."""
        return int(self.rows.shape[0])

    def points(self, frames: tuple[str, ...] | list[str]) -> list[CriticalPoint | None]:
        """The rows as `CriticalPoint` (``None`` where not valid); ``frames[i]`` is row i's frame."""
        out: list[CriticalPoint | None] = []
        for i, r in enumerate(self.rows):
            if r[0] == 0.0:
                out.append(None)
            else:
                out.append(CriticalPoint(frames[i], r[3:6], r[6:9], r[9:12], float(r[1]), float(r[2])))
        return out


class CriticalPointsEncoder:
    """Encodes the critical points of one robot into one reused buffer.

    Args:
        robot_id: Controlled robot's id.
        m: Number of rows.
    """

    def __init__(self, robot_id: int, m: int) -> None:
        self.robot_id = robot_id
        self.m = m
        self.buf = bytearray(critical_points_size(m))
        self.rows = np.frombuffer(self.buf, dtype="<f8", offset=HEADER_SIZE + _FIXED.size).reshape(
            m, ROW_FIELDS)

    def encode(self, points: list[CriticalPoint | None], *, seq: int, stamp_ns: int, cycle: int,
               t_state: float, time_shift: float, compute_us: float, near: int, rejected: int) -> bytes:
        """Encode ``points`` (``m`` entries); ``time_shift`` [s] is added to every timestamp."""
        if len(points) != self.m:
            raise DecodeError("bad_length", f"expected {self.m} critical points, got {len(points)}")
        pack_header(self.buf, MessageType.CRITICAL_POINTS, self.robot_id, 0, seq, stamp_ns)
        _FIXED.pack_into(self.buf, HEADER_SIZE, self.m, 0, cycle, t_state, compute_us, near, rejected)
        rows = self.rows
        rows[:] = 0.0
        for i, cp in enumerate(points):
            if cp is None:
                continue
            r = rows[i]
            r[0] = 1.0
            r[1] = cp.distance
            r[2] = cp.timestamp + time_shift
            r[3:6] = cp.robot_point
            r[6:9] = cp.obstacle_point
            r[9:12] = cp.obstacle_velocity
        return bytes(self.buf)


    def finish(self, *, seq: int, stamp_ns: int, cycle: int, t_state: float, time_shift: float,
               compute_us: float, near: int, rejected: int, flags: int = 0) -> bytes:
        """Encode the rows already written into `rows` (e.g. by `CollisionScene.write_rows`).

        ``time_shift`` [s] is added to the timestamps of the valid rows. With ``flags``
        `UNPAIRED` the rows are cleared first.
        """
        pack_header(self.buf, MessageType.CRITICAL_POINTS, self.robot_id, 0, seq, stamp_ns)
        _FIXED.pack_into(self.buf, HEADER_SIZE, self.m, flags, cycle, t_state, compute_us, near, rejected)
        if flags & UNPAIRED:
            self.rows.fill(0.0)
            return bytes(self.buf)
        if time_shift != 0.0 and self.m:
            ts = self.rows[:, 2]
            np.add(ts, time_shift * self.rows[:, 0], out=ts)
        return bytes(self.buf)


def decode_critical_points(data: bytes | bytearray | memoryview, *, m: int | None = None,
                           robot_id: int | None = None) -> CriticalPointsMessage:
    """Decode and validate a critical-points message.

    Args:
        data: The received bytes.
        m: Expected number of rows (None: any).
        robot_id: Expected robot id (None: any).

    Raises:
        DecodeError: truncated, bad_magic, bad_version, bad_type, bad_robot, bad_dimension,
            bad_length, bad_value, non_finite.
    """
    rid, _n, seq, stamp = read_header(data, MessageType.CRITICAL_POINTS, n=0, robot_id=robot_id, min_n=0)
    if len(data) < HEADER_SIZE + _FIXED.size:
        raise DecodeError("truncated", f"{len(data)} bytes, fixed part needs {HEADER_SIZE + _FIXED.size}")
    rows_n, flags, cycle, t_state, compute_us, near, rejected = _FIXED.unpack_from(data, HEADER_SIZE)
    if flags & ~UNPAIRED:
        raise DecodeError("bad_value", f"unknown flags {flags:#x}")
    if m is not None and rows_n != m:
        raise DecodeError("bad_dimension", f"expected {m} rows, got {rows_n}")
    if len(data) != critical_points_size(rows_n):
        raise DecodeError("bad_length",
                          f"expected {critical_points_size(rows_n)} bytes for {rows_n} rows, got {len(data)}")
    if not (np.isfinite(t_state) and np.isfinite(compute_us)):
        raise DecodeError("non_finite", "t_state or compute time is not finite")
    rows = np.frombuffer(data, dtype="<f8", offset=HEADER_SIZE + _FIXED.size).reshape(rows_n, ROW_FIELDS)
    if not np.isfinite(rows).all():
        raise DecodeError("non_finite", "critical points contain NaN or inf")
    valid = rows[:, 0]
    if not np.all((valid == 0.0) | (valid == 1.0)):
        raise DecodeError("bad_value", "row validity must be 0 or 1")
    return CriticalPointsMessage(rid, seq, stamp, cycle, t_state, compute_us, near, rejected,
                                 rows.astype(np.float64), flags)
