import struct

import numpy as np
import pytest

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
from drivers.fri.wire import (
    HEADER_SIZE,
    DecodeError,
    DecodeStats,
    command_size,
    decode_command,
    decode_monitoring,
    encode_command,
    encode_monitoring,
    monitoring_size,
)


def _monitoring(n=7, seed=0):
    rng = np.random.default_rng(seed)
    return MonitoringMessage(
        seq=2**40 + 5, time_sec=12, time_nsec=345_000_000, sample_time=1e-3,
        session_state=SessionState.COMMANDING_ACTIVE, quality=ConnectionQuality.EXCELLENT,
        safety_state=SafetyState.NORMAL, drive_state=DriveState.ACTIVE,
        operation_mode=OperationMode.AUT, control_mode=ControlMode.JOINT_IMPEDANCE,
        command_mode=ClientCommandMode.TORQUE, tracking_performance=0.75,
        measured_position=rng.normal(size=n), measured_torque=rng.normal(size=n),
        commanded_position=rng.normal(size=n), commanded_torque=rng.normal(size=n),
        external_torque=rng.normal(size=n), ipo_position=rng.normal(size=n),
    )


def test_monitoring_roundtrip_is_exact():
    msg = _monitoring()
    data = encode_monitoring(msg, robot_id=3)
    assert len(data) == monitoring_size(7)
    back = decode_monitoring(data, n=7, robot_id=3)
    for field in MonitoringMessage.__slots__:
        a, b = getattr(msg, field), getattr(back, field)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
        else:
            assert a == b, field


def test_command_roundtrip_is_exact():
    cmd = CommandMessage(seq=99, joint_position=np.arange(7.0), torque=-np.arange(7.0))
    data = encode_command(cmd, robot_id=1, stamp_ns=123)
    assert len(data) == command_size(7)
    back, stamp = decode_command(data, n=7, robot_id=1)
    assert back.seq == 99 and stamp == 123
    np.testing.assert_array_equal(back.torque, cmd.torque)
    np.testing.assert_array_equal(back.joint_position, cmd.joint_position)


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda d: d[:10], "truncated"),
        (lambda d: d[:-1], "bad_length"),
        (lambda d: d + b"\0", "bad_length"),
        (lambda d: b"XXXX" + d[4:], "bad_magic"),
        (lambda d: d[:4] + struct.pack("<H", 2) + d[6:], "bad_version"),
        (lambda d: d[:6] + struct.pack("<H", 2) + d[8:], "bad_type"),
        (lambda d: d[:8] + struct.pack("<I", 4) + d[12:], "bad_robot"),
        (lambda d: d[:12] + struct.pack("<H", 6) + d[14:], "bad_dimension"),
    ],
)
def test_malformed_monitoring_rejected_with_reason(mutate, reason):
    data = encode_monitoring(_monitoring(), robot_id=3)
    stats = DecodeStats()
    with pytest.raises(DecodeError) as info:
        decode_monitoring(mutate(data), n=7, robot_id=3)
    assert info.value.reason == reason
    stats.reject(info.value)
    assert stats.rejected[reason] == 1


def test_non_finite_and_bad_enum_rejected():
    msg = _monitoring()
    msg.external_torque[2] = np.nan
    with pytest.raises(DecodeError, match="non_finite"):
        decode_monitoring(encode_monitoring(msg, 0))
    data = bytearray(encode_monitoring(_monitoring(), 0))
    data[HEADER_SIZE + 16] = 9  # session_state byte
    with pytest.raises(DecodeError, match="bad_enum"):
        decode_monitoring(bytes(data))
    cmd = CommandMessage(seq=1, joint_position=np.zeros(7), torque=np.array([0, 0, np.inf, 0, 0, 0, 0.0]))
    with pytest.raises(DecodeError, match="non_finite"):
        decode_command(encode_command(cmd, 0))


def test_random_bytes_never_crash():
    rng = np.random.default_rng(1)
    good = encode_monitoring(_monitoring(), 0)
    for k in range(2000):
        if k % 2:
            data = rng.bytes(int(rng.integers(0, 2 * len(good))))
        else:
            b = bytearray(good)
            for _ in range(int(rng.integers(1, 6))):
                b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
            data = bytes(b)
        try:
            decode_monitoring(data, n=7)
        except DecodeError:
            pass
