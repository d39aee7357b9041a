"""Frame kinematics of the snapshot against finite differences and independent pinocchio calls."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from model_helpers import Arm, States

from service.config.robot import RobotConfig
from service.model.robot_model import RobotModel
from service.model.snapshot import FrameState

H = 1e-6
TOL = 1e-7


def _frames(model: RobotModel) -> dict[str, FrameState]:
    """Every distinct tracked frame, by URDF name."""
    return {fs.name: fs for fs in model.snapshot.frames.values()}


def _pose(probe: RobotModel, q: np.ndarray, dq: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    fs = probe.update(q, dq).frame(name)
    return fs.R.copy(), fs.p.copy()


def test_every_role_is_tracked(model: RobotModel, cfg: RobotConfig, arm: Arm) -> None:
    snap = model.snapshot
    for role in ("tcp", "flange", *arm.extra_frames):
        assert snap.frame(role) is snap.frame(model.resolve_frame(role))
    assert {"tcp", "flange", "elbow", "base"} <= set(snap.frames)


def test_placements_match_forward_kinematics(model: RobotModel, states: States) -> None:
    m = model.model
    data = m.createData()
    for q, dq in states:
        snap = model.update(q, dq)
        pin.framesForwardKinematics(m, data, q)
        for name, fs in _frames(model).items():
            oMf = data.oMf[m.getFrameId(name)]
            np.testing.assert_allclose(fs.R, oMf.rotation, atol=1e-12)
            np.testing.assert_allclose(fs.p, oMf.translation, atol=1e-12)
        np.testing.assert_array_equal(snap.q, q)
        np.testing.assert_array_equal(snap.dq, dq)


def test_jacobians_match_finite_differences(
    model: RobotModel, cfg: RobotConfig, arm: Arm, states: States
) -> None:
    """J_lin by central differences of p; J_ang by log3(R(q+h) R(q-h)ᵀ) / 2h, world axes."""
    probe = RobotModel(cfg, frames=arm.extra_frames)
    n = model.nv
    for q, dq in states:
        model.update(q, dq)
        for name, fs in _frames(model).items():
            J_fd = np.zeros((6, n))
            for i in range(n):
                e = np.zeros(n)
                e[i] = H
                R_p, p_p = _pose(probe, q + e, dq, name)
                R_m, p_m = _pose(probe, q - e, dq, name)
                J_fd[:3, i] = (p_p - p_m) / (2 * H)
                J_fd[3:, i] = pin.log3(R_p @ R_m.T) / (2 * H)
            np.testing.assert_allclose(fs.J, J_fd, atol=TOL, err_msg=f"{name} at q={q}")
            np.testing.assert_allclose(fs.v, fs.J @ dq, atol=1e-12)


def test_base_frame_does_not_move(model: RobotModel, states: States) -> None:
    for q, dq in states[:3]:
        fs = model.update(q, dq).frame("base")
        np.testing.assert_array_equal(fs.J, 0.0)
        np.testing.assert_array_equal(fs.dJdq, 0.0)


def test_dJdq_matches_finite_difference_along_the_motion(
    model: RobotModel, cfg: RobotConfig, arm: Arm, states: States
) -> None:
    """J̇ q̇ = d/dt [J(q + t q̇) q̇] at t = 0: the classical acceleration at zero q̈."""
    probe = RobotModel(cfg, frames=arm.extra_frames)
    for q, dq in states:
        model.update(q, dq)
        for name, fs in _frames(model).items():
            v_p = probe.update(q + H * dq, dq).frame(name).v.copy()
            v_m = probe.update(q - H * dq, dq).frame(name).v.copy()
            np.testing.assert_allclose(fs.dJdq, (v_p - v_m) / (2 * H), atol=1e-6, err_msg=name)


def test_dJdq_is_the_classical_acceleration(model: RobotModel, states: States) -> None:
    """Against pinocchio's frame classical acceleration after forwardKinematics with q̈ = 0."""
    m = model.model
    data = m.createData()
    for q, dq in states:
        model.update(q, dq)
        pin.forwardKinematics(m, data, q, dq, np.zeros(model.nv))
        for name, fs in _frames(model).items():
            a = pin.getFrameClassicalAcceleration(m, data, m.getFrameId(name), pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(fs.dJdq, a.vector, atol=1e-10, err_msg=name)


def test_zero_configuration_flange_pose(model: RobotModel, arm: Arm) -> None:
    """Published kinematics: iiwa14 stands straight (d = 0.36 + 0.42 + 0.40 + 0.126 m); the Panda's
    flange sits at a7 = 0.088 m forward, 0.333 + 0.316 + 0.384 - 0.107 m high, pointing down."""
    expected = {
        "iiwa14": (np.array([0.0, 0.0, 1.306]), np.eye(3)),
        "panda": (np.array([0.088, 0.0, 0.926]), np.diag([1.0, -1.0, -1.0])),
    }
    p, R = expected[arm.name]
    fs = model.update(np.zeros(model.nv), np.zeros(model.nv)).frame("flange")
    np.testing.assert_allclose(fs.p, p, atol=1e-12)
    np.testing.assert_allclose(fs.R, R, atol=1e-12)


@pytest.mark.parametrize("role", ["tcp", "flange", "elbow"])
def test_named_frames_exist_in_both_arms(model: RobotModel, role: str) -> None:
    assert model.snapshot.frame(role).J.shape == (6, model.nv)
