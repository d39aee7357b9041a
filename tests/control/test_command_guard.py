import numpy as np

from service.control.command_guard import CommandGuard


def test_clamps_and_counts():
    g = CommandGuard(np.array([10.0, 5.0]))
    out = np.zeros(2)
    assert g.apply(np.array([12.0, -1.0]), np.zeros(2), out)
    np.testing.assert_array_equal(out, [10.0, -1.0])
    assert g.clamped == 1
    assert g.apply(np.array([1.0, -1.0]), np.zeros(2), out)
    assert g.clamped == 1


def test_non_finite_uses_bounded_fallback():
    g = CommandGuard(np.array([10.0, 5.0]))
    out = np.zeros(2)
    assert not g.apply(np.array([np.nan, 1.0]), np.array([3.0, -100.0]), out)
    np.testing.assert_array_equal(out, [3.0, -5.0])
    assert g.non_finite == 1
    assert not g.apply(np.array([np.inf, 1.0]), np.array([np.nan, 1.0]), out)
    np.testing.assert_array_equal(out, [0.0, 1.0])


def test_solver_failure_falls_back_to_mass_scaled_damping():
    """A failing solver: the controller sends τ = -D M q̇ (stable for every joint inertia)."""
    from pathlib import Path

    from drivers.fri.protocol import (
        ClientCommandMode,
        ConnectionQuality,
        ControlMode,
        DriveState,
        MonitoringMessage,
        OperationMode,
        SafetyState,
        SessionState,
    )
    from service.config.robot import load_robot_config
    from service.control.controller import Controller
    from service.errors import SolverError
    from service.model.robot_model import RobotModel
    from service.solvers.base import Solver

    class Failing(Solver):
        def solve(self, snap, t, dt, tau_ext):
            raise SolverError("infeasible")

    cfg = load_robot_config(Path(__file__).resolve().parents[2] / "configs/robots/iiwa14/robot.yaml")
    model = RobotModel(cfg)
    ctrl = Controller(model, [], [], Failing(7, [], []), dt=1e-3, velocity_cutoff_hz=np.inf, stop_damping=5.0)
    q0 = np.array([0.1, 0.5, 0.0, -1.2, 0.3, 0.8, 0.0])
    dq = np.array([0.2, -0.1, 0.3, 0.1, -0.4, 0.5, 1.0])
    ctrl.velocity.reset(q0, dq)

    def msg(seq, q):
        z = np.zeros(7)
        return MonitoringMessage(
            seq=seq, time_sec=0, time_nsec=seq * 1_000_000, sample_time=1e-3,
            session_state=SessionState.COMMANDING_ACTIVE, quality=ConnectionQuality.EXCELLENT,
            safety_state=SafetyState.NORMAL, drive_state=DriveState.ACTIVE, operation_mode=OperationMode.AUT,
            control_mode=ControlMode.JOINT_IMPEDANCE, command_mode=ClientCommandMode.TORQUE,
            tracking_performance=1.0, measured_position=q, measured_torque=z, commanded_position=q,
            commanded_torque=z, external_torque=z, ipo_position=q,
        )

    q1 = q0 + dq * 1e-3
    cmd = ctrl.step(msg(1, q1))
    snap = RobotModel(cfg).update(q1, dq)
    np.testing.assert_allclose(cmd.torque, -5.0 * snap.M @ dq, rtol=1e-9, atol=1e-12)
    assert ctrl.status.solver_failures == 1
    assert any(e.kind == "solver_error" for e in ctrl.status.events)
