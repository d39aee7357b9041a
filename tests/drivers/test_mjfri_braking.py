"""Braking reference (analytic), divergence detection and reproducibility."""

from __future__ import annotations

import numpy as np
import pytest
from mjfri_helpers import Q_TEST, commanding_robot, run_torque

from drivers.mujoco_fri import MujocoFriRobot, SimConfig
from drivers.mujoco_fri.braking import BrakeProfile
from drivers.mujoco_fri.wrenches import ramp_scale
from service.config.robot import RobotConfig
from service.errors import SimulationDiverged


def test_brake_profile_is_a_constant_deceleration_to_rest() -> None:
    n = 4
    prof = BrakeProfile(n)
    q0 = np.array([0.0, 1.0, -0.5, 0.2])
    v0 = np.array([1.0, -2.0, 0.0, 0.5])
    decel = np.array([5.0, 4.0, 5.0, 10.0])
    q_min, q_max = np.full(n, -3.0), np.full(n, 3.0)
    T = prof.start(q0, v0, decel, q_min, q_max, margin=0.01)
    np.testing.assert_allclose(prof.T, np.abs(v0) / decel)
    assert T == pytest.approx(0.5)
    q, v, a = np.zeros(n), np.zeros(n), np.zeros(n)
    for t in np.linspace(0.0, 0.7, 71):
        prof.sample(t, q, v, a)
        e = np.minimum(t, prof.T)
        np.testing.assert_allclose(v, v0 - np.sign(v0) * decel * e, atol=1e-12)
        np.testing.assert_allclose(q, q0 + v0 * e - 0.5 * np.sign(v0) * decel * e**2, atol=1e-12)
        np.testing.assert_allclose(a, np.where(t < prof.T, -np.sign(v0) * decel, 0.0))
    prof.sample(1.0, q, v, a)
    np.testing.assert_allclose(q, q0 + np.sign(v0) * v0**2 / (2 * decel))
    assert np.all(v == 0.0) and np.all(a == 0.0)


def test_brake_profile_brakes_harder_near_a_limit() -> None:
    prof = BrakeProfile(2)
    q0 = np.array([2.9, 0.0])
    v0 = np.array([1.0, -1.0])
    q_max, q_min = np.array([3.0, 1.0]), np.array([-3.0, -0.05])
    prof.start(q0, v0, np.array([2.0, 2.0]), q_min, q_max, margin=0.02)
    # room 0.08 and 0.03 rad instead of 0.25 rad stopping distance
    np.testing.assert_allclose(prof.decel, [1.0 / 0.16, 1.0 / 0.06])
    q, v, a = np.zeros(2), np.zeros(2), np.zeros(2)
    prof.sample(10.0, q, v, a)
    np.testing.assert_allclose(q, [2.98, -0.03])
    # already beyond the stop point, moving outward: at rest at once
    prof.start(np.array([2.99, 0.0]), np.array([1.0, 0.0]), np.array([2.0, 2.0]), q_min, q_max, 0.02)
    assert prof.duration == 0.0
    prof.sample(0.0, q, v, a)
    np.testing.assert_allclose(q, [2.99, 0.0])
    assert np.all(v == 0.0)


def test_ramp_scale() -> None:
    assert ramp_scale(0.5, 1.0, 2.0, 0.2) == 0.0
    assert ramp_scale(1.1, 1.0, 2.0, 0.2) == pytest.approx(0.5)
    assert ramp_scale(1.5, 1.0, 2.0, 0.2) == 1.0
    assert ramp_scale(1.95, 1.0, 2.0, 0.2) == pytest.approx(0.25)
    assert ramp_scale(2.1, 1.0, 2.0, 0.2) == 0.0
    assert ramp_scale(100.0, 1.0, None, 0.0) == 1.0


def test_divergence_raises_and_sticks_until_reset(robot_cfg: RobotConfig) -> None:
    # An absurd scripted force flings the arm: joint speeds beyond any sane bound.
    sim = SimConfig(wrenches=[{"body": "flange", "force": [1e9, 0.0, 0.0], "t0": 0.01}])
    robot = MujocoFriRobot(robot_cfg, sim)
    robot.reset(Q_TEST[0])
    with pytest.raises(SimulationDiverged, match=r"t = .* s: \|dq\| = .* rad/s > 100"):
        for _ in range(200):
            robot.step()
    assert 0.01 <= robot.t <= 0.02
    with pytest.raises(SimulationDiverged):
        robot.step()
    assert any(kind == "diverged" for _, kind, _ in robot.events)
    robot.reset(Q_TEST[0])
    robot.step()  # usable again

    robot = MujocoFriRobot(robot_cfg, SimConfig())
    robot.reset(Q_TEST[0])
    robot.data.qvel[2] = np.nan  # corrupted physics state
    with pytest.raises(SimulationDiverged, match="non-finite joint state"):
        robot.step()


def test_reset_reproduces_a_run_exactly(robot_cfg: RobotConfig) -> None:
    sim = SimConfig(noise={"position_std": 1e-5, "torque_std": 0.1},
                    wrenches=[{"body": "flange", "force": [5.0, 0.0, 0.0], "t0": 0.15, "ramp": 0.05}])
    robot = commanding_robot(robot_cfg, sim, Q_TEST[2], seed=11)
    run_torque(robot, np.full(7, 0.3), 200)
    first = (robot.truth().q, robot.monitoring().measured_torque, dict(robot.counters), list(robot.events))
    robot.reset(Q_TEST[2])
    robot.run_until_commanding()
    run_torque(robot, np.full(7, 0.3), 200)
    np.testing.assert_array_equal(robot.truth().q, first[0])
    np.testing.assert_array_equal(robot.monitoring().measured_torque, first[1])
    assert robot.counters == first[2] and robot.events == first[3]
