"""The driver process: the emulated LBR (`MujocoFriRobot`) on the bus.

Every cycle the driver publishes the monitoring message (with its sequence counter) on
``<cell>/<robot>/fri/state``, waits for the command that reflects the counter on
``.../fri/command``, hands it to the robot with its measured latency (the robot grades quality
from it and runs the FRI session), steps the physics and publishes ground truth on
``.../sim/truth`` (evaluation only).

Timing modes:

- ``realtime``: the driver is the clock. Cycle k starts at ``t0 + k·dt`` on the wall clock; the
  command is awaited until ``reply_window·dt`` after the state's publication; a later one arrives
  in the next cycle and counts as late. An overrun of more than a few periods re-synchronises the clock
  (counted).
- ``lockstep``: the driver publishes cycle k and steps only when the command for k arrived
  (re-sending the state if the controller seems to have missed it), so the run is deterministic
  and as fast as both processes allow. Before the first cycle it waits for the controller. A
  controller that is gone or stalled (heartbeat) does not block it: those cycles count as
  missed and run at real time.

Own motion (``motion: own``, a second robot as obstacle): the driver runs the scenario's
controller itself, in its own loop, and applies its command at once (latency 0); there is no
controller process, and commands on the bus are counted (``foreign_commands``) and ignored. In
realtime it paces against the wall clock like any driver. In lockstep it steps with the cell's
bus-commanded robots: after publishing its state of robot time t it waits until each of them
published its state of t + dt (their cycle t is done, so the geometry process paired both
robots' states of t), then steps; a robot whose states stop for ``lockstep_timeout`` no longer
holds it back (it then runs at real time). Its controller cannot take critical points from the
bus (a robot on its own motion does not avoid).

The session is started the way a robot application would: the driver connects the FRI session
at start (and again when a client answers an IDLE robot), and with ``auto_command`` requests
the TORQUE overlay when the session is MONITORING_READY, after acknowledging a finished safety
stop. The session is bound to the first client that commands it (the Zenoh session id each
controller attaches to its commands): commands of any other client are counted
(``foreign_commands``) and ignored until the session ends.

Ground-truth layout (little endian) after the common 32-byte header (type TRUTH, n joints,
sequence = cycle, stamp = robot time [ns])::

    size      field
    1, 1, 1, 1  safety state, drive (`drivers.mujoco_fri.Drive`), session state, quality
    4           reserved
    5 × 8n      q [rad], q̇ [rad/s], q̈ [rad/s²], drive torque incl. gravity [Nm], Σ Jᵀ F [Nm]
"""

from __future__ import annotations

import logging
import math
import os
import struct
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from drivers.fri.protocol import ConnectionQuality, MonitoringMessage, SafetyState, SessionState
from drivers.fri.wire import (
    HEADER_SIZE,
    CommandDecoder,
    DecodeError,
    DecodeStats,
    MessageType,
    MonitoringEncoder,
    decode_monitoring,
    pack_header,
    read_header,
)
from drivers.mujoco_fri import Drive, MujocoFriRobot
from service.bus.heartbeat import PeerState, PeerWatch
from service.bus.inbox import Inbox
from service.bus.presence import Presence
from service.bus.session import close_session, open_session, undeclare
from service.config.cell import CellConfig, Mode, RobotEntry, RobotSetup
from service.constraints.bus_source import BusCriticalPointSource
from service.constraints.obstacle import ObstacleConstraint
from service.control.build import build_controller
from service.control.controller import Controller
from service.errors import PhriError, SimulationDiverged
from service.model.snapshot import FloatArray
from service.nodes.cycle_log import DRIVER_FIELDS, CycleLog
from service.nodes.gc_guard import GcGuard
from service.nodes.host_steal import StealWatch
from service.nodes.host_tuning import log_advice
from service.nodes.process import (
    StopFlag,
    bus_threads_pinned,
    pin_cpus,
    set_rt_priority,
    set_timer_slack,
    sleep_until,
)
from service.nodes.stats import TimingLog, write_exit_files
from service.scenario.recording import Recording

log = logging.getLogger(__name__)

_TRUTH_FIXED = struct.Struct("<BBBBI")
_TRUTH_ARRAYS = 5
_HOUSEKEEPING = 0.005
_RESEND = 0.05
RESYNC_PERIODS = 5
"""Realtime: periods behind the wall clock after which the driver re-synchronises its ticks."""


def truth_size(n: int) -> int:
    """Encoded size [bytes] of a ground-truth message for ``n`` joints."""
    return HEADER_SIZE + _TRUTH_FIXED.size + 8 * _TRUTH_ARRAYS * n


@dataclass(slots=True)
class TruthMessage:
    """Decoded ground truth (arrays shape (n,); see the module docstring for units)."""

    robot_id: int
    seq: int
    t: float
    safety_state: SafetyState
    drive: Drive
    session_state: SessionState
    quality: ConnectionQuality
    q: FloatArray
    dq: FloatArray
    ddq: FloatArray
    tau_motor: FloatArray
    tau_ext: FloatArray


class TruthEncoder:
    """Encodes ground truth into one reused buffer."""

    def __init__(self, robot_id: int, n: int) -> None:
        self.robot_id, self.n = robot_id, n
        self.buf = bytearray(truth_size(n))
        self.arrays = np.frombuffer(self.buf, dtype="<f8", offset=HEADER_SIZE + _TRUTH_FIXED.size).reshape(
            _TRUTH_ARRAYS, n
        )

    def encode(self, robot: MujocoFriRobot, seq: int) -> bytearray:
        """Encode the robot's current ground truth as cycle ``seq``."""
        tr = robot.truth()
        pack_header(self.buf, MessageType.TRUTH, self.robot_id, self.n, seq, round(tr.t * 1e9))
        _TRUTH_FIXED.pack_into(self.buf, HEADER_SIZE, int(robot.safety_state), int(robot.drive),
                               int(robot.session.state), int(robot.session.quality), 0)
        a = self.arrays
        a[0], a[1], a[2], a[3], a[4] = tr.q, tr.dq, tr.ddq, tr.tau_motor, tr.tau_ext_true
        return self.buf


def decode_truth(data: bytes | bytearray | memoryview, *, n: int | None = None,
                 robot_id: int | None = None) -> TruthMessage:
    """Decode and validate a ground-truth message.

    Raises:
        DecodeError: Reasons as in `drivers.fri.wire`.
    """
    rid, nj, seq, stamp = read_header(data, MessageType.TRUTH, n=n, robot_id=robot_id)
    if len(data) != truth_size(nj):
        raise DecodeError("bad_length", f"expected {truth_size(nj)} bytes for {nj} joints, got {len(data)}")
    saf, drv, ses, qual, _r = _TRUTH_FIXED.unpack_from(data, HEADER_SIZE)
    try:
        enums = SafetyState(saf), Drive(drv), SessionState(ses), ConnectionQuality(qual)
    except ValueError as exc:
        raise DecodeError("bad_enum", str(exc)) from None
    a = np.frombuffer(data, dtype="<f8", offset=HEADER_SIZE + _TRUTH_FIXED.size).reshape(_TRUTH_ARRAYS, nj)
    if not np.isfinite(a).all():
        raise DecodeError("non_finite", "truth vectors contain NaN or inf")
    a = a.astype(np.float64)
    return TruthMessage(rid, seq, stamp * 1e-9, *enums, a[0], a[1], a[2], a[3], a[4])


@dataclass(slots=True)
class _Leader:
    """Lockstep, own motion: a bus-commanded robot of the cell this one steps with."""

    entry: RobotEntry
    robot_id: int
    inbox: Inbox
    time: float = -math.inf
    """Robot time of its newest state [s]."""
    arrived: float = 0.0
    """When that state arrived (``time.perf_counter()``) [s]."""
    seen: bool = False
    lost: bool = False


@dataclass(slots=True)
class DriverCounters:
    """What the driver counts on top of the robot's own counters.

    Attributes:
        cycles: Cycles stepped.
        commanding_cycles: Cycles since the first COMMANDING_ACTIVE message.
        replies: Commands for the current cycle received in time to be applied.
        stale_replies: Commands for an earlier cycle (arrived after their cycle ended).
        missed: Cycles without a usable reply.
        resent: Lockstep: states published again because no reply came.
        overruns: Realtime: cycles that started more than a period late.
        resyncs: Realtime: clock re-synchronisations after long overruns.
        connects: FRI session (re)connections.
        recoveries: Safety stops acknowledged to start a new session.
        foreign_commands: Valid commands from a client other than the one the FRI session is
            bound to, or any command to a robot on its own motion (ignored: never handed to the
            robot).
        bindings: Times the FRI session was bound to a client.
        follow_lost: Lockstep, own motion: times a bus-commanded robot's states stopped for
            ``lockstep_timeout`` (this robot then ran on at real time).
    """

    cycles: int = 0
    commanding_cycles: int = 0
    replies: int = 0
    stale_replies: int = 0
    missed: int = 0
    resent: int = 0
    overruns: int = 0
    resyncs: int = 0
    connects: int = 0
    recoveries: int = 0
    foreign_commands: int = 0
    bindings: int = 0
    follow_lost: int = 0
    errors: list[str] = field(default_factory=list)


class DriverNode:
    """The driver process of one robot.

    Args:
        cell: The cell.
        setup: The robot, with its scenario loaded.
        mode: Timing mode (default: the cell's).
        cycles: Stop after this many commanding cycles (default: the cell's ``duration``, else
            run until stopped).
        record: Write a ``series.npz`` of the commanding cycles here on exit (needs a bound on
            the cycles).
        latency_log: Write every reply latency [µs] here (``.npy``) on exit.
        summary: Write the final status (JSON) here on exit.
        cycle_log: Write one row per cycle (`service.nodes.cycle_log.DRIVER_FIELDS`) here
            (``.npy``) on exit.
        cycle_capacity: Rows the cycle log keeps [cycles].
    """

    def __init__(self, cell: CellConfig, setup: RobotSetup, *, mode: Mode | None = None,
                 cycles: int | None = None, record: Path | None = None,
                 latency_log: Path | None = None, summary: Path | None = None,
                 cycle_log: Path | None = None, cycle_capacity: int = 1_200_000) -> None:
        self.cell = cell
        self.setup = setup
        self.mode: Mode = mode or cell.timing.mode
        self.dt = setup.dt
        if cycles is None and cell.duration is not None:
            cycles = math.ceil(cell.duration / self.dt - 1e-9)
        if record is not None and cycles is None:
            raise PhriError("driver: --record needs a bound on the run (--cycles or the cell's duration)")
        self.max_cycles = cycles
        self.record_path = record
        self.latency_path = latency_log
        self.summary_path = summary
        self.quality_cycles = [0] * len(ConnectionQuality)
        self.session_cycles = [0] * len(SessionState)
        self.wall_first_active = math.nan
        self.wall_end = math.nan
        self.counters = DriverCounters()
        self.gc = GcGuard()
        self.steal = StealWatch(setup.entry.driver.cpu)
        self.stats = DecodeStats()
        self.latency = TimingLog(keep_all=latency_log is not None)
        self.cycle_path = cycle_log
        self.cycle_log = None if cycle_log is None else CycleLog(DRIVER_FIELDS, cycle_capacity)
        self._reply_t = math.nan
        self._reply_sent = math.nan
        self.robot = MujocoFriRobot(setup.robot, setup.scenario.sim, seed=setup.scenario.seed)
        self._first_active_t: float | None = None
        self._controller = PeerState.UNKNOWN
        self._client_seen = False
        self._last_msg: MonitoringMessage | None = None
        self._cmd_tau = np.zeros(self.robot.n)
        self._got = False
        self._latency_us = 0.0
        self._recording = False
        self._client: bytes | None = None
        self._bound_state = SessionState.IDLE
        self._state_enc = MonitoringEncoder(self.robot.n, setup.id)
        self._cmd_dec = CommandDecoder(self.robot.n, setup.id)
        self.own: Controller | None = self._own_controller() if setup.entry.motion == "own" else None
        self._leaders: list[_Leader] = []
        self._zero_ext = np.zeros(self.robot.n)

    def _own_controller(self) -> Controller:
        """The controller of a robot on its own motion (run in this process).

        Raises:
            PhriError: Its stack takes critical points from the bus.
        """
        ctrl = build_controller(self.setup.scenario.controller, self.setup.robot, self.dt)
        fed = [c.name for c in ctrl.constraints
               if isinstance(c, ObstacleConstraint) and isinstance(c.source, BusCriticalPointSource)]
        if fed:
            raise PhriError(f"robot {self.setup.entry.name}: motion 'own' runs its controller in the driver, "
                            f"which takes no critical points from the bus (constraints {fed}); use "
                            "motion 'bus' for a robot that avoids")
        return ctrl

    # ------------------------------------------------------------------ status

    def status(self) -> dict[str, Any]:
        """The status answered on ``<cell>/<robot>/driver/status``."""
        msg = self._last_msg
        c = self.counters
        late = self.robot.counters.get("late", 0)
        return {
            "role": "driver",
            "robot": self.setup.entry.name,
            "pid": os.getpid(),
            "mode": self.mode,
            "seq": None if msg is None else msg.seq,
            "session_state": self.robot.session.state.name,
            "quality": self.robot.session.quality.name,
            "safety_state": self.robot.safety_state.name,
            "drive": self.robot.drive.name,
            "cycles": c.cycles,
            "commanding_cycles": c.commanding_cycles,
            "replies": c.replies,
            "missed": c.missed,
            "stale_replies": c.stale_replies,
            "late_fraction": late / c.cycles if c.cycles else 0.0,
            "overruns": c.overruns,
            "resyncs": c.resyncs,
            "resent": c.resent,
            "connects": c.connects,
            "recoveries": c.recoveries,
            "foreign_commands": c.foreign_commands,
            "bindings": c.bindings,
            "client": None if self._client is None else self._client.decode(errors="replace"),
            "latency_us": self.latency.summary(),
            "quality_cycles": {q.name: self.quality_cycles[q] for q in ConnectionQuality},
            "session_cycles": {st.name: self.session_cycles[st] for st in SessionState},
            "wall_first_active": self.wall_first_active,
            "wall_end": self.wall_end,
            "decode": {"accepted": self.stats.accepted, "rejected": dict(self.stats.rejected)},
            "robot_counters": dict(self.robot.counters),
            "controller": "OWN" if self.own is not None else self._controller.name,
            "follow_lost": c.follow_lost,
            "events": [f"{t:.3f} {k}: {d}" for t, k, d in self.robot.events[-10:]],
            "gc": self.gc.summary(),
            "steal": self.steal.summary(),
            "errors": c.errors[-10:],
        }

    # ------------------------------------------------------------------ run

    def run(self, stop: StopFlag) -> int:
        """Run until stopped or the cycle bound; returns the exit code (0 ok)."""
        set_timer_slack()
        # Lockstep with polling: pin only this thread (after the session is open), so Zenoh's
        # threads use any CPU: measured faster than all of them on the polling thread's CPU
        # (2.3 against 2.0 times real time); blocking waits are faster with everything pinned.
        threads_only = self.mode == "lockstep" and self.cell.timing.spin > 0.0
        if not threads_only:
            pin_cpus(self.setup.entry.driver.cpu)
        if self.mode == "realtime":  # lockstep holds the CPU: real-time throttling would stall it
            set_rt_priority(self.setup.entry.driver.rt_priority)
            log_advice(log)
        scen = self.setup.scenario
        q0 = np.array(scen.initial.q, dtype=float)
        dq0 = None if scen.initial.dq is None else np.array(scen.initial.dq, dtype=float)
        robot = self.robot
        robot.reset(q0, dq0)
        if self.own is not None:
            self.own.velocity.reset(q0, dq0)
        robot.connect()
        self.counters.connects += 1
        keys = self.setup.keys
        timing = self.cell.timing
        proc = self.setup.entry.driver
        with bus_threads_pinned(proc.cpu, proc.bus_cpu, threads_only=threads_only):
            session = open_session(self.cell.driver_bus(self.setup.entry))
        state_pub = session.declare_publisher(keys.state, express=True)
        truth_pub = session.declare_publisher(keys.truth)
        inbox = Inbox(session, keys.command, capacity=64, keep_newest=False)
        presence = Presence(session, keys.process("driver"), self.status, robot_id=self.setup.id,
                            heartbeat_period=timing.heartbeat_period)
        watch = PeerWatch(session, keys.process("controller"), timeout=timing.heartbeat_timeout)
        if self.own is not None and self.mode == "lockstep":
            self._leaders = [_Leader(r, self.cell.robot_id(r), Inbox(session, self.cell.keys(r).state,
                                                                      capacity=8))
                             for r in self.cell.robots if r.motion == "bus"]
        rec = None if self.record_path is None or self.max_cycles is None else Recording(self.max_cycles)
        truth_enc = TruthEncoder(self.setup.id, robot.n)
        log.info("driver %s up: %s mode, dt %.4g s, listening on %s", self.setup.entry.name, self.mode,
                 self.dt, self.cell.driver_bus(self.setup.entry).listen)
        self.gc.freeze()
        code = 0
        try:
            if self.mode == "lockstep" and self.own is None:
                self._wait_for_controller(stop, presence, watch, state_pub)
            elif self._leaders:
                self._wait_for_leaders(stop, presence)
            code = self._loop(stop, state_pub, truth_pub, inbox, presence, watch, rec, truth_enc)
        except SimulationDiverged as exc:
            self.counters.errors.append(f"simulation diverged: {exc}")
            log.error("simulation diverged: %s", exc)
            code = 3
        except Exception as exc:
            self.counters.errors.append(f"{type(exc).__name__}: {exc}")
            log.exception("driver loop failed")
            code = 1
        finally:
            self.wall_end = time.perf_counter()
            write_exit_files(self.summary_path, self.status)
            if robot.session.commanding or robot.drive == Drive.IMPEDANCE:
                self._brake_to_rest("driver shutdown")
            if rec is not None and self.record_path is not None:
                self.record_path.parent.mkdir(parents=True, exist_ok=True)
                rec.save(self.record_path)
                log.info("recorded %d cycles to %s", rec.rows, self.record_path)
            if self.latency_path is not None:
                self.latency_path.parent.mkdir(parents=True, exist_ok=True)
                np.save(self.latency_path, self.latency.all())
            if self.cycle_log is not None and self.cycle_path is not None:
                self.cycle_log.save(self.cycle_path)
            presence.tick()
            for leader in self._leaders:
                leader.inbox.close()
            watch.close()
            presence.close()
            inbox.close()
            undeclare(state_pub, truth_pub)
            close_session(session)
            self.gc.close()
            log.info("driver %s stopped (%s): %s", self.setup.entry.name, stop.name or "done",
                     {k: v for k, v in self.status().items() if k in ("cycles", "missed", "session_state")})
        return code

    def _wait_for_controller(self, stop: StopFlag, presence: Presence, watch: PeerWatch,
                             state_pub: Any) -> None:
        """Lockstep: wait until the controller beats and subscribes to the state."""
        log.info("lockstep: waiting for the controller")
        while not stop:
            now = time.perf_counter()
            presence.tick(now)
            self._controller = watch.update(now)
            beating = self._controller == PeerState.ALIVE and watch.last_beat is not None
            if beating and state_pub.matching_status:
                return
            time.sleep(0.005)

    def _loop(self, stop: StopFlag, state_pub: Any, truth_pub: Any, inbox: Inbox, presence: Presence,
              watch: PeerWatch, rec: Recording | None, truth_enc: TruthEncoder) -> int:
        robot = self.robot
        c = self.counters
        dt = self.dt
        lockstep = self.mode == "lockstep"
        timing = self.cell.timing
        window = timing.reply_window * dt
        truth_every = self.setup.entry.truth_every
        auto = self.setup.entry.auto_command
        next_house = 0.0
        tick = time.perf_counter()
        pending: MonitoringMessage | None = None  # lockstep: the last cycle, booked after the next publish
        clog = self.cycle_log

        def after(prev: MonitoringMessage) -> None:
            """Book-keeping of a finished cycle.

            Realtime: right after its step, off the reply's latency path (with the controller on
            the same CPU, work done while it computes delays its answer). Lockstep: after the
            next state's publication, while the controller computes (off the serial chain of
            state, compute, reply, step).
            """
            if rec is not None and self._recording and rec.rows < rec.capacity:
                self._record(rec, prev)
            if truth_every and c.cycles % truth_every == 0:
                truth_pub.put(bytes(truth_enc.encode(robot, robot.seq)))

        while not stop:
            if self.max_cycles is not None and c.commanding_cycles >= self.max_cycles:
                break
            if robot.session.state == SessionState.IDLE and self._client_seen:
                robot.connect()
                c.connects += 1
            self._client_seen = False
            msg = robot.monitoring()
            self._unbind_on_session_end(msg.session_state)
            self._last_msg = msg
            if auto and msg.session_state == SessionState.MONITORING_READY:
                if robot.safety_state != SafetyState.NORMAL and robot.clear_stop():
                    c.recoveries += 1
                robot.request_commanding()
            if msg.session_state == SessionState.COMMANDING_ACTIVE and self._first_active_t is None:
                self._first_active_t = msg.time
                self.wall_first_active = time.perf_counter()
            self.quality_cycles[msg.quality] += 1
            self.session_cycles[msg.session_state] += 1
            payload = self._state_enc.encode(msg)  # reused buffer: valid until the next cycle
            t_pub = time.perf_counter()
            state_pub.put(payload)
            if self.own is not None:
                got = self._own_command(self.own, msg)
                if lockstep:
                    self._follow(stop, msg, presence)
            elif lockstep:
                if pending is not None:
                    after(pending)
                    pending = None
                now = time.perf_counter()
                if now >= next_house:
                    next_house = now + _HOUSEKEEPING
                    presence.tick(now)
                    self._controller = watch.update(now)
                    self.steal.update(now)
                got = self._await_lockstep(stop, msg, payload, t_pub, state_pub, inbox, presence, watch)
            else:
                got = self._await(msg, t_pub, t_pub + window, inbox)
            if not got:
                c.missed += 1
            if clog is not None:
                clog.add(msg.seq, math.nan if lockstep else tick, t_pub, self._reply_t, self._reply_sent,
                         msg.session_state, msg.quality)
                self._reply_t = self._reply_sent = math.nan
            self._got = got
            robot.step()
            c.cycles += 1
            self._recording = self._first_active_t is not None
            if self._recording:
                c.commanding_cycles += 1
            if lockstep and self.own is None:
                pending = msg
                if self._controller != PeerState.ALIVE and not got:
                    sleep_until(t_pub + dt)  # no controller: real time, not a busy loop
                continue
            after(msg)
            now = time.perf_counter()
            if now >= next_house:
                next_house = now + _HOUSEKEEPING
                presence.tick(now)
                self._controller = watch.update(now)
                self.steal.update(now)
                if self.own is not None:
                    self._ignore_commands(inbox)
            if lockstep:  # own motion: the leaders set the pace
                continue
            tick += dt
            now = time.perf_counter()
            if now > tick + dt:
                c.overruns += 1
                if now > tick + RESYNC_PERIODS * dt:
                    c.resyncs += 1
                    log.warning("driver loop %.1f ms behind the clock: re-synchronised", (now - tick) * 1e3)
                    tick = now
            inbox.arm(tick + window)  # the next reply deadline, announced while idle
            sleep_until(tick)
        if pending is not None:
            after(pending)
        return 0

    def _own_command(self, ctrl: Controller, msg: MonitoringMessage) -> bool:
        """Own motion: the controller's command for ``msg``, applied at once (latency 0)."""
        if not self.setup.scenario.controller.use_external_torque:
            msg = replace(msg, external_torque=self._zero_ext)  # the robot's message stays as measured
        cmd = ctrl.step(msg)
        self._latency_us = 0.0
        if self.robot.command(cmd, latency=0.0):
            self.counters.replies += 1
            np.copyto(self._cmd_tau, cmd.torque)
        return True

    def _ignore_commands(self, inbox: Inbox) -> None:
        """Own motion: count and drop what arrived on the command key."""
        while (s := inbox.poll()) is not None:
            self.counters.foreign_commands += 1
            if self.counters.foreign_commands <= 10:
                log.warning("command ignored: robot %s runs on its own motion (attachment %s, %d bytes)",
                            self.setup.entry.name, s.attachment, len(s.payload.to_bytes()))

    def _wait_for_leaders(self, stop: StopFlag, presence: Presence) -> None:
        """Lockstep, own motion: wait until every bus-commanded robot published a state."""
        log.info("lockstep: waiting for the states of %s", [ld.entry.name for ld in self._leaders])
        for leader in self._leaders:
            while not stop and not leader.seen:
                presence.tick(time.perf_counter())
                s = leader.inbox.recv(time.perf_counter() + _HOUSEKEEPING)
                if s is not None:
                    self._leader_state(leader, s)

    def _leader_state(self, leader: _Leader, sample: Any) -> None:
        try:
            m = decode_monitoring(sample.payload.to_bytes(), robot_id=leader.robot_id)
        except DecodeError as err:
            self.stats.reject(err)
            if sum(self.stats.rejected.values()) <= 10:
                log.warning("state of %s rejected: %s", leader.entry.name, err)
            return
        leader.time, leader.arrived, leader.seen = m.time, time.perf_counter(), True

    def _follow(self, stop: StopFlag, msg: MonitoringMessage, presence: Presence) -> None:
        """Lockstep, own motion: wait until every leader published its state after ``msg.time``.

        A leader whose states stopped for ``lockstep_timeout`` is waited for one period only
        (real time) until it publishes again.
        """
        start = time.perf_counter()
        timeout = self.cell.timing.lockstep_timeout
        if not self._leaders:
            sleep_until(start + self.dt)
            return
        for leader in self._leaders:
            while not stop and leader.time < msg.time + 0.5 * self.dt:
                now = time.perf_counter()
                deadline = max(start + self.dt, leader.arrived + timeout)
                if now >= deadline:
                    if not leader.lost:
                        leader.lost = True
                        self.counters.follow_lost += 1
                        log.warning("lockstep: no state of %s for %.1f s: running on at real time",
                                    leader.entry.name, timeout)
                    break
                s = leader.inbox.recv(min(deadline, now + _HOUSEKEEPING))
                if s is None:
                    presence.tick(time.perf_counter())
                    continue
                self._leader_state(leader, s)
                leader.lost = False

    def _take(self, msg: MonitoringMessage, sample: Any, t_pub: float, *, lockstep: bool) -> bool:
        """Hand one received command to the robot; True if it answers ``msg``.

        Realtime: the robot grades the measured latency; lockstep: latency 0 (the robot waits).
        """
        t_arr = time.perf_counter()
        try:
            cmd = self._cmd_dec.decode(sample.payload.to_bytes())
        except DecodeError as err:
            self.stats.reject(err)
            if sum(self.stats.rejected.values()) <= 10:
                log.warning("command rejected: %s", err)
            return False
        self.stats.accepted += 1
        if not self._bound_to(sample):
            return False
        self._client_seen = True
        if cmd.seq == msg.seq:
            latency = t_arr - t_pub
            self._reply_t, self._reply_sent = t_arr, self._cmd_dec.stamp_ns * 1e-9
            self._latency_us = latency * 1e6
            self.latency.add(self._latency_us)
            if self.robot.command(cmd, latency=0.0 if lockstep else latency):
                self.counters.replies += 1
                np.copyto(self._cmd_tau, cmd.torque)
            return True
        if cmd.seq < msg.seq:
            self.counters.stale_replies += 1
        self.robot.command(cmd, latency=math.inf)  # a reply for another cycle: late / rejected
        return False

    def _bound_to(self, sample: Any) -> bool:
        """FRI client binding: the first client that commands a session owns it until it ends.

        The client is the Zenoh session id the controller attaches to every command. Commands
        of any other client are counted and ignored (never reach the robot).
        """
        att = sample.attachment
        client = b"" if att is None else att.to_bytes()
        if self._client is None:
            self._client = client
            self.counters.bindings += 1
            log.info("FRI session bound to client %s", client.decode(errors="replace") or "(anonymous)")
            return True
        if client == self._client:
            return True
        self.counters.foreign_commands += 1
        if self.counters.foreign_commands <= 10:
            log.warning("command from client %s ignored: the FRI session is bound to %s",
                        client.decode(errors="replace") or "(anonymous)",
                        self._client.decode(errors="replace"))
        return False

    def _unbind_on_session_end(self, state: SessionState) -> None:
        """Release the client binding when the session falls back to MONITORING_WAIT or IDLE."""
        ended = state <= SessionState.MONITORING_WAIT < self._bound_state
        if self._client is not None and (ended or state == SessionState.IDLE):
            log.info("FRI session ended (%s): client binding released", state.name)
            self._client = None
        self._bound_state = state

    def _await(self, msg: MonitoringMessage, t_pub: float, deadline: float, inbox: Inbox) -> bool:
        """Realtime: take commands until the one for ``msg`` or the deadline."""
        spin = self.cell.timing.spin
        while True:
            s = inbox.recv(deadline, spin=spin)
            if s is None:
                return False
            if self._take(msg, s, t_pub, lockstep=False):
                return True

    def _await_lockstep(self, stop: StopFlag, msg: MonitoringMessage, payload: bytearray, t_pub: float,
                        state_pub: Any, inbox: Inbox, presence: Presence, watch: PeerWatch) -> bool:
        """Lockstep: wait for the command for ``msg``; re-send; give up on a dead controller."""
        timing = self.cell.timing
        give_up = t_pub + timing.lockstep_timeout
        resend = t_pub + _RESEND
        while not stop:
            now = time.perf_counter()
            s = inbox.recv(min(resend, give_up, now + _HOUSEKEEPING), spin=timing.spin)
            if s is not None:
                if self._take(msg, s, t_pub, lockstep=True):
                    return True
                continue
            now = time.perf_counter()
            presence.tick(now)
            self._controller = watch.update(now)
            if now >= give_up or self._controller in (PeerState.GONE, PeerState.STALLED, PeerState.UNKNOWN):
                return False
            if now >= resend:
                state_pub.put(payload)
                self.counters.resent += 1
                resend = now + _RESEND
        return False

    def _record(self, rec: Recording, msg: MonitoringMessage) -> None:
        tr = self.robot.truth()
        row = rec.begin_row()
        rec.put(row, "t", msg.time - (self._first_active_t or 0.0))
        rec.put(row, "robot_time", msg.time)
        rec.put(row, "truth/q", tr.q)
        rec.put(row, "truth/dq", tr.dq)
        rec.put(row, "truth/ddq", tr.ddq)
        rec.put(row, "truth/tau_motor", tr.tau_motor)
        rec.put(row, "truth/tau_ext", tr.tau_ext_true)
        rec.put(row, "measured/q", msg.measured_position)
        rec.put(row, "estimated/tau_ext", msg.external_torque)
        rec.put(row, "command/tau", self._cmd_tau)
        rec.put(row, "session_state", float(msg.session_state))
        rec.put(row, "quality", float(msg.quality))
        rec.put(row, "safety_state", float(self.robot.safety_state))
        rec.put(row, "replied", float(self._got))
        rec.put(row, "latency_us", self._latency_us if self._got else np.nan)
        rec.put(row, "wall_time", time.perf_counter())

    def _brake_to_rest(self, reason: str, max_time: float = 5.0) -> None:
        """Stop the robot (STOP1) and simulate, unpaced, until the brakes lock."""
        robot = self.robot
        robot.trigger_stop(SafetyState.STOP1, reason)
        for _ in range(round(max_time / self.dt)):
            if robot.drive == Drive.LOCKED:
                break
            robot.step()
