import struct
from pathlib import Path

import numpy as np
import pytest

from drivers.fri.protocol import ConnectionQuality, SessionState
from drivers.fri.wire import HEADER_SIZE, DecodeError, DecodeStats
from service.nodes.diag import COUNTERS, DIAG_LAYOUT, TIMES, DiagEncoder, DiagFlags, decode_diag, diag_size

ROBOT = Path(__file__).resolve().parents[2] / "configs" / "robots" / "iiwa14" / "robot.yaml"


def _encoded(n=7, n_tasks=3, n_rows=14, seed=0):
    rng = np.random.default_rng(seed)
    enc = DiagEncoder(5, n, n_tasks, n_rows)
    ref = {k: rng.normal(size=n) for k in ("q", "dq", "tau", "tau_ext")}
    for k, v in ref.items():
        getattr(enc, k)[:] = v
    ref["scaling"] = rng.uniform(size=n_tasks)
    ref["task_error"] = rng.uniform(size=n_tasks)
    ref["active"] = (rng.uniform(size=n_rows) > 0.5).astype(float)
    ref["waypoint"] = rng.integers(-1, 50, size=n_tasks).astype(float)
    ref["mode"] = rng.integers(-1, 4, size=n_tasks).astype(float)
    ref["target"] = rng.normal(size=(n_tasks, 3))
    enc.scaling[:] = ref["scaling"]
    enc.task_error[:] = ref["task_error"]
    enc.waypoint[:] = ref["waypoint"]
    enc.mode[:] = ref["mode"]
    enc.target[:] = ref["target"]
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
    assert m.scaling.shape == (0,) and m.active.shape == (0,) and m.target.shape == (0, 3)


def test_layout_byte_is_checked():
    data, *_ = _encoded()
    layout_at = HEADER_SIZE + 7
    assert data[layout_at] == DIAG_LAYOUT == 2
    for old in (0, 1, 3):  # 0: layout 1 (reserved byte), anything else unknown
        with pytest.raises(DecodeError) as exc:
            decode_diag(data[:layout_at] + bytes([old]) + data[layout_at + 1:])
        assert exc.value.reason == "bad_version" and f"layout {DIAG_LAYOUT}, got {old}" in str(exc.value)


def test_layout_1_message_is_rejected():
    """A message of layout 1 (no task state fields) has the old length and a zero layout byte."""
    data, *_ = _encoded(n_tasks=3)
    old = data[:HEADER_SIZE + 7] + b"\0" + data[HEADER_SIZE + 8:len(data) - 14 - 5 * 8 * 3] + data[-14:]
    with pytest.raises(DecodeError, match="bad_version"):
        decode_diag(old)


def test_encoder_reads_timc_and_position_task_state():
    from pydantic import TypeAdapter

    from service.config.robot import load_robot_config
    from service.model.robot_model import RobotModel
    from service.tasks.factory import TaskConfig, build_task
    from service.tasks.timc import TimcMode

    model = RobotModel(load_robot_config(ROBOT))
    adapter: TypeAdapter = TypeAdapter(TaskConfig)
    pts = [[0.5, 0.0, 0.4], [0.52, 0.0, 0.4], [0.54, 0.0, 0.4]]
    cfgs = [
        {"kind": "timc", "name": "scan", "frame": "tcp", "path": {"kind": "points", "points": pts},
         "r_i": 0.02, "r_e": 0.03, "r_d": 0.005},
        {"kind": "cartesian_position", "name": "star", "frame": "tcp", "stiffness": 100.0, "damping": 20.0,
         "reference": {"kind": "waypoints", "points": pts, "tolerance": 0.001}},
        {"kind": "cartesian_position", "name": "hold", "frame": "tcp", "stiffness": 100.0, "damping": 20.0},
        {"kind": "joint_damping", "name": "damping", "damping": 5.0},
    ]
    tasks = [build_task(adapter.validate_python(c), model) for c in cfgs]
    enc = DiagEncoder(1, 7, 4, 0, tasks=tasks)
    q = np.radians([0.0, 30.0, 0.0, -80.0, 0.0, 60.0, 0.0])
    snap = model.update(q, np.zeros(7))
    for task in tasks:
        task.reset(snap, 0.0)
        task.compute(snap, 0.0)
    timc, star = tasks[:2]
    timc.index, star.reference.index = 1, 2  # as if the paths were followed that far
    m = decode_diag(bytes(enc.encode(seq=1, stamp_ns=0, session_state=4, quality=3, flags=1, iterations=0,
                                     counters=(0,) * len(COUNTERS), times=(0.0,) * len(TIMES))))
    tcp = snap.frames[model.resolve_frame("tcp")].p
    assert timc.mode in (TimcMode.INTERACTION, TimcMode.TRANSITION, TimcMode.TRAJECTORY)
    np.testing.assert_array_equal(m.waypoint, [1.0, 2.0, -1.0, -1.0])
    np.testing.assert_array_equal(m.mode, [float(int(timc.mode)), -1.0, -1.0, -1.0])
    np.testing.assert_array_equal(m.target[0], pts[1])
    np.testing.assert_array_equal(m.target[1], star.reference.x)
    np.testing.assert_allclose(m.target[2], tcp, atol=1e-12)  # hold: the position at reset
    np.testing.assert_array_equal(m.target[3], 0.0)
    with pytest.raises(ValueError, match="expected 4 tasks"):
        DiagEncoder(1, 7, 4, 0, tasks=tasks[:3])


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
