"""The controller core: one call per FRI cycle, no bus inside.

`Controller.step` takes the robot's monitoring message, estimates the joint velocity, refreshes
the model snapshot once, runs the solver over the task and constraint stacks and returns the
command that answers the message (same sequence counter).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from drivers.fri.protocol import CommandMessage, MonitoringMessage, SessionState
from service.constraints.base import Constraint
from service.control.command_guard import CommandGuard
from service.control.velocity import VelocityEstimator
from service.errors import PhriError
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray
from service.solvers.base import Solver, SolverResult
from service.tasks.base import Task


@dataclass(slots=True)
class ControllerEvent:
    """Something the controller wants a person to know about (time in controller time [s])."""

    t: float
    kind: str
    detail: str


@dataclass(slots=True)
class ControllerStatus:
    """Counters and the most recent cycle's facts.

    Attributes:
        cycles: Commanding cycles computed.
        compute_us: Compute time of the last cycle [µs].
        solver_failures: Cycles where the solver raised or returned non-finite torque.
        clamped: Cycles where the torque hit the hardware limit and was clamped.
        events: Events raised (bounded list; oldest dropped beyond ``max_events``).
    """

    cycles: int = 0
    compute_us: float = 0.0
    solver_failures: int = 0
    clamped: int = 0
    events: list[ControllerEvent] = field(default_factory=list)


class Controller:
    """Runs the task/constraint/solver stack on FRI monitoring messages.

    Args:
        model: Robot model (its snapshot is refreshed once per cycle).
        tasks: Task stack, highest priority first (the solver holds the same objects).
        constraints: Constraint stack.
        solver: The solver.
        dt: Control period [s].
        velocity_cutoff_hz: Cut-off of the velocity estimator [Hz].
        gravity_by_robot: True when the robot adds its own gravity compensation (FRI TORQUE
            mode), so the controller sends ``τ - g``.
        stop_damping: Damping rate ``D`` [1/s] of the fallback command used when the solver fails:
            ``τ = -D M q̇`` (q̈ = -D q̇ through the model's inertia, stable at any joint inertia
            for ``D δt < 2``).
        max_events: Bound on the stored events.
    """

    def __init__(
        self,
        model: RobotModel,
        tasks: Sequence[Task],
        constraints: Sequence[Constraint],
        solver: Solver,
        *,
        dt: float,
        velocity_cutoff_hz: float = 250.0,
        gravity_by_robot: bool = True,
        stop_damping: float = 5.0,
        max_events: int = 1000,
    ) -> None:
        self.model = model
        self.tasks = list(tasks)
        self.constraints = list(constraints)
        self.solver = solver
        self.dt = dt
        self.gravity_by_robot = gravity_by_robot
        self.stop_damping = stop_damping
        self.max_events = max_events
        n = model.nv
        self.velocity = VelocityEstimator(n, dt, velocity_cutoff_hz)
        self.guard = CommandGuard(model.tau_max)
        self.status = ControllerStatus()
        self.result: SolverResult | None = None
        self._tau = np.zeros(n)
        self._fallback = np.zeros(n)
        self._cmd_tau = np.zeros(n)
        self._t0: float | None = None
        self._commanding = False
        self._hint_ok = False

    @property
    def commanding(self) -> bool:
        """True while the controller is computing torques for an active session."""
        return self._commanding

    def event(self, t: float, kind: str, detail: str) -> None:
        """Record an event (bounded)."""
        ev = self.status.events
        ev.append(ControllerEvent(t, kind, detail))
        if len(ev) > self.max_events:
            del ev[0]

    def time_of(self, msg: MonitoringMessage) -> float:
        """Controller time [s]: robot time since the first commanding cycle (0 before)."""
        return 0.0 if self._t0 is None else msg.time - self._t0

    def step(self, msg: MonitoringMessage) -> CommandMessage:
        """Answer one monitoring message.

        Outside COMMANDING_ACTIVE the reply holds the measured position with zero torque.

        Args:
            msg: The robot's monitoring message of this cycle.

        Returns:
            The command for ``msg.seq``.
        """
        start = time.perf_counter()
        q = msg.measured_position
        # The acceleration the model predicted for last cycle's torque corrects the half-period
        # lag of the difference quotient (only while that torque was actually applied).
        use_hint = self._commanding and self.result is not None and self._hint_ok
        hint = self.result.ddq if (use_hint and self.result is not None) else None
        dq = self.velocity.update(q, hint)
        active = msg.session_state == SessionState.COMMANDING_ACTIVE
        if not active:
            if self._commanding:
                self.event(self.time_of(msg), "session", f"commanding ended ({msg.session_state.name})")
            self._commanding = False
            self._hint_ok = False
            self._cmd_tau[:] = 0.0
            return CommandMessage(seq=msg.seq, joint_position=q.copy(), torque=self._cmd_tau.copy())
        if self._t0 is None:
            self._t0 = msg.time
        t = msg.time - self._t0
        snap = self.model.update(q, dq, t)
        if not self._commanding:
            for task in self.tasks:
                task.reset(snap, t)
            self._commanding = True
            self.event(t, "session", "commanding started")
        ok = True
        self._hint_ok = False
        try:
            self.result = self.solver.solve(snap, t, self.dt, msg.external_torque)
            np.copyto(self._tau, self.result.tau)
            if self.gravity_by_robot:
                self._tau -= snap.g
            for e in self.result.diag.events:
                self.event(t, "solver", e)
        except PhriError as exc:
            ok = False
            self._tau[:] = np.nan
            self.event(t, "solver_error", str(exc))
        np.dot(snap.M, dq, out=self._fallback)
        self._fallback *= -self.stop_damping
        clamped_before = self.guard.clamped
        usable = self.guard.apply(self._tau, self._fallback, self._cmd_tau)  # False: not finite
        if not usable or not ok:
            self.status.solver_failures += 1
            if ok:
                self.event(t, "non_finite_torque", "solver returned a non-finite torque; damping sent")
        if self.guard.clamped != clamped_before:
            self.status.clamped += 1
        # The prediction holds for the next period only if the solver's torque went out unchanged.
        self._hint_ok = ok and usable and self.guard.clamped == clamped_before
        self.status.cycles += 1
        self.status.compute_us = (time.perf_counter() - start) * 1e6
        return CommandMessage(seq=msg.seq, joint_position=q.copy(), torque=self._cmd_tau.copy())

    def overlay_torque(self) -> FloatArray:
        """The overlay torque sent in the last cycle [Nm] (buffer)."""
        return self._cmd_tau
