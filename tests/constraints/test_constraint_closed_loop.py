"""Closed loop on the iiwa kinematics: a joint-space motion pushed into a constraint is kept out.

A desired joint acceleration (a PD towards a target beyond the limit) is projected onto the
one-row box ``c̈_min ≤ J_c q̈ + J̇_c q̇ ≤ c̈_max`` and integrated with a zero-order hold, like the
1 kHz controller would. The box is exact to first order in δt; the nonlinearity of ``c(q)``
leaves a violation of order ``‖q̇‖² δt²``, far below a millimetre.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pydantic import TypeAdapter

from service.constraints.base import Constraint
from service.constraints.factory import ConstraintConfig, build_constraint
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray

ADAPTER: TypeAdapter[ConstraintConfig] = TypeAdapter(ConstraintConfig)
DT = 1e-3
Q0 = np.radians([0.0, 30.0, 0.0, -80.0, 0.0, 60.0, 0.0])


def _run(model: RobotModel, con: Constraint, q_target: FloatArray, steps: int) -> tuple[FloatArray, float]:
    q, dq = Q0.copy(), np.zeros(7)
    cs = np.zeros(steps)
    worst_acc = 0.0
    for k in range(steps):
        snap = model.update(q, dq, k * DT)
        r = con.compute(snap, DT)
        ddq = 25.0 * (q_target - q) - 10.0 * dq  # aggressive: pushes through the limit
        a = r.J[0]
        ddc = float(a @ ddq) + r.dJdq[0]
        target = min(max(ddc, r.ddc_min[0]), r.ddc_max[0])
        if target != ddc:
            ddq = ddq + a * (target - ddc) / float(a @ a)
        worst_acc = max(worst_acc, abs(target))
        q = q + dq * DT + 0.5 * ddq * DT * DT
        dq = dq + ddq * DT
        cs[k] = r.c[0]
    return cs, worst_acc


def _build(model: RobotModel, cfg: dict[str, Any]) -> Constraint:
    return build_constraint(ADAPTER.validate_python(cfg), model)


@pytest.mark.parametrize(("kappa", "tol"), [(1.0, 2e-4), (0.9, 1e-9)])
def test_tcp_floor_holds(model: RobotModel, kappa: float, tol: float) -> None:
    z0 = model.update(Q0, np.zeros(7)).frame("tcp").p[2]
    floor = float(z0) - 0.1
    con = _build(model, {"kind": "cartesian_wall", "name": "floor", "frame": "tcp", "axis": "z",
                         "min": floor, "velocity_max": 0.3, "acceleration_max": 2.0,
                         "braking_fraction": kappa})
    target = Q0 + np.radians([0.0, 25.0, 0.0, -25.0, 0.0, 0.0, 0.0])  # tcp far below the floor
    cs, acc = _run(model, con, target, 2500)
    over = floor - cs.min()
    print(f"\ntcp floor (braking fraction {kappa}): deepest violation {over:.2e} m, max |c̈| {acc:.2f} m/s²")
    assert over < tol
    assert cs[-1] - floor < 1e-3  # resting on the floor
    assert acc <= 2.0 + 1e-9


def test_cone_holds(model: RobotModel) -> None:
    con = _build(model, {"kind": "rotational_cone", "name": "cone", "frame": "tcp", "axis": "z",
                         "reference": [1.0, 0.0, -1.0], "max": {"deg": 40},
                         "velocity_max": 1.0, "acceleration_max": 5.0})
    target = Q0 + np.radians([0.0, 0.0, 0.0, 0.0, 0.0, 60.0, 0.0])  # tilts the tool out of the cone
    cs, acc = _run(model, con, target, 2500)
    over = float(np.degrees(cs.max())) - 40.0
    print(f"\ncone: worst excess {over:.2e}°, max |θ̈| {acc:.2f} rad/s², start {np.degrees(cs[0]):.1f}°")
    assert cs[0] == pytest.approx(np.radians(35.0))
    assert over < 1e-3
    assert np.degrees(cs[-1]) > 39.0  # pressed against the cone


@pytest.mark.parametrize("radius", [0.0, 0.05])
def test_obstacle_sphere_holds(model: RobotModel, radius: float) -> None:
    p0 = model.update(Q0, np.zeros(7)).frame("tcp").p.copy()
    target = Q0 + np.radians([0.0, 25.0, 0.0, -25.0, 0.0, 0.0, 0.0])
    p1 = model.update(target, np.zeros(7)).frame("tcp").p.copy()
    center = 0.5 * (p0 + p1)  # right in the way
    tool = {"kind": "sphere", "name": "tool", "frame": "tcp", "radius": radius}
    ball = {"kind": "sphere", "name": "ball", "center": center.tolist(), "radius": 0.03}
    con = _build(model, {
        "kind": "obstacle", "safe_distance": 0.03, "approach_velocity_max": 0.3, "braking": 2.0,
        "geometry": {"bodies": [tool], "obstacles": [ball]},
    })
    cs, _ = _run(model, con, target, 2500)
    closest = -cs.max()
    print(f"\nobstacle (body radius {radius}): closest distance {closest:.5f} m (safe 0.03)")
    assert closest > 0.03 - 1e-4
    assert closest < 0.035  # it did come close
