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
    CommandDecoder,
    CommandEncoder,
    DecodeError,
    DecodeStats,
    MonitoringDecoder,
    MonitoringEncoder,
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


def _same_monitoring(a, b):
    for f in MonitoringMessage.__slots__:
        x, y = getattr(a, f), getattr(b, f)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        else:
            assert x == y and type(x) is type(y), f


def test_reusing_codecs_equal_the_functions_and_reuse_their_buffers():
    enc, dec = MonitoringEncoder(7, 3), MonitoringDecoder(7, 3)
    for seed in range(3):
        msg = _monitoring(seed=seed)
        data = enc.encode(msg)
        assert bytes(data) == encode_monitoring(msg, 3)
        back = dec.decode(bytes(data))
        _same_monitoring(back, decode_monitoring(bytes(data), n=7, robot_id=3))
        assert back is dec.msg  # one message object, arrays overwritten in place
    assert enc.encode(_monitoring(seed=5)) is enc.buf
    cenc, cdec = CommandEncoder(7, 3), CommandDecoder(7, 3)
    cmd = CommandMessage(seq=2**50 + 1, joint_position=np.arange(7.0), torque=-np.arange(7.0))
    data = cenc.encode(cmd.seq, cmd.joint_position, cmd.torque, stamp_ns=77)
    assert bytes(data) == encode_command(cmd, 3, stamp_ns=77)
    back = cdec.decode(bytes(data))
    assert back.seq == cmd.seq and cdec.stamp_ns == 77
    np.testing.assert_array_equal(back.torque, cmd.torque)
    np.testing.assert_array_equal(back.joint_position, cmd.joint_position)


def test_reusing_decoders_reject_like_the_functions_and_keep_the_last_good_message():
    dec = MonitoringDecoder(7, 3)
    good = encode_monitoring(_monitoring(seed=1), 3)
    q = dec.decode(good).measured_position.copy()
    bad = _monitoring(seed=2)
    bad.measured_torque[4] = np.inf
    for data, reason in [(encode_monitoring(bad, 3), "non_finite"), (good[:-1], "bad_length"),
                         (encode_monitoring(_monitoring(n=6), 3), "bad_dimension"),
                         (encode_monitoring(_monitoring(), 4), "bad_robot")]:
        with pytest.raises(DecodeError) as info:
            dec.decode(data)
        assert info.value.reason == reason
    np.testing.assert_array_equal(dec.msg.measured_position, q)  # untouched by the rejections
    cdec = CommandDecoder(7, 3)
    nan = CommandMessage(seq=1, joint_position=np.zeros(7), torque=np.array([0, np.nan, 0, 0, 0, 0, 0.0]))
    with pytest.raises(DecodeError, match="non_finite"):
        cdec.decode(encode_command(nan, 3))
    with pytest.raises(DecodeError, match="bad_dimension"):
        CommandEncoder(7, 3).encode(1, np.zeros(6), np.zeros(7))
    with pytest.raises(DecodeError, match="bad_dimension"):
        MonitoringEncoder(6, 3).encode(_monitoring())


def _outcome(decode, data):
    """("ok", message) or (rejection reason, None)."""
    try:
        return "ok", decode(data)
    except DecodeError as err:
        return err.reason, None


def _mutations(good: bytes, float_offsets: range) -> list[bytes]:
    """Every byte set to 0x00, 0xFF and flipped; non-finite and out-of-range floats; truncations."""
    out = []
    for i in range(len(good)):
        for v in (0x00, 0xFF, good[i] ^ 0x55):
            b = bytearray(good)
            b[i] = v
            out.append(bytes(b))
    for off in float_offsets:
        for x in (np.nan, np.inf, -np.inf, -1.0, 2.0, 0.0):
            b = bytearray(good)
            struct.pack_into("<d", b, off, x)
            out.append(bytes(b))
    out += [good[:k] for k in (0, 5, HEADER_SIZE - 1, HEADER_SIZE, len(good) - 8, len(good) - 1)]
    out.append(good + b"\0")
    return out


def test_reusing_decoders_accept_and_reject_exactly_like_the_functions():
    good = encode_monitoring(_monitoring(), 3)
    floats = range(HEADER_SIZE, len(good), 8)  # sample time, tracking, then the joint vectors
    dec = MonitoringDecoder(7, 3)
    reasons = set()
    for data in _mutations(good, floats):
        want, ref = _outcome(lambda d: decode_monitoring(d, n=7, robot_id=3), data)
        got, msg = _outcome(dec.decode, data)
        assert got == want, (data, want, got)
        reasons.add(got)
        if ref is not None:
            _same_monitoring(ref, msg)
    assert {"ok", "truncated", "bad_length", "bad_magic", "bad_version", "bad_type", "bad_robot",
            "bad_dimension", "bad_enum", "bad_value", "non_finite"} <= reasons

    cmd = encode_command(CommandMessage(seq=9, joint_position=np.arange(7.0), torque=-np.arange(7.0)), 3, 4)
    cdec = CommandDecoder(7, 3)
    reasons = set()
    for data in _mutations(cmd, range(HEADER_SIZE, len(cmd), 8)):
        want, ref = _outcome(lambda d: decode_command(d, n=7, robot_id=3), data)
        got, c = _outcome(cdec.decode, data)
        assert got == want, (data, want, got)
        reasons.add(got)
        if ref is not None:
            ref_cmd, stamp = ref
            assert c.seq == ref_cmd.seq and cdec.stamp_ns == stamp
            np.testing.assert_array_equal(c.joint_position, ref_cmd.joint_position)
            np.testing.assert_array_equal(c.torque, ref_cmd.torque)
    assert {"ok", "truncated", "bad_length", "bad_magic", "bad_version", "bad_type", "bad_robot",
            "bad_dimension", "non_finite"} <= reasons
