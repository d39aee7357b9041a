"""Lockstep pairing of the geometry process: no critical points from robot states of different
robot times (after an outage), the `UNPAIRED` message, and the rows once the robots are in step."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from geometry_paths import ROOT

from drivers.fri.wire import DecodeError
from geometry.messages import UNPAIRED, CriticalPointsEncoder, decode_critical_points
from geometry.node import GeometryNode
from service.config.cell import load_cell


class _Publisher:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.sent.append(payload)


def _node() -> tuple[GeometryNode, dict[str, _Publisher]]:
    node = GeometryNode(load_cell(ROOT / "configs/cells/two_iiwa.yaml"), mode="lockstep")
    pubs = {}
    for name, rs in node.robots.items():
        rs.publisher = pubs[name] = _Publisher()
    return node, pubs


def _state(node: GeometryNode, name: str, seq: int, q: Any) -> None:
    rs = node.robots[name]
    rs.q, rs.seq, rs.t, rs.fresh = np.asarray(q, dtype=float), seq, seq * rs.setup.dt, True


def test_robots_out_of_step_get_no_points_until_they_are_level() -> None:
    node, pubs = _node()
    q1 = np.deg2rad([0, 20, 0, -90, 0, 90, 0])
    q2 = q1.copy()
    q1[0] = 0.9  # robot 1's arm turned towards robot 2: rows in range
    # robot 2's clock 3 cycles ahead (it ran on while the geometry process was down)
    _state(node, "r1", 100, q1)
    _state(node, "r2", 103, q2)
    node._lockstep_cycle()
    assert len(pubs["r2"].sent) == 0  # the robot ahead waits
    m = decode_critical_points(pubs["r1"].sent[-1], m=len(node.scene.pair_names("r1")))
    assert m.unpaired and m.seq == 100 and not m.rows.any()
    assert node.cycles == 0 and node.unpaired == 1
    # robot 1 steps on; level at 103: both answered with critical points
    for seq in (101, 102):
        _state(node, "r1", seq, q1)
        node._lockstep_cycle()
        assert decode_critical_points(pubs["r1"].sent[-1]).unpaired
    _state(node, "r1", 103, q1)
    node._lockstep_cycle()
    m1 = decode_critical_points(pubs["r1"].sent[-1])
    m2 = decode_critical_points(pubs["r2"].sent[-1])
    assert not m1.unpaired and not m2.unpaired
    assert m1.seq == 103 and m2.seq == 103 and m1.rows[:, 0].sum() > 0
    assert node.cycles == 1 and node.unpaired == 3
    # in step: a cycle only once both have a new state
    _state(node, "r1", 104, q1)
    node._lockstep_cycle()
    assert node.cycles == 1
    _state(node, "r2", 104, q2)
    node._lockstep_cycle()
    assert node.cycles == 2 and not decode_critical_points(pubs["r1"].sent[-1]).unpaired


def test_unpaired_flag_round_trip_and_unknown_flags_rejected() -> None:
    enc = CriticalPointsEncoder(1, 2)
    enc.rows[:] = 1.0
    kw: dict[str, Any] = {"seq": 5, "stamp_ns": 1, "cycle": 2, "t_state": 0.005, "time_shift": 0.0,
                          "compute_us": 0.0, "near": 0, "rejected": 0}
    m = decode_critical_points(enc.finish(**kw, flags=UNPAIRED))
    assert m.unpaired and m.flags == UNPAIRED and not m.rows.any()
    enc.rows[:] = 1.0
    assert not decode_critical_points(enc.finish(**kw)).unpaired
    with pytest.raises(DecodeError, match="unknown flags"):
        decode_critical_points(enc.finish(**kw, flags=2))
