"""Model mismatch, payload, friction, damping and sensor noise change what they should."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from mjfri_helpers import Q_TEST, commanding_robot, rel_err, run_torque

from drivers.mujoco_fri import MujocoFriRobot, SimConfig
from service.config.robot import RobotConfig
from service.model.robot_model import RobotModel


def _mass_matrix(robot: MujocoFriRobot, q: np.ndarray) -> np.ndarray:
    d = mujoco.MjData(robot.model)
    d.qpos[:] = q
    mujoco.mj_forward(robot.model, d)
    M = np.zeros((robot.n, robot.n))
    mujoco.mj_fullM(robot.model, d, M)
    return M


def test_payload_is_not_compensated_and_matches_pinocchio(robot_cfg: RobotConfig) -> None:
    mass, com, inertia = 2.0, np.array([0.02, 0.0, 0.08]), np.array([0.004, 0.005, 0.003])
    sim = SimConfig(payload={"mass": mass, "com": com.tolist(), "inertia": inertia.tolist()})
    q0 = Q_TEST[0]
    robot = MujocoFriRobot(robot_cfg, sim)
    robot.reset(q0)
    # Independent: pinocchio model with the payload attached to the flange; the robot
    # compensates only the links' gravity, so at rest q̈ = ABA(q, 0, g_links(q)).
    rm = RobotModel(robot_cfg)
    model = rm.model.copy()
    flange = model.frames[model.getFrameId("flange")]
    payload = pin.Inertia(mass, com, np.diag(inertia))
    model.inertias[flange.parentJoint] += flange.placement.act(payload)
    g_links = pin.computeGeneralizedGravity(rm.model, rm.model.createData(), q0)
    ddq_ref = pin.aba(model, model.createData(), q0, np.zeros(7), g_links)
    assert rel_err(robot.truth().ddq, ddq_ref) < 1e-6
    assert rel_err(_mass_matrix(robot, q0), pin.crba(model, model.createData(), q0)) < 1e-9
    assert rel_err(robot.truth().tau_motor, g_links) < 1e-6  # the hold controller starts with g only

    # Zero torque in TORQUE mode: the arm sags under the payload (it holds without one).
    robot = commanding_robot(robot_cfg, sim, q0)
    start = robot.truth().q
    run_torque(robot, np.zeros(7), 300)
    sag = float(np.max(np.abs(robot.truth().q - start)))
    plain = commanding_robot(robot_cfg, SimConfig(), q0)
    start = plain.truth().q
    run_torque(plain, np.zeros(7), 300)
    held = float(np.max(np.abs(plain.truth().q - start)))
    print(f"zero-torque displacement after 0.3 s: with 2 kg payload {sag:.3e} rad, without {held:.1e} rad")
    assert sag > 1e-2 and held < 1e-9


def test_mass_and_inertia_mismatch_match_scaled_pinocchio_model(robot_cfg: RobotConfig) -> None:
    sim = SimConfig(mismatch={"mass_scale": {"iiwa_link_4": 1.5, "iiwa_link_6": 0.7}, "inertia_scale": 1.2})
    robot = MujocoFriRobot(robot_cfg, sim)
    rm = RobotModel(robot_cfg)
    scaled = rm.model.copy()
    mass_scale = {"iiwa_link_4": 1.5, "iiwa_link_6": 0.7}
    for j in range(1, scaled.njoints):
        link = f"iiwa_link_{j}"
        inert = scaled.inertias[j]
        mass = inert.mass * mass_scale.get(link, 1.0)
        scaled.inertias[j] = pin.Inertia(mass, inert.lever, inert.inertia * 1.2)
    worst_scaled, least_urdf = 0.0, np.inf
    for q in Q_TEST:
        M = _mass_matrix(robot, q)
        worst_scaled = max(worst_scaled, rel_err(M, pin.crba(scaled, scaled.createData(), q)))
        least_urdf = min(least_urdf, rel_err(M, rm.update(q, np.zeros(7)).M))
    print(f"mismatched M vs scaled pinocchio: {worst_scaled:.1e}; vs URDF model: >= {least_urdf:.3f}")
    assert worst_scaled < 1e-9
    assert least_urdf > 0.03
    # The robot compensates its true (scaled) gravity: zero torque still holds, with g != URDF g.
    robot = commanding_robot(robot_cfg, sim, Q_TEST[0])
    start = robot.truth().q
    run_torque(robot, np.zeros(7), 1000)
    assert np.max(np.abs(robot.truth().q - start)) < 1e-6
    g_true = pin.computeGeneralizedGravity(scaled, scaled.createData(), robot.truth().q)
    assert rel_err(robot.truth().tau_motor, g_true) < 1e-6
    assert rel_err(robot.truth().tau_motor, rm.update(robot.truth().q, np.zeros(7)).g) > 0.01


def test_friction_holds_small_torques(robot_cfg: RobotConfig) -> None:
    """3 Nm of dry friction on joint 1: 2 Nm do not move it, 4 Nm move it as 1 Nm would without."""
    friction = [3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    moved = {}
    for name, fr, torque in (("free_2", 0.0, 2.0), ("stuck_2", friction, 2.0), ("slip_4", friction, 4.0),
                             ("free_1", 0.0, 1.0)):
        robot = commanding_robot(robot_cfg, SimConfig(friction=fr), Q_TEST[0])
        tau = np.zeros(7)
        tau[0] = torque
        start = robot.truth().q
        run_torque(robot, tau, 300)
        moved[name] = abs(robot.truth().q[0] - start[0])
    print("joint 1 displacement after 0.3 s [rad]:", {k: f"{v:.2e}" for k, v in moved.items()})
    assert moved["free_2"] > 0.05
    assert moved["stuck_2"] < 1e-4 * moved["free_2"]
    assert moved["slip_4"] == pytest.approx(moved["free_1"], rel=0.02)


def test_joint_damping_decays_velocity(robot_cfg: RobotConfig) -> None:
    tau = np.zeros(7)
    tau[6] = 0.5
    speeds = {}
    for damping in (0.0, 0.02):
        robot = commanding_robot(robot_cfg, SimConfig(damping=damping), Q_TEST[0])
        run_torque(robot, tau, 20)
        v0 = robot.truth().dq[6]
        run_torque(robot, np.zeros(7), 100)
        speeds[damping] = robot.truth().dq[6] / v0
    assert speeds[0.0] == pytest.approx(1.0, abs=0.02)
    assert speeds[0.02] < 0.5


def test_sensor_noise_and_quantisation(robot_cfg: RobotConfig) -> None:
    noise = {"position_std": 1e-4, "position_quantum": 1e-6, "torque_std": 0.2, "torque_quantum": 0.01}
    sim = SimConfig(noise=noise)
    robot = commanding_robot(robot_cfg, sim, Q_TEST[0], seed=5)
    dq, dtau = [], []
    for _ in range(1000):
        msg = robot.monitoring()
        truth = robot.truth()
        dq.append(msg.measured_position - truth.q)
        dtau.append(msg.measured_torque - truth.tau_sensor)
        run_torque(robot, np.zeros(7), 1, q=msg.measured_position)
        assert np.allclose(np.round(msg.measured_position / 1e-6) * 1e-6, msg.measured_position, atol=1e-15)
        assert np.allclose(np.round(msg.measured_torque / 0.01) * 0.01, msg.measured_torque, atol=1e-12)
    assert np.std(dq) == pytest.approx(1e-4, rel=0.1)
    assert np.std(dtau) == pytest.approx(0.2, rel=0.1)
    assert abs(np.mean(dq)) < 1e-5
    # reproducible from the seeds
    again = commanding_robot(robot_cfg, sim, Q_TEST[0], seed=5)
    other = commanding_robot(robot_cfg, sim, Q_TEST[0], seed=6)
    third = commanding_robot(robot_cfg, sim, Q_TEST[0], seed=5)
    np.testing.assert_array_equal(again.monitoring().measured_position, third.monitoring().measured_position)
    assert not np.array_equal(again.monitoring().measured_position, other.monitoring().measured_position)


def test_unmodelled_payload_appears_in_the_external_torque_estimate(robot_cfg: RobotConfig) -> None:
    """The robot's own model does not know the payload: held at rest, the estimate is its weight."""
    mass, com = 2.0, np.array([0.02, 0.0, 0.08])
    sim = SimConfig(payload={"mass": mass, "com": com.tolist(), "inertia": [0.004, 0.005, 0.003]})
    q0 = Q_TEST[0]
    robot = MujocoFriRobot(robot_cfg, sim)
    robot.reset(q0)
    for _ in range(1500):  # the robot's stiff position hold settles with the payload
        robot.step()
    q = robot.truth().q
    assert np.max(np.abs(robot.truth().dq)) < 1e-4
    # Independent: the weight at the payload's centre of mass through the point Jacobian.
    rm = RobotModel(robot_cfg)
    model, data = rm.model, rm.model.createData()
    fid = model.getFrameId("flange")
    pin.framesForwardKinematics(model, data, q)
    J = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    R = data.oMf[fid].rotation
    r = R @ com
    J_point = J[:3] - np.cross(r, J[3:].T).T  # v_point = v_o + ω × r = J_lin q̇ - [r]× J_ang q̇
    expected = J_point.T @ np.array([0.0, 0.0, -9.81 * mass])
    estimate = robot.monitoring().external_torque
    err = rel_err(estimate, expected)
    print(f"payload estimate rel. error: {err:.2e}, |τ| = {np.linalg.norm(expected):.2f} Nm")
    assert rel_err(estimate, expected) < 0.02
    # without the payload the same hold reads no external torque
    plain = MujocoFriRobot(robot_cfg, SimConfig())
    plain.reset(q0)
    for _ in range(200):
        plain.step()
    assert np.linalg.norm(plain.monitoring().external_torque) < 1e-6
