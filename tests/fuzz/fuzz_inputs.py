"""Valid messages of every bus type and hypothesis strategies that break them.

Each `Codec` knows a valid encoding, its decoder and where its float fields sit (every float on
the wire must be finite, so a NaN or inf written at any float offset must be rejected).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from hypothesis import strategies as st

from drivers.fri.protocol import (
    ClientCommandMode,
    CommandMessage,
    ConnectionQuality,
    ControlMode,
    DriveState,
    MonitoringMessage,
    OperationMode,
    SafetyState,
    SessionState,
)
from drivers.fri.wire import HEADER_SIZE, encode_command, encode_monitoring

N = 7
RID = 3

REASONS = {"truncated", "bad_length", "bad_magic", "bad_version", "bad_type", "bad_robot", "bad_dimension",
           "bad_enum", "non_finite", "bad_value"}
"""Every rejection reason a decoder may give."""


@dataclass(frozen=True)
class Codec:
    """One message type: a valid encoding, its decoder (strict and lenient) and its float fields.

    Attributes:
        name: Message type name.
        valid: A valid encoding.
        decode: Decoder with the receiver's expectations (n, robot id).
        decode_any: Decoder accepting any dimension and robot id.
        floats: Byte offsets of every float64 field of ``valid``.
    """

    name: str
    valid: bytes
    decode: Callable[[bytes], Any]
    decode_any: Callable[[bytes], Any]
    floats: tuple[int, ...]


def _monitoring() -> MonitoringMessage:
    rng = np.random.default_rng(0)
    return MonitoringMessage(
        seq=42, time_sec=1, time_nsec=5, sample_time=1e-3, session_state=SessionState.COMMANDING_ACTIVE,
        quality=ConnectionQuality.EXCELLENT, safety_state=SafetyState.NORMAL, drive_state=DriveState.ACTIVE,
        operation_mode=OperationMode.AUT, control_mode=ControlMode.JOINT_IMPEDANCE,
        command_mode=ClientCommandMode.TORQUE, tracking_performance=0.5,
        measured_position=rng.normal(size=N), measured_torque=rng.normal(size=N),
        commanded_position=rng.normal(size=N), commanded_torque=rng.normal(size=N),
        external_torque=rng.normal(size=N), ipo_position=rng.normal(size=N),
    )


def _truth() -> bytes:
    from drivers.fri.wire import MessageType, pack_header
    from drivers.mujoco_fri_node import _TRUTH_ARRAYS, _TRUTH_FIXED, truth_size

    buf = bytearray(truth_size(N))
    pack_header(buf, MessageType.TRUTH, RID, N, 7, 1_000_000)
    _TRUTH_FIXED.pack_into(buf, HEADER_SIZE, 0, 1, 4, 3, 0)
    off = HEADER_SIZE + _TRUTH_FIXED.size
    buf[off:] = np.arange(_TRUTH_ARRAYS * N, dtype="<f8").tobytes()
    return bytes(buf)


def _diag() -> bytes:
    from service.nodes.diag import DiagEncoder

    enc = DiagEncoder(RID, N, 2, 10)
    enc.q[:] = 0.1
    return bytes(enc.encode(seq=5, stamp_ns=9, session_state=4, quality=3, flags=1, iterations=2,
                            counters=(1, 2, 3, 4, 5, 6, 7), times=(0.1, 2.0, 3.0, 4.0, 5.0, 0.5)))


def codecs() -> list[Codec]:
    """Every message type on the bus."""
    from drivers.fri.wire import _MON_FIXED, decode_command, decode_monitoring
    from drivers.mujoco_fri_node import _TRUTH_FIXED, decode_truth
    from service.bus.heartbeat import HEARTBEAT_SIZE, decode_heartbeat, encode_heartbeat
    from service.nodes.diag import _FIXED, decode_diag

    mon = encode_monitoring(_monitoring(), RID)
    cmd = encode_command(CommandMessage(seq=42, joint_position=np.zeros(N), torque=np.ones(N)), RID, 1)
    diag = _diag()
    mon_floats = (HEADER_SIZE, HEADER_SIZE + 8,
                  *range(HEADER_SIZE + _MON_FIXED.size, len(mon), 8))
    diag_times = HEADER_SIZE + _FIXED.size - 6 * 8
    diag_floats = (*range(diag_times, HEADER_SIZE + _FIXED.size, 8),
                   *range(HEADER_SIZE + _FIXED.size, HEADER_SIZE + _FIXED.size + 8 * (4 * N + 4), 8))
    out = [
        Codec("monitoring", mon, lambda d: decode_monitoring(d, n=N, robot_id=RID), decode_monitoring,
              mon_floats),
        Codec("command", cmd, lambda d: decode_command(d, n=N, robot_id=RID), decode_command,
              tuple(range(HEADER_SIZE, len(cmd), 8))),
        Codec("diag", diag, lambda d: decode_diag(d, n=N, robot_id=RID), decode_diag, diag_floats),
        Codec("truth", _truth(), lambda d: decode_truth(d, n=N, robot_id=RID), decode_truth,
              tuple(range(HEADER_SIZE + _TRUTH_FIXED.size, len(_truth()), 8))),
        Codec("heartbeat", encode_heartbeat(RID, 3, 0.02, pid=1), decode_heartbeat, decode_heartbeat,
              (HEARTBEAT_SIZE - 8,)),
    ]
    out += _critical_points()
    return out


def _critical_points() -> list[Codec]:
    """The geometry process's critical-points message (3 rows, 2 valid)."""
    from geometry.messages import _FIXED, CriticalPointsEncoder, decode_critical_points
    from service.constraints.critical_point import CriticalPoint

    enc = CriticalPointsEncoder(RID, 3)
    cp = CriticalPoint(frame="tcp", distance=0.2, timestamp=1.0, robot_point=np.zeros(3),
                       obstacle_point=np.ones(3), obstacle_velocity=np.zeros(3))
    data = enc.encode([cp, None, cp], seq=4, stamp_ns=5, cycle=6, t_state=1.0, time_shift=0.0,
                      compute_us=10.0, near=2, rejected=0)
    floats = (HEADER_SIZE + 16, HEADER_SIZE + 24, *range(HEADER_SIZE + _FIXED.size, len(data), 8))
    return [Codec("critical_points", data, lambda d: decode_critical_points(d, m=3, robot_id=RID),
                  decode_critical_points, floats)]


BAD_FLOATS = (float("nan"), float("inf"), float("-inf"))


@st.composite
def mutated(draw: st.DrawFn, codec: Codec) -> tuple[bytes, str | None]:
    """A broken encoding of ``codec`` and the reason it must be rejected with (None: any reason,
    or none if the mutation happened to keep it valid)."""
    data = bytearray(codec.valid)
    kind = draw(st.sampled_from(["truncate", "extend", "version", "dimension", "magic", "type", "nonfinite",
                                 "bytes", "header_noise"]))
    if kind == "truncate":
        return bytes(data[:draw(st.integers(0, len(data) - 1))]), None
    if kind == "extend":
        return bytes(data) + draw(st.binary(min_size=1, max_size=64)), "bad_length"
    if kind == "version":
        struct.pack_into("<H", data, 4, draw(st.integers(0, 0xFFFF).filter(lambda v: v != 1)))
        return bytes(data), "bad_version"
    if kind == "dimension":
        cur = struct.unpack_from("<H", data, 12)[0]
        struct.pack_into("<H", data, 12, draw(st.integers(0, 0xFFFF).filter(lambda v: v != cur)))
        return bytes(data), None
    if kind == "magic":
        data[draw(st.integers(0, 3))] ^= draw(st.integers(1, 255))
        return bytes(data), "bad_magic"
    if kind == "type":
        cur = struct.unpack_from("<H", data, 6)[0]
        struct.pack_into("<H", data, 6, draw(st.integers(0, 0xFFFF).filter(lambda v: v != cur)))
        return bytes(data), "bad_type"
    if kind == "nonfinite" and codec.floats:
        off = draw(st.sampled_from(codec.floats))
        struct.pack_into("<d", data, off, draw(st.sampled_from(BAD_FLOATS)))
        return bytes(data), "non_finite_or_value"
    if kind == "header_noise":
        body = draw(st.binary(min_size=0, max_size=2 * len(data)))
        return bytes(data[:HEADER_SIZE]) + body, None
    # random bytes written over random positions
    for _ in range(draw(st.integers(1, 8))):
        i = draw(st.integers(0, len(data) - 1))
        data[i] = draw(st.integers(0, 255))
    return bytes(data), None
