import struct

import numpy as np
import pytest

from drivers.fri.protocol import ConnectionQuality, SessionState
from drivers.fri.wire import HEADER_SIZE, DecodeError, DecodeStats
from service.nodes.diag import COUNTERS, TIMES, DiagEncoder, DiagFlags, decode_diag, diag_size


def _encoded(n=7, n_tasks=3, n_rows=14, seed=0):
    rng = np.random.default_rng(seed)
    enc = DiagEncoder(5, n, n_tasks, n_rows)
    ref = {k: rng.normal(size=n) for k in ("q", "dq", "tau", "tau_ext")}
    for k, v in ref.items():
        getattr(enc, k)[:] = v
    ref["scaling"] = rng.uniform(size=n_tasks)
    ref["task_error"] = rng.uniform(size=n_tasks)
    ref["active"] = (rng.uniform(size=n_rows) > 0.5).astype(float)
    enc.scaling[:] = ref["scaling"]
    enc.task_error[:] = ref["task_error"]
    enc.active[:] = ref["active"]
    counters = tuple(range(10, 10 + len(COUNTERS)))
    times = tuple(float(x) for x in rng.uniform(size=len(TIMES)))
    flags = int(DiagFlags.COMMANDING | DiagFlags.STALE)
    data = bytes(enc.encode(seq=2**35 + 1, stamp_ns=123, session_state=int(SessionState.COMMANDING_ACTIVE),
                            quality=int(ConnectionQuality.GOOD), flags=flags,
                            iterations=4, counters=counters, times=times))
    return data, ref, counters, times


def test_round_trip_is_exact():
    data, ref, counters, times = _encoded()
    assert len(data) == diag_size(7, 3, 14)
    m = decode_diag(data, n=7, robot_id=5)
    assert m.seq == 2**35 + 1 and m.stamp_ns == 123 and m.robot_id == 5 and m.iterations == 4
    assert m.session_state == SessionState.COMMANDING_ACTIVE and m.quality == ConnectionQuality.GOOD
    assert m.flags == DiagFlags.COMMANDING | DiagFlags.STALE
    assert m.counters == dict(zip(COUNTERS, counters, strict=True))
    assert m.times == dict(zip(TIMES, times, strict=True))
    for k, v in ref.items():
        np.testing.assert_array_equal(getattr(m, k), v)


def test_no_tasks_no_rows():
    enc = DiagEncoder(1, 2, 0, 0)
    data = bytes(enc.encode(seq=0, stamp_ns=0, session_state=0, quality=0, flags=0, iterations=0,
                            counters=(0,) * len(COUNTERS), times=(0.0,) * len(TIMES)))
    m = decode_diag(data)
    assert m.scaling.shape == (0,) and m.active.shape == (0,)


def _nan_in_q(b):
    off = HEADER_SIZE + struct.calcsize("<HHBBBBI7I6d")
    return b[:off] + struct.pack("<d", float("nan")) + b[off + 8:]


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda b: b[:10], "truncated"),
        (lambda b: b[:HEADER_SIZE + 4], "truncated"),
        (lambda b: b[:-1], "bad_length"),
        (lambda b: b + b"\0", "bad_length"),
        (lambda b: b[:4] + struct.pack("<H", 2) + b[6:], "bad_version"),
        (lambda b: b[:6] + struct.pack("<H", 1) + b[8:], "bad_type"),
        (lambda b: b[:HEADER_SIZE] + struct.pack("<H", 999) + b[HEADER_SIZE + 2:], "bad_dimension"),
        (lambda b: b[:HEADER_SIZE + 4] + bytes([9]) + b[HEADER_SIZE + 5:], "bad_enum"),
        (_nan_in_q, "non_finite"),
    ],
)
def test_malformed_rejected_with_reason(mutate, reason):
    data, *_ = _encoded()
    stats = DecodeStats()
    with pytest.raises(DecodeError) as exc:
        decode_diag(mutate(data))
    stats.reject(exc.value)
    assert exc.value.reason == reason and stats.rejected[reason] == 1


def test_wrong_robot_and_dimension_rejected():
    data, *_ = _encoded()
    with pytest.raises(DecodeError, match="bad_robot"):
        decode_diag(data, robot_id=6)
    with pytest.raises(DecodeError, match="bad_dimension"):
        decode_diag(data, n=6)
