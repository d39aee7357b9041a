"""Scripted holding hand: a spring-damper wrench from a body point to an anchor."""

from __future__ import annotations

import numpy as np
import pytest
from mjfri_helpers import Q_TEST, commanding_robot, rel_err, run_torque
from pydantic import ValidationError

from drivers.mujoco_fri import SimConfig
from service.config.robot import RobotConfig
from service.model.robot_model import RobotModel

TAU = np.array([0.0, 8.0, 0.0, 6.0, 0.0, 2.0, 0.0])
"""A torque overlay that deflects the arm from its joint impedance's set point [Nm]."""


def _flange_travel(robot_cfg: RobotConfig, spring: dict[str, object] | None) -> tuple[float, object]:
    wrenches = [] if spring is None else [
        {"name": "hand", "body": "flange", "t0": 0.11, "t1": 1.0, "ramp": 0.02, "spring": spring}]
    sim = SimConfig(joint_impedance={"stiffness": 200.0, "damping": 20.0}, wrenches=wrenches)
    robot = commanding_robot(robot_cfg, sim, Q_TEST[0])
    rm = RobotModel(robot_cfg)
    p0 = rm.update(robot.truth().q, np.zeros(7)).frame("flange").p.copy()
    run_torque(robot, TAU, 500, q=Q_TEST[0])  # commanding from t = 0.105 s (after the FRI start-up)
    truth = robot.truth()
    p = rm.update(truth.q, np.zeros(7)).frame("flange").p
    if spring is not None:  # the point of application (MuJoCo's flange body origin)
        p0, p = robot._wrenches._anchor[0], truth.wrenches[0].point
    return float(np.linalg.norm(p - p0)), (robot, rm, truth)


def test_spring_holds_the_point_where_it_was(robot_cfg: RobotConfig) -> None:
    free, _ = _flange_travel(robot_cfg, None)
    k, d = 20000.0, 400.0
    held, (robot, rm, truth) = _flange_travel(robot_cfg, {"stiffness": k, "damping": d})
    print(f"flange travel in 0.5 s: free {free:.4f} m, held {held:.5f} m")
    assert free > 0.01
    assert held < 0.1 * free
    # the reported force is k (a - p) - d ṗ at the held point (anchor: where it was at t0)
    assert len(truth.wrenches) == 1
    f = truth.wrenches[0].force
    snap = rm.update(truth.q, truth.dq)
    fs = snap.frame("flange")
    anchor, point = robot._wrenches._anchor[0], truth.wrenches[0].point
    v = fs.v[:3] + np.cross(fs.v[3:], point - fs.p)
    f_ref = k * (anchor - point) - d * v
    assert rel_err(f, f_ref) < 0.05
    assert np.linalg.norm(f) > 5.0  # it balances the overlay torque
    # the ground-truth external torque is Jᵀ F of that force
    J = fs.J[:3] - np.cross(point - fs.p, fs.J[3:].T).T  # Jacobian of the point (lever arm)
    assert rel_err(truth.tau_ext_true, J.T @ f) < 1e-3


def test_spring_to_a_fixed_anchor_and_release(robot_cfg: RobotConfig) -> None:
    probe = commanding_robot(robot_cfg, SimConfig(wrenches=[{"body": "flange", "t0": 0.0}]), Q_TEST[0])
    p0 = probe.truth().wrenches[0].point
    anchor = p0 + np.array([0.0, 0.02, 0.0])
    sim = SimConfig(wrenches=[{"body": "flange", "t0": 0.11, "t1": 0.5, "ramp": 0.05,
                               "spring": {"stiffness": 3000.0, "damping": 150.0,
                                          "anchor": anchor.tolist()}}])
    robot = commanding_robot(robot_cfg, sim, Q_TEST[0])
    run_torque(robot, np.zeros(7), 20, q=Q_TEST[0])
    assert robot.truth().wrenches[0].force[1] > 5.0  # pulls the free arm towards the anchor
    run_torque(robot, np.zeros(7), 230, q=Q_TEST[0])
    p = robot.truth().wrenches[0].point
    assert np.linalg.norm(p - anchor) < 0.003  # 20 mm away at the start
    run_torque(robot, np.zeros(7), 200, q=Q_TEST[0])
    assert robot.truth().wrenches == ()
    assert robot._wrenches._spring_f[0].tolist() == [0.0, 0.0, 0.0]
    assert np.max(np.abs(robot.truth().tau_ext_true)) == 0.0


def test_spring_config_rejects_bad_values() -> None:
    for spring in ({"stiffness": 0.0}, {"stiffness": 100.0, "damping": -1.0},
                   {"stiffness": 100.0, "anchor": [0.0, 1.0]}, {"stiffness": 100.0, "grip": 1.0}):
        with pytest.raises(ValidationError, match="spring"):
            SimConfig.model_validate({"wrenches": [{"body": "flange", "spring": spring}]})
