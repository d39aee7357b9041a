"""Versioned fixed-layout binary encoding of the FRI messages for the bus.

Every message starts with the same 32-byte little-endian header::

    offset size field
    0      4    magic  b"PHRI"
    4      2    schema version (`SCHEMA_VERSION`)
    6      2    message type (`MessageType`)
    8      4    robot id
    12     2    n, number of joints
    14     2    reserved (0)
    16     8    sequence counter (unsigned)
    24     8    sender time stamp [ns] (signed)

followed by a body whose size depends only on the type and n. `decode_*` validates length,
magic, version, type, dimensions, enumerations and finiteness, and raises `DecodeError` with the
reason; `DecodeStats` counts rejections by reason. No pickle anywhere.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from enum import IntEnum

import numpy as np

from drivers.fri.protocol import (
    ClientCommandMode,
    CommandMessage,
    ConnectionQuality,
    ControlMode,
    DriveState,
    FloatArray,
    MonitoringMessage,
    OperationMode,
    SafetyState,
    SessionState,
)
from service.errors import PhriError

MAGIC = b"PHRI"
SCHEMA_VERSION = 1
MAX_JOINTS = 32

_HEADER = struct.Struct("<4sHHIHHQq")
HEADER_SIZE = _HEADER.size
# sample_time, tracking, 7 enum bytes + 1 pad
_MON_FIXED = struct.Struct("<dd8B")
_MON_ARRAYS = 6
_CMD_ARRAYS = 2
_MON_HEAD = struct.Struct("<4sHHIHHQqdd8B")
"""Header and fixed monitoring fields in one unpack (the decoders' fast path)."""
_all = np.logical_and.reduce
"""``all`` of a boolean vector without the Python wrapper of ``ndarray.all``."""


class MessageType(IntEnum):
    """Message types on the bus (each body is defined beside the process that publishes it)."""

    MONITORING = 1
    COMMAND = 2
    DIAG = 3
    """Controller diagnostics (``service/nodes/diag.py``)."""
    TRUTH = 4
    """Simulator ground truth (``drivers/mujoco_fri_node.py``)."""
    HEARTBEAT = 5
    """Process heartbeat (``service/bus/heartbeat.py``)."""
    CRITICAL_POINTS = 6
    """Critical points of one robot from the geometry process (``geometry/messages.py``)."""


class DecodeError(PhriError):
    """A received message is malformed; ``reason`` is a short machine-readable tag."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


class DecodeStats:
    """Counts decoded and rejected messages (by reason)."""

    def __init__(self) -> None:
        self.accepted = 0
        self.rejected: Counter[str] = Counter()

    def reject(self, err: DecodeError) -> None:
        """Count a rejection."""
        self.rejected[err.reason] += 1


_MON_BODY = HEADER_SIZE + _MON_FIXED.size
"""Offset of the joint vectors in a monitoring message [bytes]."""


def monitoring_size(n: int) -> int:
    """Encoded size [bytes] of a monitoring message for ``n`` joints."""
    return HEADER_SIZE + _MON_FIXED.size + 8 * _MON_ARRAYS * n


def command_size(n: int) -> int:
    """Encoded size [bytes] of a command message for ``n`` joints."""
    return HEADER_SIZE + 8 * _CMD_ARRAYS * n


def encode_monitoring(msg: MonitoringMessage, robot_id: int) -> bytes:
    """Encode a monitoring message."""
    n = int(msg.measured_position.shape[0])
    buf = bytearray(monitoring_size(n))
    stamp = int(msg.time_sec) * 1_000_000_000 + int(msg.time_nsec)
    _HEADER.pack_into(buf, 0, MAGIC, SCHEMA_VERSION, MessageType.MONITORING, robot_id, n, 0,
                      msg.seq & 0xFFFFFFFFFFFFFFFF, stamp)
    _MON_FIXED.pack_into(
        buf, HEADER_SIZE, msg.sample_time, msg.tracking_performance, int(msg.session_state),
        int(msg.quality), int(msg.safety_state), int(msg.drive_state), int(msg.operation_mode),
        int(msg.control_mode), int(msg.command_mode), 0,
    )
    arrays = np.frombuffer(buf, dtype="<f8", offset=HEADER_SIZE + _MON_FIXED.size).reshape(_MON_ARRAYS, n)
    arrays[0] = msg.measured_position
    arrays[1] = msg.measured_torque
    arrays[2] = msg.commanded_position
    arrays[3] = msg.commanded_torque
    arrays[4] = msg.external_torque
    arrays[5] = msg.ipo_position
    return bytes(buf)


def encode_command(msg: CommandMessage, robot_id: int, stamp_ns: int = 0) -> bytes:
    """Encode a command message."""
    n = int(msg.torque.shape[0])
    buf = bytearray(command_size(n))
    _HEADER.pack_into(buf, 0, MAGIC, SCHEMA_VERSION, MessageType.COMMAND, robot_id, n, 0,
                      msg.seq & 0xFFFFFFFFFFFFFFFF, stamp_ns)
    arrays = np.frombuffer(buf, dtype="<f8", offset=HEADER_SIZE).reshape(_CMD_ARRAYS, n)
    arrays[0] = msg.joint_position
    arrays[1] = msg.torque
    return bytes(buf)


def pack_header(buf: bytearray, mtype: MessageType, robot_id: int, n: int, seq: int, stamp_ns: int) -> None:
    """Write the common 32-byte header at the start of ``buf`` (for other message types)."""
    _HEADER.pack_into(buf, 0, MAGIC, SCHEMA_VERSION, mtype, robot_id, n, 0,
                      seq & 0xFFFFFFFFFFFFFFFF, stamp_ns)


def read_header(data: bytes | bytearray | memoryview, expected: MessageType, *, n: int | None = None,
                robot_id: int | None = None, min_n: int = 1) -> tuple[int, int, int, int]:
    """Validate the common header; returns ``(robot_id, n, seq, stamp_ns)``.

    Args:
        data: The received bytes.
        expected: The message type the receiver expects.
        n: Expected dimension (None: any in ``min_n..MAX_JOINTS``).
        robot_id: Expected robot id (None: any).
        min_n: Smallest admissible dimension (0 for messages without joint vectors).

    Raises:
        DecodeError: truncated, bad_magic, bad_version, bad_type, bad_robot, bad_dimension.
    """
    return _header(data, expected, n, robot_id, min_n)


def _header(data: bytes | bytearray | memoryview, expected: MessageType, n_expected: int | None,
            robot_id: int | None, min_n: int = 1) -> tuple[int, int, int, int]:
    if len(data) < HEADER_SIZE:
        raise DecodeError("truncated", f"{len(data)} bytes, header needs {HEADER_SIZE}")
    magic, version, mtype, rid, n, _reserved, seq, stamp = _HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise DecodeError("bad_magic", f"expected {MAGIC!r}, got {magic!r}")
    if version != SCHEMA_VERSION:
        raise DecodeError("bad_version", f"expected schema {SCHEMA_VERSION}, got {version}")
    if mtype != expected:
        raise DecodeError("bad_type", f"expected type {int(expected)}, got {mtype}")
    if robot_id is not None and rid != robot_id:
        raise DecodeError("bad_robot", f"expected robot id {robot_id}, got {rid}")
    if not min_n <= n <= MAX_JOINTS or (n_expected is not None and n != n_expected):
        want = n_expected if n_expected is not None else f"{min_n}..{MAX_JOINTS}"
        raise DecodeError("bad_dimension", f"expected {want} joints, got {n}")
    return rid, n, seq, stamp


_MON_ENUMS: tuple[tuple[str, type[IntEnum]], ...] = (
    ("session_state", SessionState), ("quality", ConnectionQuality), ("safety_state", SafetyState),
    ("drive_state", DriveState), ("operation_mode", OperationMode), ("control_mode", ControlMode),
    ("command_mode", ClientCommandMode),
)
_LOOKUP: dict[type[IntEnum], dict[int, IntEnum]] = {cls: {int(m): m for m in cls} for _n, cls in _MON_ENUMS}


def _table(cls: type[IntEnum]) -> tuple[IntEnum, ...]:
    """Members of ``cls`` indexed by value (every monitoring enumeration counts from 0 without gaps)."""
    members = sorted(cls, key=int)
    if [int(m) for m in members] != list(range(len(members))):  # pragma: no cover - fixed enums
        raise PhriError(f"{cls.__name__}: values must be 0..{len(members) - 1}")
    return tuple(members)


_SESSION, _QUALITY, _SAFETY, _DRIVE, _OPMODE, _CTRLMODE, _CMDMODE = (_table(cls) for _n, cls in _MON_ENUMS)


def _enum(cls: type[IntEnum], value: int, name: str) -> IntEnum:
    member = _LOOKUP[cls].get(value) if cls in _LOOKUP else None
    if member is not None:
        return member
    try:
        return cls(value)
    except ValueError:
        raise DecodeError("bad_enum", f"{name}: {value} is not a valid {cls.__name__}") from None


def _check_monitoring(data: bytes | bytearray | memoryview, n: int | None,
                      robot_id: int | None) -> tuple[int, int, int, tuple[IntEnum, ...], float, float]:
    """Validate everything but the joint vectors; returns n, seq, stamp, enums, sample time, tracking."""
    _rid, nj, seq, stamp = _header(data, MessageType.MONITORING, n, robot_id)
    if len(data) != monitoring_size(nj):
        raise DecodeError(
            "bad_length", f"expected {monitoring_size(nj)} bytes for {nj} joints, got {len(data)}"
        )
    sample_time, tracking, *codes = _MON_FIXED.unpack_from(data, HEADER_SIZE)
    if not (math.isfinite(sample_time) and 0.0 < sample_time <= 1.0):
        raise DecodeError("bad_value", f"sample_time must be in (0, 1] s, got {sample_time}")
    if not (math.isfinite(tracking) and 0.0 <= tracking <= 1.0):
        raise DecodeError("bad_value", f"tracking_performance must be in [0, 1], got {tracking}")
    if stamp < 0:
        raise DecodeError("bad_value", f"time stamp must be >= 0, got {stamp}")
    enums = tuple(_enum(cls, code, name) for (name, cls), code in zip(_MON_ENUMS, codes, strict=False))
    return nj, seq, stamp, enums, sample_time, tracking


def decode_monitoring(data: bytes | bytearray | memoryview, *, n: int | None = None,
                      robot_id: int | None = None) -> MonitoringMessage:
    """Decode and validate a monitoring message (into new arrays; see `MonitoringDecoder`).

    Args:
        data: The received bytes.
        n: Expected number of joints (None: any 1..MAX_JOINTS).
        robot_id: Expected robot id (None: any).

    Raises:
        DecodeError: With the reason (truncated, bad_length, bad_magic, bad_version, bad_type,
            bad_robot, bad_dimension, bad_enum, non_finite, bad_value).
    """
    nj, seq, stamp, enums, sample_time, tracking = _check_monitoring(data, n, robot_id)
    arrays = np.frombuffer(data, dtype="<f8", offset=HEADER_SIZE + _MON_FIXED.size).reshape(_MON_ARRAYS, nj)
    if not np.isfinite(arrays).all():
        raise DecodeError("non_finite", "joint vectors contain NaN or inf")
    a = arrays.astype(np.float64)  # one copy, native byte order, writable
    return _monitoring(seq, stamp, enums, sample_time, tracking, a)


def _monitoring(seq: int, stamp: int, enums: tuple[IntEnum, ...], sample_time: float, tracking: float,
                a: FloatArray) -> MonitoringMessage:
    return MonitoringMessage(
        seq=seq, time_sec=stamp // 1_000_000_000, time_nsec=stamp % 1_000_000_000,
        sample_time=sample_time,
        session_state=SessionState(enums[0]), quality=ConnectionQuality(enums[1]),
        safety_state=SafetyState(enums[2]), drive_state=DriveState(enums[3]),
        operation_mode=OperationMode(enums[4]), control_mode=ControlMode(enums[5]),
        command_mode=ClientCommandMode(enums[6]), tracking_performance=tracking,
        measured_position=a[0], measured_torque=a[1], commanded_position=a[2],
        commanded_torque=a[3], external_torque=a[4], ipo_position=a[5],
    )


class MonitoringDecoder:
    """Decodes monitoring messages of ``n`` joints into one reused message (no per-cycle allocation).

    The returned message and its arrays are overwritten by the next successful `decode` (a
    rejected message leaves them untouched); copy what must outlive a cycle. Validation is the
    same as `decode_monitoring`.

    Args:
        n: Number of joints.
        robot_id: Expected robot id (None: any).
    """

    def __init__(self, n: int, robot_id: int | None = None) -> None:
        self.n = n
        self.robot_id = robot_id
        self._arrays = np.zeros((_MON_ARRAYS, n))
        self._flat = self._arrays.reshape(-1)
        self._count = _MON_ARRAYS * n
        self._finite = np.zeros(self._count, dtype=bool)
        self._size = monitoring_size(n)
        z = self._arrays
        self.msg = MonitoringMessage(
            seq=0, time_sec=0, time_nsec=0, sample_time=1e-3, session_state=SessionState.IDLE,
            quality=ConnectionQuality.POOR, safety_state=SafetyState.NORMAL, drive_state=DriveState.OFF,
            operation_mode=OperationMode.AUT, control_mode=ControlMode.JOINT_IMPEDANCE,
            command_mode=ClientCommandMode.NO_COMMAND, tracking_performance=0.0,
            measured_position=z[0], measured_torque=z[1], commanded_position=z[2], commanded_torque=z[3],
            external_torque=z[4], ipo_position=z[5],
        )

    def decode(self, data: bytes | bytearray | memoryview) -> MonitoringMessage:
        """Decode and validate ``data`` into the reused message.

        A well-formed message is checked in one pass (one unpack of the header and the fixed
        fields, enumerations by table); anything else takes the general path, which names the
        reason.

        Raises:
            DecodeError: As `decode_monitoring`.
        """
        if len(data) != self._size:
            _check_monitoring(data, self.n, self.robot_id)  # raises with the reason
        (magic, version, mtype, rid, nj, _res, seq, stamp, sample_time, tracking,
         c0, c1, c2, c3, c4, c5, c6, _pad) = _MON_HEAD.unpack_from(data, 0)
        if (magic != MAGIC or version != SCHEMA_VERSION or mtype != MessageType.MONITORING or nj != self.n
                or (self.robot_id is not None and rid != self.robot_id)
                or not (0.0 < sample_time <= 1.0 and 0.0 <= tracking <= 1.0 and stamp >= 0)):
            _check_monitoring(data, self.n, self.robot_id)  # raises with the reason
        try:
            enums = (_SESSION[c0], _QUALITY[c1], _SAFETY[c2], _DRIVE[c3], _OPMODE[c4], _CTRLMODE[c5],
                     _CMDMODE[c6])
        except IndexError:
            _check_monitoring(data, self.n, self.robot_id)  # raises bad_enum
            raise  # pragma: no cover - the general path raised
        raw = np.frombuffer(data, dtype="<f8", count=self._count, offset=_MON_BODY)
        if not _all(np.isfinite(raw, out=self._finite)):
            raise DecodeError("non_finite", "joint vectors contain NaN or inf")
        a = self._arrays
        np.copyto(self._flat, raw)
        m = self.msg
        m.seq, m.time_sec, m.time_nsec = seq, stamp // 1_000_000_000, stamp % 1_000_000_000
        m.sample_time, m.tracking_performance = sample_time, tracking
        (m.session_state, m.quality, m.safety_state, m.drive_state, m.operation_mode, m.control_mode,
         m.command_mode) = enums
        m.measured_position, m.measured_torque, m.commanded_position = a[0], a[1], a[2]
        m.commanded_torque, m.external_torque, m.ipo_position = a[3], a[4], a[5]
        return m


class CommandEncoder:
    """Encodes commands of ``n`` joints into one reused buffer (no per-cycle allocation).

    The returned buffer is overwritten by the next `encode`; publish it (Zenoh copies it) before.

    Args:
        n: Number of joints.
        robot_id: Robot id of the header.
    """

    def __init__(self, n: int, robot_id: int) -> None:
        self.n = n
        self.robot_id = robot_id
        self.buf = bytearray(command_size(n))
        self._arrays = np.frombuffer(self.buf, dtype="<f8", offset=HEADER_SIZE).reshape(_CMD_ARRAYS, n)

    def encode(self, seq: int, joint_position: FloatArray, torque: FloatArray,
               stamp_ns: int = 0) -> bytearray:
        """Encode one command (arrays shape (n,)); returns the reused buffer.

        Raises:
            DecodeError: ``bad_dimension`` if an array's shape is not (n,).
        """
        if joint_position.shape != (self.n,) or torque.shape != (self.n,):
            raise DecodeError("bad_dimension", f"expected ({self.n},) arrays, got {joint_position.shape} "
                                               f"and {torque.shape}")
        _HEADER.pack_into(self.buf, 0, MAGIC, SCHEMA_VERSION, MessageType.COMMAND, self.robot_id, self.n, 0,
                          seq & 0xFFFFFFFFFFFFFFFF, stamp_ns)
        self._arrays[0] = joint_position
        self._arrays[1] = torque
        return self.buf


def decode_command(data: bytes | bytearray | memoryview, *, n: int | None = None,
                   robot_id: int | None = None) -> tuple[CommandMessage, int]:
    """Decode and validate a command; returns the message and the sender's stamp [ns].

    Non-finite values are rejected here; range checks against the robot's limits are the
    receiver's job (it knows the limits).

    Raises:
        DecodeError: As `decode_monitoring`.
    """
    _rid, nj, seq, stamp = _header(data, MessageType.COMMAND, n, robot_id)
    if len(data) != command_size(nj):
        raise DecodeError(
            "bad_length", f"expected {command_size(nj)} bytes for {nj} joints, got {len(data)}"
        )
    arrays = np.frombuffer(data, dtype="<f8", offset=HEADER_SIZE).reshape(_CMD_ARRAYS, nj)
    if not np.isfinite(arrays).all():
        raise DecodeError("non_finite", "joint vectors contain NaN or inf")
    a = arrays.astype(np.float64)
    return CommandMessage(seq=seq, joint_position=a[0], torque=a[1]), stamp


class MonitoringEncoder:
    """Encodes monitoring messages of ``n`` joints into one reused buffer (no per-cycle allocation).

    The returned buffer is overwritten by the next `encode`; publish it (Zenoh copies it) before.

    Args:
        n: Number of joints.
        robot_id: Robot id of the header.
    """

    def __init__(self, n: int, robot_id: int) -> None:
        self.n = n
        self.robot_id = robot_id
        self.buf = bytearray(monitoring_size(n))
        self._arrays = np.frombuffer(self.buf, dtype="<f8", offset=HEADER_SIZE + _MON_FIXED.size).reshape(
            _MON_ARRAYS, n)

    def encode(self, msg: MonitoringMessage) -> bytearray:
        """Encode ``msg`` (joint vectors shape (n,)); returns the reused buffer.

        Raises:
            DecodeError: ``bad_dimension`` if a joint vector's shape is not (n,).
        """
        if msg.measured_position.shape != (self.n,):
            raise DecodeError("bad_dimension", f"expected ({self.n},) joint vectors, got "
                                               f"{msg.measured_position.shape}")
        stamp = int(msg.time_sec) * 1_000_000_000 + int(msg.time_nsec)
        _HEADER.pack_into(self.buf, 0, MAGIC, SCHEMA_VERSION, MessageType.MONITORING, self.robot_id, self.n,
                          0, msg.seq & 0xFFFFFFFFFFFFFFFF, stamp)
        _MON_FIXED.pack_into(
            self.buf, HEADER_SIZE, msg.sample_time, msg.tracking_performance, int(msg.session_state),
            int(msg.quality), int(msg.safety_state), int(msg.drive_state), int(msg.operation_mode),
            int(msg.control_mode), int(msg.command_mode), 0,
        )
        a = self._arrays
        a[0], a[1], a[2] = msg.measured_position, msg.measured_torque, msg.commanded_position
        a[3], a[4], a[5] = msg.commanded_torque, msg.external_torque, msg.ipo_position
        return self.buf


class CommandDecoder:
    """Decodes commands of ``n`` joints into one reused message (no per-cycle allocation).

    The returned message and its arrays are overwritten by the next successful `decode`.
    Validation is the same as `decode_command`.

    Args:
        n: Number of joints.
        robot_id: Expected robot id (None: any).
    """

    def __init__(self, n: int, robot_id: int | None = None) -> None:
        self.n = n
        self.robot_id = robot_id
        self._arrays = np.zeros((_CMD_ARRAYS, n))
        self._flat = self._arrays.reshape(-1)
        self._count = _CMD_ARRAYS * n
        self._finite = np.zeros(self._count, dtype=bool)
        self._size = command_size(n)
        self.msg = CommandMessage(seq=0, joint_position=self._arrays[0], torque=self._arrays[1])
        self.stamp_ns = 0
        """Sender's stamp of the last decoded command [ns]."""

    def decode(self, data: bytes | bytearray | memoryview) -> CommandMessage:
        """Decode and validate ``data`` into the reused message.

        Raises:
            DecodeError: As `decode_command`.
        """
        if len(data) == self._size:
            magic, version, mtype, rid, nj, _res, seq, stamp = _HEADER.unpack_from(data, 0)
            if (magic != MAGIC or version != SCHEMA_VERSION or mtype != MessageType.COMMAND or nj != self.n
                    or (self.robot_id is not None and rid != self.robot_id)):
                _header(data, MessageType.COMMAND, self.n, self.robot_id)  # raises with the reason
        else:
            _rid, nj, seq, stamp = _header(data, MessageType.COMMAND, self.n, self.robot_id)
            raise DecodeError(
                "bad_length", f"expected {command_size(nj)} bytes for {nj} joints, got {len(data)}"
            )
        raw = np.frombuffer(data, dtype="<f8", count=self._count, offset=HEADER_SIZE)
        if not _all(np.isfinite(raw, out=self._finite)):
            raise DecodeError("non_finite", "joint vectors contain NaN or inf")
        np.copyto(self._flat, raw)
        m = self.msg
        m.seq, m.joint_position, m.torque = seq, self._arrays[0], self._arrays[1]
        self.stamp_ns = stamp
        return m
