"""Compact controller diagnostics on the bus (``<cell>/<robot>/control/diag``).

Fixed layout for given ``(n, n_tasks, n_rows)``, little endian: the common 32-byte header of
`drivers.fri.wire` (type DIAG, n = joints, sequence = the answered state's counter, stamp =
controller monotonic clock [ns]), then::

    size            field
    2, 2            n_tasks, n_rows
    1, 1, 1, 1      session state, quality, flags (`DiagFlags`), layout (`DIAG_LAYOUT`)
    4               solver iterations of the cycle
    7 × 4           counters: cycles, late, solver_failures, clamped, rejected, skipped, stale
    6 × 8           t [s], compute [µs], compute max since last diag [µs], reply [µs],
                    reply max since last diag [µs], kinetic energy [J]
    4 × 8n          q [rad], q̇ estimate [rad/s], overlay torque τ - g [Nm], τ_ext [Nm]
    2 × 8 n_tasks   task scaling factors, task error norms
    2 × 8 n_tasks   active waypoint index, mode (`TimcMode` of a TIMC task), -1 where none
    3 × 8 n_tasks   task target [m], base frame: the reference position of a Cartesian
                    position task, the active waypoint of a TIMC task, 0 otherwise
    1 × n_rows      active constraint rows (0/1)

"reply" is the time from the state's arrival to the command's publication (decode, compute,
encode, put). The encoder writes into one preallocated buffer. Given the controller's tasks, it
reads the task state fields itself when it encodes (a few attribute reads per task, at the
diagnostics rate only).

Layout history (the byte after the flags; the common header's schema version is shared by every
message type and stays): 0 = layout 1 (no task state fields, the byte was reserved),
2 = this layout. Decoding rejects any other layout as ``bad_version``.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntFlag

import numpy as np

from drivers.fri.protocol import ConnectionQuality, SessionState
from drivers.fri.wire import HEADER_SIZE, DecodeError, MessageType, pack_header, read_header
from service.model.snapshot import FloatArray

_FIXED = struct.Struct("<HHBBBBI7I6d")
MAX_TASKS = 64
MAX_ROWS = 4096
DIAG_LAYOUT = 2
"""Layout version of the diagnostics body (the byte after the flags)."""
_PER_TASK = 7
"""float64 values per task: scaling, error, waypoint, mode, target (3)."""


class DiagFlags(IntFlag):
    """Bits of the diagnostics ``flags`` byte."""

    COMMANDING = 1
    """The controller computes torques for an active session."""
    STOPPED = 2
    """The solver chose the stop strategy this cycle."""
    STALE = 4
    """The state stream was stale (gap) before this message."""
    SOLVER_FAILED = 8
    """The solver failed since the previous diagnostics; the fallback command was sent."""


COUNTERS = ("cycles", "late", "solver_failures", "clamped", "rejected", "skipped", "stale")
TIMES = ("t", "compute_us", "compute_us_max", "reply_us", "reply_us_max", "kinetic_energy")


def diag_size(n: int, n_tasks: int, n_rows: int) -> int:
    """Encoded size [bytes]."""
    return HEADER_SIZE + _FIXED.size + 8 * (4 * n + _PER_TASK * n_tasks) + n_rows


@dataclass(slots=True)
class DiagMessage:
    """Decoded diagnostics of one controller cycle (see the module docstring for units)."""

    robot_id: int
    seq: int
    stamp_ns: int
    session_state: SessionState
    quality: ConnectionQuality
    flags: DiagFlags
    iterations: int
    counters: dict[str, int]
    times: dict[str, float]
    q: FloatArray
    dq: FloatArray
    tau: FloatArray
    tau_ext: FloatArray
    scaling: FloatArray
    task_error: FloatArray
    waypoint: FloatArray
    mode: FloatArray
    target: FloatArray
    """Shape (n_tasks, 3)."""
    active: FloatArray


class _TaskState:
    """Reads the active waypoint, mode and target of one task into the encoder's views."""

    def __init__(self, task: object) -> None:
        from service.references.waypoints import WaypointReference
        from service.tasks.cartesian_position import CartesianPositionTask
        from service.tasks.timc import TimcTask

        self.timc = task if isinstance(task, TimcTask) else None
        self.position = task if isinstance(task, CartesianPositionTask) else None
        ref = self.position.reference if self.position is not None else None
        self.waypoints = ref if isinstance(ref, WaypointReference) else None

    def fill(self, i: int, waypoint: FloatArray, mode: FloatArray, target: FloatArray) -> None:
        if self.timc is not None:
            w = self.timc.index
            waypoint[i] = w
            mode[i] = int(self.timc.mode)
            np.copyto(target[i], self.timc.path.points[w])
        elif self.position is not None:
            waypoint[i] = -1.0 if self.waypoints is None else self.waypoints.index
            mode[i] = -1.0
            np.copyto(target[i], self.position.reference.x)


class DiagEncoder:
    """Encodes diagnostics of a fixed size into one reused buffer.

    Args:
        robot_id: Robot id of the header.
        n: Joints.
        n_tasks: Tasks.
        n_rows: Constraint rows.
        tasks: The controller's tasks, highest priority first (``n_tasks`` of them); `encode`
            then fills ``waypoint``, ``mode`` and ``target`` from them. None: the caller fills
            them (they start at -1, -1, 0).

    Attributes:
        q, dq, tau, tau_ext, scaling, task_error, waypoint, mode: Writable views into the
            buffer; fill them, then call `encode`.
        target: Writable view, shape (n_tasks, 3).
        active: Writable ``uint8`` view of the active rows.

    Raises:
        ValueError: Sizes out of range, or ``tasks`` not of length ``n_tasks``.
    """

    def __init__(self, robot_id: int, n: int, n_tasks: int, n_rows: int, *,
                 tasks: Sequence[object] | None = None) -> None:
        if not (0 < n and 0 <= n_tasks <= MAX_TASKS and 0 <= n_rows <= MAX_ROWS):
            raise ValueError(f"diag sizes out of range: n={n}, n_tasks={n_tasks}, n_rows={n_rows}")
        if tasks is not None and len(tasks) != n_tasks:
            raise ValueError(f"diag: expected {n_tasks} tasks, got {len(tasks)}")
        self.robot_id, self.n, self.n_tasks, self.n_rows = robot_id, n, n_tasks, n_rows
        self.buf = bytearray(diag_size(n, n_tasks, n_rows))
        off = HEADER_SIZE + _FIXED.size
        arr = np.frombuffer(self.buf, dtype="<f8", count=4 * n + _PER_TASK * n_tasks, offset=off)
        self.q, self.dq, self.tau, self.tau_ext = (arr[i * n:(i + 1) * n] for i in range(4))
        k = n_tasks
        self.scaling, self.task_error, self.waypoint, self.mode = (
            arr[4 * n + i * k:4 * n + (i + 1) * k] for i in range(4))
        self.target = arr[4 * n + 4 * k:].reshape(k, 3)
        self.waypoint[:] = -1.0
        self.mode[:] = -1.0
        self.active = np.frombuffer(self.buf, dtype=np.uint8, count=n_rows, offset=off + 8 * arr.size)
        self._states = [] if tasks is None else [(i, st) for i, t in enumerate(tasks)
                                                 if (st := _TaskState(t)).timc or st.position]

    def encode(self, *, seq: int, stamp_ns: int, session_state: int, quality: int, flags: int,
               iterations: int, counters: tuple[int, ...], times: tuple[float, ...]) -> bytearray:
        """Write the header and fixed fields; returns the buffer (valid until the next call).

        Args:
            seq: Sequence counter of the answered state.
            stamp_ns: Controller clock [ns].
            session_state: FRI session state.
            quality: Connection quality.
            flags: `DiagFlags` bits.
            iterations: Solver iterations.
            counters: Values in the order of `COUNTERS` (clipped to 32 bits).
            times: Values in the order of `TIMES`.
        """
        for i, st in self._states:
            st.fill(i, self.waypoint, self.mode, self.target)
        pack_header(self.buf, MessageType.DIAG, self.robot_id, self.n, seq, stamp_ns)
        _FIXED.pack_into(self.buf, HEADER_SIZE, self.n_tasks, self.n_rows, session_state, quality,
                         flags, DIAG_LAYOUT, min(iterations, 0xFFFFFFFF),
                         *(min(c, 0xFFFFFFFF) for c in counters), *times)
        return self.buf


def decode_diag(data: bytes | bytearray | memoryview, *, n: int | None = None,
                robot_id: int | None = None) -> DiagMessage:
    """Decode and validate diagnostics.

    Raises:
        DecodeError: Reasons as in `drivers.fri.wire` (truncated, bad_length, bad_magic,
            bad_version (also a body layout other than `DIAG_LAYOUT`), bad_type, bad_robot,
            bad_dimension, bad_enum, non_finite).
    """
    rid, nj, seq, stamp = read_header(data, MessageType.DIAG, n=n, robot_id=robot_id)
    if len(data) < HEADER_SIZE + _FIXED.size:
        raise DecodeError("truncated", f"{len(data)} bytes, fixed part needs {HEADER_SIZE + _FIXED.size}")
    fields = _FIXED.unpack_from(data, HEADER_SIZE)
    n_tasks, n_rows, s, qual, flags, layout, iterations = fields[:7]
    if layout != DIAG_LAYOUT:
        raise DecodeError("bad_version", f"expected diagnostics layout {DIAG_LAYOUT}, got {layout}")
    if n_tasks > MAX_TASKS or n_rows > MAX_ROWS:
        raise DecodeError("bad_dimension",
                          f"n_tasks={n_tasks} (max {MAX_TASKS}), n_rows={n_rows} (max {MAX_ROWS})")
    size = diag_size(nj, n_tasks, n_rows)
    if len(data) != size:
        raise DecodeError("bad_length", f"expected {size} bytes for n={nj}, {n_tasks} tasks, {n_rows} rows, "
                                        f"got {len(data)}")
    try:
        state, quality = SessionState(s), ConnectionQuality(qual)
    except ValueError as exc:
        raise DecodeError("bad_enum", str(exc)) from None
    times = fields[7 + len(COUNTERS):]
    off = HEADER_SIZE + _FIXED.size
    arr = np.frombuffer(data, dtype="<f8", count=4 * nj + _PER_TASK * n_tasks, offset=off).astype(np.float64)
    if not (np.isfinite(arr).all() and np.isfinite(times).all()):
        raise DecodeError("non_finite", "diagnostics contain NaN or inf")
    active = np.frombuffer(data, dtype=np.uint8, count=n_rows, offset=off + 8 * arr.size).astype(np.float64)
    k, t0 = n_tasks, 4 * nj
    return DiagMessage(
        robot_id=rid, seq=seq, stamp_ns=stamp, session_state=state, quality=quality,
        flags=DiagFlags(flags & 0x0F), iterations=iterations,
        counters=dict(zip(COUNTERS, fields[7:7 + len(COUNTERS)], strict=True)),
        times=dict(zip(TIMES, (float(x) for x in times), strict=True)),
        q=arr[:nj], dq=arr[nj:2 * nj], tau=arr[2 * nj:3 * nj], tau_ext=arr[3 * nj:4 * nj],
        scaling=arr[t0:t0 + k], task_error=arr[t0 + k:t0 + 2 * k], waypoint=arr[t0 + 2 * k:t0 + 3 * k],
        mode=arr[t0 + 3 * k:t0 + 4 * k], target=arr[t0 + 4 * k:].reshape(k, 3), active=active,
    )
