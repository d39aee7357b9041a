"""TORQUE command mode: gravity compensation, joint impedance, torque limits, external torque."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from mjfri_helpers import Q_TEST, commanding_robot, rel_err, run_torque, torque_cmd

from drivers.fri import SessionState
from drivers.mujoco_fri import SimConfig
from service.config.robot import RobotConfig
from service.model.robot_model import RobotModel


@pytest.mark.parametrize("q0", Q_TEST, ids=["q_a", "q_b", "q_c"])
def test_zero_torque_holds_the_arm_for_10_s(robot_cfg: RobotConfig, q0: np.ndarray) -> None:
    robot = commanding_robot(robot_cfg, SimConfig(), q0)
    start = robot.truth().q
    zero = np.zeros(robot.n)
    drift = 0.0
    for _ in range(10):
        run_torque(robot, zero, 1000)
        drift = max(drift, float(np.max(np.abs(robot.truth().q - start))))
    print(f"zero-torque drift over 10 s: {drift:.2e} rad")
    assert robot.monitoring().session_state == SessionState.COMMANDING_ACTIVE
    assert robot.counters["steps"] >= 10_000
    assert drift < 1e-4


def test_impedance_law_and_overlay_torque(robot_cfg: RobotConfig) -> None:
    """τ = g + τ_cmd + K (q_cmd - q) - D q̇ at rest: the static offset is τ_cmd / K, exactly."""
    K = np.array([800.0, 800.0, 400.0, 400.0, 200.0, 100.0, 100.0])
    D = [40.0, 40.0, 20.0, 20.0, 10.0, 5.0, 5.0]
    sim = SimConfig(joint_impedance={"stiffness": K.tolist(), "damping": D})
    q0 = Q_TEST[0]
    robot = commanding_robot(robot_cfg, sim, q0)
    tau = np.array([4.0, -4.0, 2.0, -2.0, 1.0, 0.5, -0.5])
    run_torque(robot, tau, 3000, q=q0)
    truth = robot.truth()
    np.testing.assert_allclose(truth.q - q0, tau / K, rtol=1e-4, atol=1e-8)
    g = RobotModel(robot_cfg).update(truth.q, np.zeros(7)).g
    np.testing.assert_allclose(truth.tau_motor, g + tau + K * (q0 - truth.q), atol=1e-6)


def test_total_torque_is_clamped_and_counted(robot_cfg: RobotConfig) -> None:
    robot = commanding_robot(robot_cfg, SimConfig(), Q_TEST[0])
    g = RobotModel(robot_cfg).update(robot.truth().q, np.zeros(7)).g
    i = int(np.argmax(np.abs(g)))
    tau = np.zeros(7)
    # A valid overlay that, on top of the gravity compensation, exceeds the joint's limit.
    tau[i] = np.sign(g[i]) * (robot.tau_max[i] - 0.5 * abs(g[i]))
    assert abs(g[i]) > 10.0
    run_torque(robot, tau, 5)
    assert robot.counters["rejected"] == 0
    assert robot.counters["torque_clamped"] == 5
    assert abs(robot.truth().tau_motor[i]) == pytest.approx(robot.tau_max[i])
    assert any(kind == "torque_clamp" for _, kind, _ in robot.events)


@pytest.mark.parametrize("friction", [0.0, 2.0], ids=["no_friction", "friction"])
def test_push_external_torque_estimate_matches_jt_f(robot_cfg: RobotConfig, friction: float) -> None:
    force = np.array([15.0, -10.0, 20.0])
    torque = np.array([0.0, 0.5, 1.0])
    offset = np.array([0.0, 0.02, 0.05])
    sim = SimConfig(
        joint_impedance={"stiffness": 1000.0, "damping": 20.0},
        friction=friction,
        ext_torque_filter_hz=10.0,
        wrenches=[{"name": "push", "body": "flange", "point": offset.tolist(), "force": force.tolist(),
                   "torque": torque.tolist(), "t0": 0.2, "ramp": 0.2}],
    )
    q0 = Q_TEST[0]
    robot = commanding_robot(robot_cfg, sim, q0)
    assert np.max(np.abs(robot.monitoring().external_torque)) < 1e-6  # no push yet
    run_torque(robot, np.zeros(7), 1200, q=q0)
    truth = robot.truth()
    est = robot.monitoring().external_torque
    err = rel_err(est, truth.tau_ext_true)
    # Independent J^T F from pinocchio: the wrench moved to the flange origin.
    rm = RobotModel(robot_cfg)
    frame = rm.update(truth.q, np.zeros(7)).frame("flange")
    point = frame.p + frame.R @ offset
    wrench = np.concatenate([force, torque + np.cross(point - frame.p, force)])
    jtf = frame.J.T @ wrench
    print(f"tau_ext estimate vs J^T F: {err:.2e} (friction {friction} Nm); truth vs pinocchio: "
          f"{rel_err(truth.tau_ext_true, jtf):.2e}")
    assert robot.monitoring().session_state == SessionState.COMMANDING_ACTIVE
    assert len(truth.wrenches) == 1 and truth.wrenches[0].name == "push"
    np.testing.assert_allclose(truth.wrenches[0].point, point, atol=1e-5)
    assert rel_err(truth.tau_ext_true, jtf) < 1e-5
    assert err < 0.02
    assert np.linalg.norm(jtf) > 5.0


def test_xfrc_and_apply_ft_give_the_same_joint_torque(robot_cfg: RobotConfig) -> None:
    """The wrench enters the physics (xfrc_applied) exactly as J^T F (mj_applyFT): the raw
    estimate, which sees only what the physics applied, equals J^T F at every cycle."""
    sim = SimConfig(
        ext_torque_filter_hz=0.0,
        wrenches=[{"body": "iiwa_link_4", "point": [0.05, 0.1, 0.0], "force": [0.0, 30.0, -5.0],
                   "t0": 0.0, "t1": 0.3, "ramp": 0.05}],
    )
    robot = commanding_robot(robot_cfg, sim, Q_TEST[1])
    for _ in range(100):
        run_torque(robot, np.zeros(7), 1)
        truth = robot.truth()
        assert np.allclose(robot.monitoring().external_torque, truth.tau_ext_true, atol=1e-9)
    run_torque(robot, np.zeros(7), 300)
    assert robot.truth().wrenches == ()
    assert np.max(np.abs(robot.truth().tau_ext_true)) == 0.0


def test_pin_gravity_matches_tau_motor_during_zero_torque(robot_cfg: RobotConfig) -> None:
    robot = commanding_robot(robot_cfg, SimConfig(), Q_TEST[2])
    run_torque(robot, np.zeros(7), 50)
    rm = RobotModel(robot_cfg)
    q = robot.truth().q
    g = pin.computeGeneralizedGravity(rm.model, rm.model.createData(), q)
    assert rel_err(robot.truth().tau_motor, g) < 1e-9
    assert rel_err(robot.monitoring().measured_torque, g) < 1e-9
    _ = torque_cmd
