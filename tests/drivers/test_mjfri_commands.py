"""Command validation: bad commands are rejected, counted, logged, and never applied."""

from __future__ import annotations

import numpy as np
import pytest
from mjfri_helpers import Q_TEST, commanding_robot, run_torque, torque_cmd

from drivers.fri import CommandMessage, MonitoringMessage, SessionState
from drivers.mujoco_fri import REJECT_REASONS, SimConfig
from service.config.robot import RobotConfig


def _bad_commands(msg: MonitoringMessage, n: int) -> list[tuple[str, object]]:
    good_q = msg.measured_position
    tau = np.zeros(n)
    nan_tau = tau.copy()
    nan_tau[2] = np.nan
    inf_q = good_q.copy()
    inf_q[4] = np.inf
    big_tau = tau.copy()
    big_tau[5] = 40.5  # joint 6 limit: 40 Nm
    far_q = good_q.copy()
    far_q[1] = 2.2  # joint 2 limit: 120 deg
    return [
        ("non_finite", CommandMessage(msg.seq, good_q, nan_tau)),
        ("non_finite", CommandMessage(msg.seq, inf_q, tau)),
        ("torque_range", CommandMessage(msg.seq, good_q, big_tau)),
        ("torque_range", CommandMessage(msg.seq, good_q, -big_tau)),
        ("position_range", CommandMessage(msg.seq, far_q, tau)),
        ("length", CommandMessage(msg.seq, good_q[:6], tau)),
        ("length", CommandMessage(msg.seq, good_q, np.zeros(8))),
        ("seq", CommandMessage(msg.seq + 1, good_q, tau)),
        ("type", {"seq": msg.seq, "torque": tau}),
        ("type", CommandMessage(msg.seq, np.array(["a"] * n), tau)),
    ]


def test_bad_commands_are_rejected_counted_and_not_applied(robot_cfg: RobotConfig) -> None:
    # A lenient quality window, so that the session stays active through 54 bad cycles of 60.
    sim = SimConfig(joint_impedance={"stiffness": 200.0, "damping": 5.0},
                    quality={"window": 200, "good_max": 0.3, "fair_max": 0.5})
    a = commanding_robot(robot_cfg, sim, Q_TEST[0])
    b = commanding_robot(robot_cfg, sim, Q_TEST[0])
    q_cmd = a.truth().q
    for r in (a, b):
        run_torque(r, np.zeros(7), 200, q_cmd)
    tau = np.array([3.0, -2.0, 1.0, 1.5, -0.5, 0.3, 0.2])
    expected: dict[str, int] = dict.fromkeys(REJECT_REASONS, 0)
    for cycle in range(60):
        if cycle % 10 == 0:
            # a valid command, to both robots
            for r in (a, b):
                assert r.command(torque_cmd(r.monitoring(), tau * (1 + cycle / 60), q_cmd)) is True
        else:
            # robot a receives only bad replies, robot b none at all
            reason, bad = _bad_commands(a.monitoring(), a.n)[cycle % 10]
            assert a.command(bad) is False
            expected[reason] += 1
        a.step()
        b.step()
        ta, tb = a.truth(), b.truth()
        np.testing.assert_array_equal(ta.q, tb.q)
        np.testing.assert_array_equal(ta.dq, tb.dq)
        np.testing.assert_array_equal(ta.tau_motor, tb.tau_motor)
        np.testing.assert_array_equal(a.monitoring().commanded_torque, b.monitoring().commanded_torque)
    assert np.max(np.abs(a.truth().q - q_cmd)) > 1e-3  # the valid commands did move the arm
    for r in (a, b):
        assert r.monitoring().session_state == SessionState.COMMANDING_ACTIVE
    assert a.monitoring().quality == b.monitoring().quality
    for reason in REJECT_REASONS:
        if reason == "session":
            continue
        assert a.counters[f"rejected_{reason}"] == expected[reason], reason
    assert a.counters["rejected"] == sum(expected.values()) == 54
    assert b.counters["rejected"] == 0 and b.counters["missed"] == 54
    assert a.counters["missed"] == 0
    rejects = [d for _, k, d in a.events if k == "reject"]
    assert len(rejects) == 54 and any(d.startswith("torque_range: joint 5") for d in rejects)


def test_bad_reply_after_good_one_keeps_the_good_one(robot_cfg: RobotConfig) -> None:
    a = commanding_robot(robot_cfg, SimConfig(), Q_TEST[1])
    b = commanding_robot(robot_cfg, SimConfig(), Q_TEST[1])
    tau = np.full(7, 0.5)
    for r in (a, b):
        assert r.command(torque_cmd(r.monitoring(), tau))
    nan = torque_cmd(a.monitoring(), np.full(7, np.nan))
    assert a.command(nan) is False
    a.step()
    b.step()
    np.testing.assert_array_equal(a.truth().dq, b.truth().dq)
    assert a.monitoring().session_state == SessionState.COMMANDING_ACTIVE


def test_many_rejections_degrade_quality(robot_cfg: RobotConfig) -> None:
    """Invalid replies count as bad cycles: a client that keeps sending garbage loses the session."""
    robot = commanding_robot(robot_cfg, SimConfig(), Q_TEST[0])
    for _ in range(6):
        msg = robot.monitoring()
        robot.command(CommandMessage(msg.seq, msg.measured_position, np.full(7, np.inf)))
        robot.step()
    assert robot.monitoring().session_state == SessionState.MONITORING_WAIT
    assert robot.counters["rejected_non_finite"] == 6


@pytest.mark.parametrize("latency_fraction", [0.4, 0.6])
def test_declared_latency(robot_cfg: RobotConfig, latency_fraction: float) -> None:
    robot = commanding_robot(robot_cfg, SimConfig(), Q_TEST[0])
    tau = np.zeros(7)
    tau[6] = 1.0
    assert robot.command(torque_cmd(robot.monitoring(), tau), latency=latency_fraction * robot.dt)
    robot.step()
    late = latency_fraction > robot.sim.quality.late_fraction
    assert robot.counters["late"] == int(late)
    assert robot.monitoring().commanded_torque[6] == 1.0  # applied either way
