"""The emulated KUKA LBR: MuJoCo physics with the semantics of FRI in TORQUE mode.

One control cycle (send period ``dt``):

1. ``monitoring()`` gives the message of the current cycle (sequence counter ``seq``), measured at
   time ``t = seq · dt``;
2. the client answers with ``command(msg)``; the robot validates it at once (length, finiteness,
   torque and position range, sequence counter, session) and rejects, counts and logs anything
   wrong, which is then never applied;
3. ``step()`` grades the cycle's reply (OK / LATE / INVALID / MISSED), advances the session state
   machine, checks the position guard, applies the drive law for the whole period at every physics
   substep, and measures the new state.

Drive laws (``u`` is the actuator input, the robot adds its own gravity compensation ``g(q)`` of
the true links, never of an unmodelled payload; the total is clamped at the hardware torque limits):

- COMMANDING_ACTIVE: ``τ = g + τ_cmd + K (q_cmd - q) - D q̇`` (joint impedance from the config,
  ``K = D = 0`` is pure torque control). A missed or rejected reply keeps the last valid command.
- otherwise, with no stop: the robot's own position hold ``τ = g + K_h (q_hold - q) - D_h q̇``.
- STOP1/STOP2: braking along a constant-deceleration reference (`BrakeProfile`), tracked by the
  hold gains with ``M q̈_ref`` feed-forward; at standstill (or after ``settle_time``) STOP1 locks
  the brakes and STOP2 holds the position with the drives. STOP0 locks at once.

Locked brakes are exact: the joint positions are kept and the velocities zeroed every physics
step. The torque sensors then read the torque that holds the links, ``τ_s = τ_act - M q̈_free``.
"""

from __future__ import annotations

import logging
import math
from enum import IntEnum

import mujoco
import numpy as np

from drivers.fri.protocol import (
    ClientCommandMode,
    CommandMessage,
    ControlMode,
    DriveState,
    MonitoringMessage,
    OperationMode,
    SafetyState,
    SessionState,
)
from drivers.mujoco_fri.braking import BrakeProfile
from drivers.mujoco_fri.build import SimModel, build_model
from drivers.mujoco_fri.config import FloatArray, SimConfig, joint_vector
from drivers.mujoco_fri.estimator import ExternalTorqueEstimator
from drivers.mujoco_fri.sensors import NoisySensor
from drivers.mujoco_fri.session import FriSession, ReplyGrade, SessionError
from drivers.mujoco_fri.truth import GroundTruth
from drivers.mujoco_fri.wrenches import ScriptedWrenches
from service.config.robot import RobotConfig
from service.errors import PhriError, SimulationDiverged, check_shape

REJECT_REASONS = ("type", "session", "seq", "length", "non_finite", "torque_range", "position_range")
"""Reasons a command can be rejected; each has a counter ``rejected_<reason>``."""

MAX_EVENTS = 1000
"""Events kept in `MujocoFriRobot.events`: the most recent; older ones are dropped and counted
(``events_dropped``). Each event holds ~180 bytes, and a session that ends and restarts logs some
ten of them, so the bound keeps a long run's memory flat (~0.2 MB of events at most)."""

_FRICTION_DOF = int(mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF)
_BAD_WARNINGS = tuple(
    int(w)
    for w in (
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADCTRL,
    )
)
log = logging.getLogger(__name__)
_any = np.logical_or.reduce
"""``any`` of a boolean vector without the Python wrapper of ``ndarray.any`` (per-cycle checks)."""
_all = np.logical_and.reduce


def _route_mujoco_warnings() -> None:
    """Send MuJoCo's warnings to logging instead of a MUJOCO_LOG.TXT in the working directory.

    Only when no other handler is installed (the handler is process-wide).
    """
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(lambda text: log.warning("MuJoCo: %s", str(text).strip()))


_SEVERITY = {SafetyState.NORMAL: 0, SafetyState.STOP2: 1, SafetyState.STOP1: 2, SafetyState.STOP0: 3}


class Drive(IntEnum):
    """What the robot's joint controller does."""

    HOLD = 0
    IMPEDANCE = 1
    BRAKING = 2
    LOCKED = 3


def _counter_keys() -> dict[str, int]:
    keys = ["steps", "missed", "late", "rejected", *(f"rejected_{r}" for r in REJECT_REASONS)]
    keys += ["torque_clamped", "position_guard", "session_ended", "stops", "events_dropped"]
    return dict.fromkeys(keys, 0)


class MujocoFriRobot:
    """A simulated LBR speaking FRI (TORQUE command mode), as a plain Python object.

    Args:
        robot_cfg: The robot (same URDF and limits as the controller's model).
        sim: Simulation settings.
        seed: Random seed, combined with ``sim.seed`` (sensor noise).

    Raises:
        ConfigError: A sim setting does not fit the robot (joint counts, unknown links/bodies).
        ModelError: The URDF cannot be turned into a MuJoCo model.

    Attributes:
        dt: Send (control) period [s].
        n: Number of joints.
        model: The MuJoCo model (for viewers; do not change it while running).
        data: The MuJoCo data (for viewers; read only).
        counters: Rejected commands by reason, missed and late replies, steps, stops, ...
        events: ``(t, kind, detail)`` of session transitions, stops, rejections, ...: the most
            recent `MAX_EVENTS`, oldest first.
    """

    def __init__(self, robot_cfg: RobotConfig, sim: SimConfig, *, seed: int = 0) -> None:
        n = robot_cfg.dof
        sim.check_joint_counts(n)
        _route_mujoco_warnings()
        self.robot_cfg = robot_cfg
        self.sim = sim
        self._sm: SimModel = build_model(robot_cfg, sim)
        self.model: mujoco.MjModel = self._sm.model
        self.data: mujoco.MjData = mujoco.MjData(self.model)
        self.n: int = n
        self.dt: float = float(sim.control_period)
        self._h = float(sim.physics_dt)
        self._substeps = sim.substeps
        self._seed = (int(sim.seed), int(seed) & 0xFFFF_FFFF_FFFF_FFFF)
        self._rng = np.random.default_rng(self._seed)
        lim = robot_cfg.limits
        self.q_min = np.array(lim.position_min, dtype=float)
        self.q_max = np.array(lim.position_max, dtype=float)
        self.tau_max = np.array(lim.torque_max, dtype=float)
        self._tau_clamp = self.tau_max * (1.0 + 1e-12)
        self._K = joint_vector(sim.joint_impedance.stiffness, n, "joint_impedance.stiffness")
        self._D = joint_vector(sim.joint_impedance.damping, n, "joint_impedance.damping")
        self._Kh = joint_vector(sim.hold.stiffness, n, "hold.stiffness")
        self._Dh = joint_vector(sim.hold.damping, n, "hold.damping")
        self._decel = joint_vector(sim.brake.deceleration, n, "brake.deceleration")
        self._has_friction = bool(np.any(joint_vector(sim.friction, n, "friction") > 0))
        self._qadr = self._sm.qpos_adr
        self._wrenches = ScriptedWrenches(self._sm, sim.wrenches)
        internal = None
        if sim.payload is not None:
            # The robot's own model: the same links without the payload it does not know.
            own = build_model(robot_cfg, sim.model_copy(update={"payload": None})).model
            internal = (own, mujoco.MjData(own))
        self._estimator = ExternalTorqueEstimator(n, sim.ext_torque_filter_hz, self._h, internal)
        self._pos_sensor = NoisySensor(n, sim.noise.position_std, sim.noise.position_quantum)
        self._tau_sensor = NoisySensor(n, sim.noise.torque_std, sim.noise.torque_quantum)
        self._late_after = sim.quality.late_fraction * self.dt
        self._op_mode = OperationMode[sim.operation_mode]
        self.session = FriSession(sim.quality, self.dt, self._log_now)
        self.counters: dict[str, int] = _counter_keys()
        self.events: list[tuple[float, str, str]] = []

        self._brake = BrakeProfile(n)
        self._brake_t0 = 0.0
        self._brake_T = 0.0
        z = np.zeros
        self._q_hold = z(n)
        self._q_lock = z(n)
        self._q_cmd = z(n)
        self._tau_cmd = z(n)
        self._rx_q = z(n)
        self._rx_tau = z(n)
        self._q_ref = z(n)
        self._v_ref = z(n)
        self._a_ref = z(n)
        self._ctrl = z(n)
        self._tmp = z(n)
        self._fric = z(n)
        self._tau_s = z(n)
        self._q_msr = z(n)
        self._tau_msr = z(n)
        self._ddq = z(n)
        self._tau_motor = z(n)
        self._tau_sensor_true = z(n)
        self._tau_ext_true = z(n)
        self._unclamped = z(n)
        self._vbuf = z(n)
        self._bbuf = np.zeros(n, dtype=bool)
        self._absv = np.zeros(self.model.nv)
        self._absq = np.zeros(self.model.nq)
        self._warn_count = self.data.warning.number  # a live view of MuJoCo's warning counters
        self._n_wrenches = len(self._wrenches)
        self._t_eval = 0.0
        self._k = 0
        self._safety = SafetyState.NORMAL
        self._drive = Drive.HOLD
        self._clamping = False
        self._diverged = ""
        self._warn_base = 0
        self._msg: MonitoringMessage | None = None
        self._clear_rx()
        self.reset(np.clip(np.zeros(n), self.q_min, self.q_max))

    # ------------------------------------------------------------------ bookkeeping

    @property
    def t(self) -> float:
        """Robot time of the current cycle [s] (rounded to the nanosecond time stamp)."""
        return round(self._k * self.dt, 9)

    @property
    def seq(self) -> int:
        """Sequence counter of the current cycle."""
        return self._k

    @property
    def safety_state(self) -> SafetyState:
        """Current safety state."""
        return self._safety

    @property
    def drive(self) -> Drive:
        """What the joint controller currently does."""
        return self._drive

    def _log(self, t: float, kind: str, detail: str) -> None:
        ev = self.events
        ev.append((t, kind, detail))
        if len(ev) > MAX_EVENTS:
            del ev[0]  # a list, sliced by the driver's status; its head goes in one short move
            self.counters["events_dropped"] += 1

    def _log_now(self, kind: str, detail: str) -> None:
        self._log(self.t, kind, detail)

    def _clear_rx(self) -> None:
        self._rx_any = False
        self._rx_valid = False
        self._rx_on_time = False
        self._rx_late = False
        self._rx_invalid = False

    def _warnings(self) -> int:
        w = self._warn_count
        total = 0
        for i in _BAD_WARNINGS:
            total += int(w[i])
        return total

    # ------------------------------------------------------------------ reset / session

    def reset(self, q0: FloatArray, dq0: FloatArray | None = None) -> None:
        """Put the robot at ``(q0, dq0)``, time 0, session IDLE, no stop, counters cleared.

        Args:
            q0: Joint positions [rad], shape (n,), within the position limits.
            dq0: Joint velocities [rad/s], shape (n,); default zero.

        Raises:
            ShapeError: Wrong shapes.
            PhriError: Non-finite values or ``q0`` outside the limits.
        """
        q0 = np.asarray(q0, dtype=float)
        check_shape("q0", q0, (self.n,))
        dq = np.zeros(self.n) if dq0 is None else np.asarray(dq0, dtype=float)
        check_shape("dq0", dq, (self.n,))
        if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(dq))):
            raise PhriError(f"reset: q0 and dq0 must be finite, got q0={q0}, dq0={dq}")
        if np.any(q0 < self.q_min) or np.any(q0 > self.q_max):
            raise PhriError(f"reset: q0 {q0} outside the position limits [{self.q_min}, {self.q_max}]")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._qadr] = q0
        d.qvel[:] = dq
        d.time = 0.0
        self._k = 0
        self._rng = np.random.default_rng(self._seed)
        self.session.reset()
        self.counters = _counter_keys()
        self.events.clear()
        self._safety = SafetyState.NORMAL
        self._clamping = False
        self._diverged = ""
        self._drive = Drive.HOLD
        np.copyto(self._q_cmd, q0)
        self._tau_cmd[:] = 0.0
        self._enter(Drive.HOLD, q0)
        self._clear_rx()
        self._msg = None
        self._set_ctrl()
        mujoco.mj_forward(m, d)
        d.xfrc_applied[:] = 0.0
        if self._wrenches.apply(0.0, d):
            mujoco.mj_forward(m, d)
        self._sensor_torque()
        self._estimator.reset(self._estimator.compute_raw(m, d, self._tau_s))
        self._record_truth(0.0)
        self._measure()
        self._warn_base = self._warnings()

    def connect(self) -> bool:
        """The client opens the FRI session: IDLE -> MONITORING_WAIT.

        Returns:
            False if a session was already open.
        """
        self._msg = None
        return self.session.connect()

    def request_commanding(self) -> bool:
        """The robot application starts the TORQUE overlay: MONITORING_READY -> COMMANDING_WAIT.

        Returns:
            True if the session moved to COMMANDING_WAIT; False (and an event) if refused: the
            session is not MONITORING_READY or a safety stop is active.
        """
        if self._safety != SafetyState.NORMAL:
            reason = f"safety state {self._safety.name}"
        else:
            reason = self.session.request_commanding()
        if reason:
            self._log_now("request_refused", reason)
            return False
        self._msg = None
        return True

    def trigger_stop(self, kind: SafetyState, reason: str = "requested") -> None:
        """Trigger a safety stop now (ends commanding).

        STOP1/STOP2 brake along the configured deceleration from the current state; STOP0 locks
        the brakes at once. A weaker stop than the active one is ignored; a stronger one
        escalates.

        Raises:
            PhriError: ``kind`` is not a stop.
        """
        kind = SafetyState(kind)
        if kind == SafetyState.NORMAL:
            raise PhriError("trigger_stop: expected STOP0, STOP1 or STOP2, got NORMAL")
        if _SEVERITY[kind] <= _SEVERITY[self._safety]:
            return
        self.counters["stops"] += 1
        self._msg = None
        self._log_now("stop", f"{kind.name}: {reason}")
        if self.session.end(f"{kind.name}: {reason}"):
            self.counters["session_ended"] += 1
        self._safety = kind
        d = self.data
        if kind == SafetyState.STOP0 or self._drive == Drive.LOCKED:
            self._enter(Drive.LOCKED, d.qpos[self._qadr])
        elif self._drive != Drive.BRAKING:
            self._brake_T = self._brake.start(
                d.qpos[self._qadr], d.qvel, self._decel, self.q_min, self.q_max, self.sim.brake.limit_margin
            )
            self._brake_t0 = self.t
            self._enter(Drive.BRAKING, d.qpos[self._qadr])

    def clear_stop(self) -> bool:
        """Acknowledge a finished stop: back to NORMAL, the drives hold the current position.

        Returns:
            False while still braking (nothing changes), else True.
        """
        if self._safety == SafetyState.NORMAL:
            return True
        if self._drive == Drive.BRAKING:
            return False
        self._msg = None
        self._log_now("stop_cleared", self._safety.name)
        self._safety = SafetyState.NORMAL
        self._enter(Drive.HOLD, self.data.qpos[self._qadr])
        return True

    def _enter(self, drive: Drive, q: FloatArray) -> None:
        """Switch the joint controller; ``q`` is the position to hold or lock."""
        b = self.model.actuator_biasprm
        if drive == Drive.HOLD:
            np.copyto(self._q_hold, q)
            b[:, 1] = -self._Kh
            b[:, 2] = -self._Dh
        elif drive == Drive.IMPEDANCE:
            b[:, 1] = -self._K
            b[:, 2] = -self._D
        elif drive == Drive.BRAKING:
            b[:, 1] = -self._Kh
            b[:, 2] = -self._Dh
        else:
            np.copyto(self._q_lock, q)
            b[:, 1] = 0.0
            b[:, 2] = 0.0
            self.data.qvel[:] = 0.0
        if drive != self._drive:
            self._log_now("drive", f"{self._drive.name}->{drive.name}")
        self._drive = drive

    # ------------------------------------------------------------------ FRI messages

    def monitoring(self) -> MonitoringMessage:
        """The monitoring message of the current cycle.

        The same object until `step` or a change of session or safety state within the cycle
        (`connect`, `request_commanding`, `trigger_stop`, `clear_stop`); its ``seq`` is the cycle's.
        """
        if self._msg is None:
            self._msg = self._build_message()
        return self._msg

    def _commanded_position(self, out: FloatArray) -> FloatArray:
        if self._drive == Drive.IMPEDANCE:
            np.copyto(out, self._q_cmd)
        elif self._drive == Drive.HOLD:
            np.copyto(out, self._q_hold)
        elif self._drive == Drive.LOCKED:
            np.copyto(out, self._q_lock)
        else:
            self._brake.sample(self.t - self._brake_t0, out, self._v_ref, self._a_ref)
        return out

    def _build_message(self) -> MonitoringMessage:
        ns = round(self._k * self.dt * 1e9)
        sec, nsec = divmod(ns, 1_000_000_000)
        a = np.empty((6, self.n))  # one block for the message's own vectors (one allocation)
        q_msr, tau_msr, q_c, tau_c, tau_ext, q_ipo = a
        self._commanded_position(q_c)
        v = np.abs(np.subtract(q_c, self._q_msr, out=self._vbuf), out=self._vbuf)
        dev = float(np.maximum.reduce(v)) if self.n else 0.0
        tracking = 1.0 - min(1.0, dev / self.sim.position_guard)
        np.copyto(q_msr, self._q_msr)
        np.copyto(tau_msr, self._tau_msr)
        if self._drive == Drive.IMPEDANCE:
            np.copyto(tau_c, self._tau_cmd)
        else:
            tau_c.fill(0.0)
        np.copyto(tau_ext, self._estimator.value)
        np.copyto(q_ipo, q_c)
        return MonitoringMessage(
            seq=self._k,
            time_sec=int(sec),
            time_nsec=int(nsec),
            sample_time=self.dt,
            session_state=self.session.state,
            quality=self.session.quality,
            safety_state=self._safety,
            drive_state=DriveState.OFF if self._drive == Drive.LOCKED else DriveState.ACTIVE,
            operation_mode=self._op_mode,
            control_mode=ControlMode.JOINT_IMPEDANCE,
            command_mode=ClientCommandMode.TORQUE,
            tracking_performance=tracking,
            measured_position=q_msr,
            measured_torque=tau_msr,
            commanded_position=q_c,
            commanded_torque=tau_c,
            external_torque=tau_ext,
            ipo_position=q_ipo,
        )

    def _reject(self, reason: str, detail: str) -> bool:
        self.counters["rejected"] += 1
        self.counters[f"rejected_{reason}"] += 1
        self._log_now("reject", f"{reason}: {detail}")
        return False

    def command(self, msg: CommandMessage | object, latency: float = 0.0) -> bool:
        """The client's reply to the current cycle.

        Args:
            msg: The command; ``seq`` must be the current cycle's, ``joint_position`` and
                ``torque`` shape (n,), finite, within the position and torque limits.
            latency: Declared arrival latency [s]; a reply later than
                ``quality.late_fraction · dt`` is applied but graded LATE.

        Returns:
            True if accepted. A rejected command is counted (``rejected_<reason>``), logged and
            never applied; a reply for an earlier cycle also counts as late.
        """
        if self.session.state == SessionState.IDLE:
            return self._reject("session", "no FRI session (IDLE)")
        self._rx_any = True
        if not isinstance(msg, CommandMessage):
            self._rx_invalid = True
            return self._reject("type", f"expected CommandMessage, got {type(msg).__name__}")
        seq = msg.seq
        if not isinstance(seq, int | np.integer) or int(seq) != self._k:
            if isinstance(seq, int | np.integer) and int(seq) < self._k:
                self._rx_late = True  # a reply to an earlier cycle
                self.counters["late"] += 1
            else:
                self._rx_invalid = True
            return self._reject("seq", f"got {seq!r}, expected {self._k}")
        try:
            q = np.asarray(msg.joint_position, dtype=float)
            tau = np.asarray(msg.torque, dtype=float)
        except (TypeError, ValueError) as exc:
            self._rx_invalid = True
            return self._reject("type", f"arrays not numeric: {exc}")
        if q.shape != (self.n,) or tau.shape != (self.n,):
            self._rx_invalid = True
            return self._reject("length", f"expected ({self.n},), got {q.shape} and {tau.shape}")
        b, v = self._bbuf, self._vbuf
        if not (_all(np.isfinite(q, out=b)) and _all(np.isfinite(tau, out=b))):
            self._rx_invalid = True
            return self._reject("non_finite", "joint_position or torque not finite")
        if _any(np.greater(np.abs(tau, out=v), self.tau_max, out=b)):
            self._rx_invalid = True
            i = int(np.argmax(np.abs(tau) - self.tau_max))
            return self._reject("torque_range", f"joint {i}: |{tau[i]:.6g}| > {self.tau_max[i]:.6g} Nm")
        if _any(np.less(q, self.q_min, out=b)) or _any(np.greater(q, self.q_max, out=b)):
            self._rx_invalid = True
            i = int(np.argmax(np.maximum(self.q_min - q, q - self.q_max)))
            return self._reject(
                "position_range",
                f"joint {i}: {q[i]:.6g} outside [{self.q_min[i]:.6g}, {self.q_max[i]:.6g}] rad",
            )
        np.copyto(self._rx_q, q)
        np.copyto(self._rx_tau, tau)
        self._rx_valid = True
        if latency <= self._late_after:
            self._rx_on_time = True
        else:
            self._rx_late = True
            self.counters["late"] += 1
        return True

    def hold_command(self, msg: MonitoringMessage | None = None) -> CommandMessage:
        """A reply that commands the measured position and zero overlay torque."""
        msg = self.monitoring() if msg is None else msg
        q = np.clip(msg.measured_position, self.q_min, self.q_max)
        return CommandMessage(seq=msg.seq, joint_position=q, torque=np.zeros(self.n))

    def run_until_commanding(self, max_cycles: int = 2000) -> int:
        """Connect and answer with hold commands until COMMANDING_ACTIVE.

        Requests commanding as soon as the session is MONITORING_READY.

        Returns:
            The number of cycles stepped.

        Raises:
            SessionError: Not COMMANDING_ACTIVE within ``max_cycles``.
        """
        if self.session.state == SessionState.IDLE:
            self.connect()
        for i in range(max_cycles + 1):
            msg = self.monitoring()
            if msg.session_state == SessionState.COMMANDING_ACTIVE:
                return i
            if i == max_cycles:
                break
            if msg.session_state == SessionState.MONITORING_READY:
                self.request_commanding()
            self.command(self.hold_command(msg))
            self.step()
        raise SessionError(
            f"session not COMMANDING_ACTIVE after {max_cycles} cycles: {self.session.state.name}, "
            f"quality {self.session.quality.name}, safety {self._safety.name}"
        )

    # ------------------------------------------------------------------ the cycle

    def _grade(self) -> ReplyGrade:
        if self._rx_on_time:
            return ReplyGrade.OK
        if self._rx_late:
            return ReplyGrade.LATE
        if self._rx_invalid:
            return ReplyGrade.INVALID
        return ReplyGrade.MISSED

    def step(self) -> None:
        """Advance one send period: grade the reply, run the session, simulate, measure.

        Raises:
            SimulationDiverged: Non-finite or absurd joint state (also on every later call
                until `reset`).
        """
        if self._diverged:
            raise SimulationDiverged(self._diverged)
        grade = self._grade()
        if self.session.state != SessionState.IDLE and grade == ReplyGrade.MISSED:
            self.counters["missed"] += 1
        wait_ok = False
        if self.session.state == SessionState.COMMANDING_WAIT and self._rx_valid:
            wait_ok = bool(np.max(np.abs(self._rx_q - self._q_msr)) <= self.sim.quality.wait_tolerance)
        res = self.session.end_cycle(grade, self._rx_any, wait_ok)
        if res.ended_commanding:
            self.counters["session_ended"] += 1
            self.trigger_stop(SafetyState.STOP1, f"session ended: {res.reason}")
        if self.session.commanding:
            if self._rx_valid:
                np.copyto(self._q_cmd, self._rx_q)
                np.copyto(self._tau_cmd, self._rx_tau)
            if res.became_active:
                self._enter(Drive.IMPEDANCE, self._q_cmd)
            dev = np.abs(np.subtract(self._q_cmd, self._q_msr, out=self._vbuf), out=self._vbuf)
            if _any(np.greater(dev, self.sim.position_guard, out=self._bbuf)):
                i = int(np.argmax(dev))
                self.counters["position_guard"] += 1
                guard = self.sim.position_guard
                self.trigger_stop(
                    SafetyState.STOP1,
                    f"position guard: joint {i}: |q_cmd - q_msr| = {dev[i]:.4g} > {guard:.4g} rad",
                )
        self._set_ctrl()
        t0 = self.t
        clamped = False
        for i in range(self._substeps):
            clamped |= self._physics_step(t0 + i * self._h, last=i == self._substeps - 1)
        self._k += 1
        self.counters["steps"] += 1
        if clamped:
            self.counters["torque_clamped"] += 1
            if not self._clamping:
                self._log_now("torque_clamp", "total drive torque clamped at the hardware limits")
        self._clamping = clamped
        self._check_divergence()
        if self._drive == Drive.BRAKING:
            self._check_standstill()
        self._measure()
        self._clear_rx()
        self._msg = None

    def _set_ctrl(self) -> None:
        ctrl = self.data.ctrl
        if self._drive == Drive.HOLD:
            np.multiply(self._Kh, self._q_hold, out=ctrl)
        elif self._drive == Drive.IMPEDANCE:
            np.multiply(self._K, self._q_cmd, out=ctrl)
            ctrl += self._tau_cmd
        elif self._drive == Drive.LOCKED:
            ctrl[:] = 0.0

    def _physics_step(self, t: float, last: bool) -> bool:
        """One physics step from time ``t``; returns True if the drive torque was clamped."""
        m, d = self.model, self.data
        mujoco.mj_step1(m, d)
        d.xfrc_applied[:] = 0.0
        if self._n_wrenches:
            self._wrenches.apply(t, d)
        if self._drive == Drive.BRAKING:
            self._brake.sample(t - self._brake_t0, self._q_ref, self._v_ref, self._a_ref)
            mujoco.mj_mulM(m, d, self._ctrl, self._a_ref)
            np.multiply(self._Kh, self._q_ref, out=self._tmp)
            self._ctrl += self._tmp
            np.multiply(self._Dh, self._v_ref, out=self._tmp)
            self._ctrl += self._tmp
            np.copyto(d.ctrl, self._ctrl)
        mujoco.mj_step2(m, d)
        u = np.add(d.actuator_force, d.qfrc_gravcomp, out=self._unclamped)
        clamped = bool(_any(np.greater(np.abs(u, out=u), self._tau_clamp, out=self._bbuf)))
        self._sensor_torque()
        # The estimator sees the torque transmitted before any brake acts: with the brakes locked
        # (q̈ = 0 in fact) M·0 + b - (τ_s - M q̈_free) equals M q̈_free + b - τ_s.
        self._estimator.update(m, d, self._tau_s)
        if self._drive == Drive.LOCKED:
            d.qpos[self._qadr] = self._q_lock
            d.qvel[:] = 0.0
        if last:
            self._record_truth(t)
        return clamped

    def _sensor_torque(self) -> None:
        """Link-side torque ``τ_s = τ_act + τ_damper + τ_friction`` into ``_tau_s``."""
        d = self.data
        np.add(d.qfrc_actuator, d.qfrc_damper, out=self._tau_s)
        if self._has_friction:
            self._fric[:] = 0.0
            nefc = d.nefc
            if nefc:
                sel = d.efc_type[:nefc] == _FRICTION_DOF
                np.add.at(self._fric, d.efc_id[:nefc][sel], d.efc_force[:nefc][sel])
            self._tau_s += self._fric

    def _record_truth(self, t_eval: float) -> None:
        m, d = self.model, self.data
        self._t_eval = t_eval
        np.copyto(self._ddq, d.qacc)
        np.copyto(self._tau_sensor_true, self._tau_s)
        if self._drive == Drive.LOCKED:
            self._tau_motor[:] = 0.0
            mujoco.mj_mulM(m, d, self._tmp, d.qacc)
            self._tau_sensor_true -= self._tmp
        else:
            np.copyto(self._tau_motor, d.qfrc_actuator)
        if self._n_wrenches:
            self._wrenches.joint_torque(t_eval, m, d, self._tau_ext_true)
        else:
            self._tau_ext_true[:] = 0.0

    def _measure(self) -> None:
        self._pos_sensor.measure(self.data.qpos[self._qadr], self._rng, self._q_msr)
        self._tau_sensor.measure(self._tau_sensor_true, self._rng, self._tau_msr)

    def _check_divergence(self) -> None:
        d = self.data
        lim = self.sim.divergence
        problem = ""
        v = float(np.maximum.reduce(np.abs(d.qvel, out=self._absv)))
        q = float(np.maximum.reduce(np.abs(d.qpos, out=self._absq)))
        if not (math.isfinite(v) and math.isfinite(q)):
            problem = "non-finite joint state"
        elif v > lim.max_velocity:
            problem = f"|dq| = {v:.4g} rad/s > {lim.max_velocity:.4g}"
        elif q > lim.max_position:
            problem = f"|q| = {q:.4g} rad > {lim.max_position:.4g}"
        elif self._warnings() != self._warn_base:
            problem = "MuJoCo reported a bad qacc/qpos/qvel/ctrl"
        if problem:
            self._diverged = f"t = {self.t:.6f} s: {problem}"
            self._log_now("diverged", problem)
            raise SimulationDiverged(self._diverged)

    def _check_standstill(self) -> None:
        elapsed = self.t - self._brake_t0
        if elapsed + 1e-12 < self._brake_T:
            return
        speed = float(np.max(np.abs(self.data.qvel))) if self.n else 0.0
        cfg = self.sim.brake
        if speed > cfg.standstill_velocity and elapsed < self._brake_T + cfg.settle_time:
            return
        q = self.data.qpos[self._qadr]
        if self._safety == SafetyState.STOP2:
            self._log_now("standstill", f"STOP2: drives hold (|dq| was {speed:.3g} rad/s)")
            self._enter(Drive.HOLD, q)
        else:
            self._log_now("standstill", f"{self._safety.name}: brakes locked (|dq| was {speed:.3g} rad/s)")
            self._enter(Drive.LOCKED, q)

    # ------------------------------------------------------------------ ground truth

    def truth(self) -> GroundTruth:
        """The ground truth after the last step (copies; for evaluation only)."""
        d = self.data
        return GroundTruth(
            t=self.t,
            q=d.qpos[self._qadr].copy(),
            dq=d.qvel.copy(),
            ddq=self._ddq.copy(),
            tau_motor=self._tau_motor.copy(),
            tau_sensor=self._tau_sensor_true.copy(),
            tau_ext_true=self._tau_ext_true.copy(),
            wrenches=tuple(self._wrenches.applied(self._t_eval, d)),
            t_eval=self._t_eval,
        )


__all__ = ["REJECT_REASONS", "Drive", "MujocoFriRobot"]
