"""FRI session state machine, connection quality, position guard and safety stops."""

from __future__ import annotations

import numpy as np
import pytest
from mjfri_helpers import Q_TEST, commanding_robot, run_torque, torque_cmd

from drivers.fri import CommandMessage, ConnectionQuality, DriveState, SafetyState, SessionState
from drivers.mujoco_fri import Drive, MujocoFriRobot, SessionError, SimConfig
from drivers.mujoco_fri.config import QualityConfig, joint_vector
from drivers.mujoco_fri.session import FriSession, QualityGrader, ReplyGrade
from service.config.robot import RobotConfig


def _hold(robot: MujocoFriRobot, cycles: int, latency: float = 0.0) -> None:
    for _ in range(cycles):
        robot.command(robot.hold_command(), latency=latency)
        robot.step()


def test_quality_grader_thresholds() -> None:
    cfg = QualityConfig(window=100, excellent_max=0.01, good_max=0.05, fair_max=0.2, late_weight=0.5)
    grader = QualityGrader(cfg)
    grader.fill(ReplyGrade.OK)
    assert grader.quality == ConnectionQuality.EXCELLENT
    assert grader.push(ReplyGrade.MISSED) == ConnectionQuality.EXCELLENT  # 1 %
    assert grader.push(ReplyGrade.INVALID) == ConnectionQuality.GOOD  # 2 %
    grades = [grader.push(ReplyGrade.LATE) for _ in range(6)]  # 2 % + 6 × 0.5 % = 5 %
    assert grader.bad_fraction == pytest.approx(0.05)
    assert grades[-1] == ConnectionQuality.GOOD
    assert grader.push(ReplyGrade.MISSED) == ConnectionQuality.FAIR
    grades = [grader.push(ReplyGrade.MISSED) for _ in range(15)]
    assert grades[-1] == ConnectionQuality.POOR
    grades = [grader.push(ReplyGrade.OK) for _ in range(100)]  # the window forgets
    assert grades[-1] == ConnectionQuality.EXCELLENT
    assert grader.bad_fraction == 0.0


def _drive(robot: MujocoFriRobot) -> Drive:
    return robot.drive


def _state(session: FriSession) -> SessionState:
    return session.state


def test_session_walk_from_idle_to_commanding_active(robot_cfg: RobotConfig) -> None:
    robot = MujocoFriRobot(robot_cfg, SimConfig())
    robot.reset(Q_TEST[0])
    q = robot.monitoring()
    assert q.session_state == SessionState.IDLE and q.quality == ConnectionQuality.POOR
    assert robot.request_commanding() is False  # needs MONITORING_READY
    assert robot.connect() is True
    assert robot.monitoring().session_state == SessionState.MONITORING_WAIT
    seen = []
    for _ in range(200):
        msg = robot.monitoring()
        seen.append((msg.session_state, msg.quality))
        if msg.session_state == SessionState.MONITORING_READY:
            break
        robot.command(robot.hold_command(msg))
        robot.step()
    qualities = [qq for _, qq in seen]
    assert qualities[0] == ConnectionQuality.POOR
    assert ConnectionQuality.FAIR in qualities  # quality builds up as the window fills with OK
    cfg = robot.sim.quality
    first_good = next(i for i, (_, qq) in enumerate(seen) if qq >= ConnectionQuality.GOOD)
    assert first_good == round(cfg.window * (1 - cfg.good_max))
    assert len(seen) - 1 == first_good + cfg.ready_cycles - 1
    assert robot.monitoring().session_state == SessionState.MONITORING_READY
    assert robot.request_commanding() is True
    assert robot.monitoring().session_state == SessionState.COMMANDING_WAIT
    # A command far from the measured position does not activate the overlay.
    msg = robot.monitoring()
    robot.command(CommandMessage(msg.seq, msg.measured_position + 0.02, np.zeros(7)))
    robot.step()
    assert robot.monitoring().session_state == SessionState.COMMANDING_WAIT
    assert _drive(robot) == Drive.HOLD
    _hold(robot, 1)
    msg = robot.monitoring()
    assert msg.session_state == SessionState.COMMANDING_ACTIVE
    assert _drive(robot) == Drive.IMPEDANCE
    assert msg.safety_state == SafetyState.NORMAL and msg.drive_state == DriveState.ACTIVE
    walk = [d for _, k, d in robot.events if k == "session"]
    assert [w.split(":")[0] for w in walk] == [
        "IDLE->MONITORING_WAIT",
        "MONITORING_WAIT->MONITORING_READY",
        "MONITORING_READY->COMMANDING_WAIT",
        "COMMANDING_WAIT->COMMANDING_ACTIVE",
    ]


def test_run_until_commanding_and_message_fields(robot_cfg: RobotConfig) -> None:
    robot = MujocoFriRobot(robot_cfg, SimConfig())
    robot.reset(Q_TEST[1])
    cycles = robot.run_until_commanding(500)
    assert 100 <= cycles <= 120
    msg = robot.monitoring()
    assert msg is robot.monitoring()  # one message per cycle
    assert msg.seq == cycles and msg.time == pytest.approx(cycles * robot.dt)
    assert msg.sample_time == robot.dt
    np.testing.assert_array_equal(msg.measured_position, robot.truth().q)
    robot.step()  # no reply: the next message has the next seq
    assert robot.monitoring().seq == cycles + 1
    with pytest.raises(SessionError):
        MujocoFriRobot(robot_cfg, SimConfig()).run_until_commanding(50)


def test_missed_and_late_replies_lower_quality_then_session_ends_in_stop1(
    robot_cfg: RobotConfig,
) -> None:
    robot = commanding_robot(robot_cfg, SimConfig(), Q_TEST[0])
    _hold(robot, 100)
    assert robot.monitoring().quality == ConnectionQuality.EXCELLENT
    robot.step()  # missed
    assert robot.counters["missed"] == 1
    assert robot.monitoring().quality == ConnectionQuality.EXCELLENT
    # late: declared latency above half the period, and a stale reply (previous seq)
    _hold(robot, 1, latency=0.8 * robot.dt)
    msg = robot.monitoring()
    assert msg.quality == ConnectionQuality.GOOD
    robot.step()
    stale = CommandMessage(msg.seq, msg.measured_position, np.zeros(7))
    assert robot.command(stale) is False
    robot.step()
    assert robot.counters["late"] == 2 and robot.counters["rejected_seq"] == 1
    assert robot.counters["missed"] == 2  # the cycle before the stale reply had none
    assert robot.monitoring().quality == ConnectionQuality.GOOD
    assert robot.monitoring().session_state == SessionState.COMMANDING_ACTIVE
    robot.step()
    robot.step()  # 6 % bad: FAIR
    msg = robot.monitoring()
    assert msg.quality == ConnectionQuality.FAIR
    assert msg.session_state == SessionState.MONITORING_WAIT
    assert msg.safety_state == SafetyState.STOP1
    assert robot.counters["session_ended"] == 1 and robot.counters["stops"] == 1
    assert any(k == "stop" and "quality FAIR" in d for _, k, d in robot.events)


def test_no_replies_fall_back_to_idle(robot_cfg: RobotConfig) -> None:
    robot = commanding_robot(robot_cfg, SimConfig(), Q_TEST[0])
    timeout = round(robot.sim.quality.idle_timeout / robot.dt)
    for _ in range(timeout):
        robot.step()
    assert robot.monitoring().session_state == SessionState.IDLE
    assert robot.safety_state == SafetyState.STOP1
    assert robot.command(robot.hold_command()) is False
    assert robot.counters["rejected_session"] == 1


def test_position_guard_stops(robot_cfg: RobotConfig) -> None:
    robot = commanding_robot(robot_cfg, SimConfig(), Q_TEST[0])
    msg = robot.monitoring()
    q = msg.measured_position.copy()
    q[3] += 1.2 * robot.sim.position_guard
    assert robot.command(CommandMessage(msg.seq, q, np.zeros(7))) is True
    robot.step()
    msg = robot.monitoring()
    assert robot.counters["position_guard"] == 1
    assert msg.safety_state == SafetyState.STOP1
    assert msg.session_state == SessionState.MONITORING_WAIT


def _fast_motion_then_quality_drop(
    robot_cfg: RobotConfig, joint: int, stop_at: float, v_des: float = 1.2
) -> tuple[MujocoFriRobot, np.ndarray, np.ndarray, float | None, np.ndarray | None]:
    """Drive ``joint`` at ``v_des`` toward its upper limit, stop replying at ``stop_at``."""
    robot = commanding_robot(robot_cfg, SimConfig(), np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0]))
    q0 = robot.truth().q
    kp = np.array([800.0, 800.0, 400.0, 400.0, 100.0, 50.0, 50.0])
    kd = np.array([60.0, 60.0, 30.0, 30.0, 5.0, 2.0, 1.0])
    q_prev = robot.monitoring().measured_position.copy()
    for _ in range(5000):
        msg = robot.monitoring()
        qm = msg.measured_position
        dq = (qm - q_prev) / robot.dt
        q_prev = qm.copy()
        if qm[joint] > stop_at:
            break
        tau = kp * (q0 - qm) - kd * dq
        tau[joint] = 30.0 * (v_des - dq[joint])
        robot.command(torque_cmd(msg, np.clip(tau, -0.9 * robot.tau_max, 0.9 * robot.tau_max)))
        robot.step()
    assert robot.truth().dq[joint] == pytest.approx(v_des, abs=0.05)
    qs, vs, t_stop, v0 = [], [], None, None
    for _ in range(800):
        robot.step()  # the client went silent
        truth = robot.truth()
        if t_stop is None and robot.safety_state != SafetyState.NORMAL:
            t_stop, v0 = robot.t, truth.dq.copy()
        qs.append(truth.q)
        vs.append(truth.dq)
    return robot, np.array(qs), np.array(vs), t_stop, v0


@pytest.mark.parametrize(("joint", "stop_at"), [(0, 2.6), (3, 1.85), (0, 2.88)],
                         ids=["j1_far", "j4_far", "j1_near_limit"])
def test_stop1_after_quality_drop_brakes_within_limits(
    robot_cfg: RobotConfig, joint: int, stop_at: float
) -> None:
    robot, qs, vs, t_stop, v0 = _fast_motion_then_quality_drop(robot_cfg, joint, stop_at)
    cfg = robot.sim.brake
    decel = float(np.min(joint_vector(cfg.deceleration, robot.n, "brake.deceleration")))
    assert t_stop is not None and v0 is not None
    msg = robot.monitoring()
    assert msg.session_state != SessionState.COMMANDING_ACTIVE
    assert msg.safety_state == SafetyState.STOP1
    assert msg.drive_state == DriveState.OFF and _drive(robot) == Drive.LOCKED
    # No joint limit crossed at any time.
    assert np.all(qs <= robot.q_max) and np.all(qs >= robot.q_min)
    # Zero velocity within the time the deceleration allows (+ settle time of the brakes).
    t_allowed = float(np.max(np.abs(v0))) / decel
    ts = robot.dt * (np.arange(len(vs)) + 1) + (robot.t - robot.dt * len(vs))
    still = np.all(vs == 0.0, axis=1)
    t_zero = float(ts[np.argmax(still)])
    assert still[np.argmax(still):].all()
    elapsed = t_zero - t_stop
    acc = np.abs(np.diff(vs[:, joint])) / robot.dt
    room = robot.q_max[joint] - cfg.limit_margin - qs[0, joint]
    print(f"joint {joint + 1}: v0 {v0[joint]:.3f} rad/s, stopped after {elapsed:.3f} s "
          f"(allowed {t_allowed:.3f} + settle {cfg.settle_time} s), "
          f"max decel {acc[:-1].max():.2f} rad/s², closest to limit {np.min(robot.q_max - qs):.4f} rad")
    if v0[joint] ** 2 / (2 * decel) < room:  # far from the limit: the configured deceleration
        assert elapsed <= t_allowed + cfg.settle_time + 2 * robot.dt
        assert acc[:-1].max() <= 1.05 * decel
    else:  # near the limit: harder braking, still inside
        assert elapsed <= t_allowed + cfg.settle_time + 2 * robot.dt
        assert np.max(qs[:, joint]) <= robot.q_max[joint] - 0.5 * cfg.limit_margin


def test_stop0_locks_at_once_and_stop2_holds_with_drives(robot_cfg: RobotConfig) -> None:
    robot = commanding_robot(robot_cfg, SimConfig(), Q_TEST[0])
    tau = np.zeros(7)
    tau[0] = 20.0
    run_torque(robot, tau, 100)
    assert abs(robot.truth().dq[0]) > 0.1
    q_stop = robot.truth().q
    robot.trigger_stop(SafetyState.STOP0)
    assert np.all(robot.truth().dq == 0.0) and _drive(robot) == Drive.LOCKED
    run_torque(robot, tau, 200)  # commands are no longer applied
    np.testing.assert_array_equal(robot.truth().q, q_stop)
    assert np.all(robot.truth().dq == 0.0)
    assert robot.monitoring().session_state != SessionState.COMMANDING_ACTIVE
    robot.trigger_stop(SafetyState.STOP2)  # weaker: ignored
    assert robot.safety_state == SafetyState.STOP0

    robot = commanding_robot(robot_cfg, SimConfig(), Q_TEST[0])
    tau[0] = 5.0
    run_torque(robot, tau, 100)
    v0 = abs(robot.truth().dq[0])
    assert 0.1 < v0 < 1.5
    robot.trigger_stop(SafetyState.STOP2, "test")
    assert _drive(robot) == Drive.BRAKING
    assert robot.clear_stop() is False  # not while braking
    _hold(robot, 400)
    assert _drive(robot) == Drive.HOLD and robot.monitoring().drive_state == DriveState.ACTIVE
    assert np.max(np.abs(robot.truth().dq)) < 1e-3
    assert robot.request_commanding() is False  # stopped
    assert robot.clear_stop() is True
    assert robot.monitoring().session_state == SessionState.MONITORING_READY
    assert robot.request_commanding() is True
    _hold(robot, 1)
    assert robot.monitoring().session_state == SessionState.COMMANDING_ACTIVE


def test_session_object_counts_idle_timeout_without_robot() -> None:
    events: list[tuple[str, str]] = []
    s = FriSession(QualityConfig(window=10, ready_cycles=2, idle_timeout=0.005), 0.001,
                   lambda k, d: events.append((k, d)))
    assert s.connect() and not s.connect()
    for _ in range(11):
        s.end_cycle(ReplyGrade.OK, True, False)
    assert _state(s) == SessionState.MONITORING_READY
    for _ in range(4):
        s.end_cycle(ReplyGrade.MISSED, False, False)
    assert _state(s) == SessionState.MONITORING_WAIT
    s.end_cycle(ReplyGrade.MISSED, False, False)
    assert _state(s) == SessionState.IDLE
    assert events[-1][1].startswith("MONITORING_WAIT->IDLE")
