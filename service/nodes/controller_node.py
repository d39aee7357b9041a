"""The controller process: the control core (`Controller`) on the bus.

It waits for monitoring messages on ``<cell>/<robot>/fri/state``, answers each with
``Controller.step`` on ``.../fri/command`` (reflecting the sequence counter), and publishes
compact diagnostics every ``diag_every`` cycles on ``.../control/diag`` (`service.nodes.diag`).

Stream handling:

- Dispatch: each state is answered in the subscriber's callback, on Zenoh's receive thread (no
  hand-off to another thread); the main thread keeps house (heartbeat, status, peers, stale
  check) under the same lock. A lockstep cell with a geometry process answers from the main
  loop instead (it waits there for the critical points of the state's counter), and so does a
  cell with ``timing.spin`` (the loop polls the state channel). There only the newest queued
  state is answered. A gap in the counter (skipped states) re-anchors the
  velocity estimate on the new position.
- A repeated counter (lockstep re-send) is answered with the same command again, never
  recomputed (the run stays deterministic).
- No state for ``stale_timeout``: the controller stops commanding (there is nothing valid to
  answer) and reports it (log, event, status, a STALE diagnostics message); it resumes when
  states return.
- A counter that goes backwards is a new robot session (the driver restarted): the control
  stack is rebuilt from the config, so tasks, time and filters start afresh.
- Every command carries the controller's Zenoh session id as its attachment: the driver binds
  the FRI session to the first client that commands it and ignores every other.

Critical points (a cell with a ``geometry`` section whose scene has this robot): the newest
message on ``.../geometry/critical_points`` feeds every bus-fed obstacle constraint before the
step. In lockstep the controller first waits for the message of the state's counter (while the
geometry process is alive), which keeps the robots of the cell in step. Old data (the
constraint's ``max_age``) raises a ``geometry_stale`` event, fresh data again ``geometry_fresh``.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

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
from drivers.fri.wire import (
    CommandEncoder,
    DecodeError,
    DecodeStats,
    MessageType,
    MonitoringDecoder,
    decode_monitoring,
    encode_command,
    encode_monitoring,
    monitoring_size,
    read_header,
)
from service.bus.heartbeat import PeerState, PeerWatch
from service.bus.inbox import Inbox
from service.bus.keys import cell_process
from service.bus.presence import Presence
from service.bus.session import close_session, open_session, undeclare
from service.config.cell import CellConfig, Mode, RobotSetup
from service.constraints.bus_source import BusCriticalPointSource
from service.constraints.obstacle import ObstacleConstraint
from service.control.build import build_controller
from service.control.controller import Controller
from service.errors import ConfigError
from service.model.snapshot import FloatArray
from service.nodes.cycle_log import CONTROLLER_FIELDS, CycleLog
from service.nodes.diag import DiagEncoder, DiagFlags
from service.nodes.gc_guard import GcGuard
from service.nodes.host_steal import StealWatch
from service.nodes.host_tuning import log_advice
from service.nodes.process import StopFlag, bus_threads_pinned, pin_cpus, set_rt_priority, set_timer_slack
from service.nodes.stats import TimingLog, write_exit_files

log = logging.getLogger(__name__)

_HOUSEKEEPING = 0.005
_QUEUED = 30e-6
"""A state whose callback starts within this time [s] of the previous one's end was queued."""


class ControllerNode:
    """The controller process of one robot.

    Args:
        cell: The cell.
        setup: The robot, with its scenario loaded.
        mode: Timing mode (default: the cell's). In lockstep the velocity estimate starts from
            the scenario's initial state (as the in-process runner), in realtime from the first
            message.
        summary: Write the final status (JSON) here on exit.
        compute_log: Write the compute time [µs] of every commanding cycle (``.npy``) on exit.
        cycle_log: Write one row per received batch (`service.nodes.cycle_log.CONTROLLER_FIELDS`)
            here (``.npy``) on exit.
        cycle_capacity: Rows the cycle log keeps.

    Raises:
        ConfigError: The robot runs on its own motion (it has no controller process).
    """

    def __init__(self, cell: CellConfig, setup: RobotSetup, *, mode: Mode | None = None,
                 summary: Path | None = None, compute_log: Path | None = None,
                 cycle_log: Path | None = None, cycle_capacity: int = 1_200_000) -> None:
        if setup.entry.motion == "own":
            raise ConfigError(f"robot {setup.entry.name!r} runs on its own motion (motion: own): its driver "
                              "runs its controller, there is no controller process for it")
        self.cell = cell
        self.cycle_path = cycle_log
        self.cycle_log = None if cycle_log is None else CycleLog(CONTROLLER_FIELDS, cycle_capacity)
        self.summary_path = summary
        self.compute_path = compute_log
        self.setup = setup
        self.mode: Mode = mode or cell.timing.mode
        self.dt = setup.dt
        self.stats = DecodeStats()
        self.compute = TimingLog(keep_all=compute_log is not None)
        self.reply = TimingLog()
        self.ctrl = self._build()
        n = self.ctrl.model.nv
        self._diag = DiagEncoder(setup.id, n, len(self.ctrl.tasks), self.ctrl.solver.n_rows,
                                 tasks=self.ctrl.tasks)
        self._zero_ext = np.zeros(n)
        self._use_ext = setup.scenario.controller.use_external_torque
        self._late_us = cell.timing.late_reply * self.dt * 1e6
        self.cycles = 0
        self.late = 0
        self.skipped = 0
        self.duplicates = 0
        self.stale_events = 0
        self.reconnects = 0
        self.stale = False
        self.last_seq: int | None = None
        self.last_at = -math.inf
        self._last_cmd: bytearray | None = None
        self._decoder = MonitoringDecoder(n, setup.id)
        self._encoder = CommandEncoder(n, setup.id)
        self._diag_every = setup.entry.diag_every
        self._lock = threading.Lock()
        """Serialises the answering callback and the main loop's housekeeping."""
        self._closing = False
        self._failure: Exception | None = None
        self._cmd_pub: Any = None
        self._diag_pub: Any = None
        self.dispatch = "callback"
        """Where states are answered: ``callback`` (Zenoh's thread) or ``loop`` (the main thread)."""
        self.backlog_skips = 0
        """Realtime callback dispatch: queued states skipped because their reply would be too late."""
        self._done_at = -math.inf
        self._rel_prev = self._rel_cur = math.inf
        self._rel_count = 0
        self._window = cell.timing.reply_window * self.dt
        self._lead = cell.timing.spin_lead if self.mode == "realtime" else 0.0
        self._phase_prev = self._phase_cur = math.inf
        self._phase_count = 0
        self._next_due: float | None = None
        self.lead_polls = 0
        """``timing.spin_lead``: cycles whose state was awaited by polling from just before it was due."""
        self._last_msg: MonitoringMessage | None = None
        self._compute_max = 0.0
        self._reply_max = 0.0
        self._failures_seen = 0
        self._driver = PeerState.UNKNOWN
        self.errors: list[str] = []
        self.gc = GcGuard()
        self.steal = StealWatch(setup.entry.controller.cpu)
        self.client_id = b""
        """Zenoh session id of this controller, the attachment of every command (FRI client binding)."""
        self.geometry = self._in_scene()
        self._geometry_state = PeerState.UNKNOWN
        self._cp_inbox: Inbox | None = None
        self._cp_watch: PeerWatch | None = None
        self._cp_newest: Any = None
        self.cp_stats = DecodeStats()
        self.cp_waits = 0
        self._conservative: dict[str, bool] = {}
        self.geometry_events: list[str] = []

    def _in_scene(self) -> bool:
        """True if the cell has a geometry process whose scene contains this robot."""
        geo = self.cell.geometry
        if geo is None:
            return False
        from geometry.distance import SceneConfig
        from service.config.base import load_yaml_model

        scene = load_yaml_model(geo.scene, SceneConfig)
        return any(r.name == self.setup.entry.name for r in scene.robots)

    def _bus_obstacles(self) -> list[ObstacleConstraint]:
        return [c for c in self.ctrl.constraints
                if isinstance(c, ObstacleConstraint) and isinstance(c.source, BusCriticalPointSource)]

    def _build(self) -> Controller:
        scen = self.setup.scenario
        ctrl = build_controller(scen.controller, self.setup.robot, self.dt)
        if self.mode == "lockstep":
            q0 = np.array(scen.initial.q, dtype=float)
            dq0 = None if scen.initial.dq is None else np.array(scen.initial.dq, dtype=float)
            ctrl.velocity.reset(q0, dq0)
        return ctrl

    def warm_up(self, cycles: int = 30) -> None:
        """Run a throw-away copy of the stack on synthetic states at the initial posture.

        First calls into numpy, pinocchio and the solvers cost several times a normal cycle;
        paying them before the first real state keeps the first commanding cycles on time. The
        real controller is not touched.
        """
        scen = self.setup.scenario
        ctrl = build_controller(scen.controller, self.setup.robot, self.dt)
        n = ctrl.model.nv
        q = np.array(scen.initial.q, dtype=float)
        z = np.zeros(n)
        for k in range(cycles):
            msg = MonitoringMessage(
                seq=k, time_sec=0, time_nsec=round(k * self.dt * 1e9), sample_time=self.dt,
                session_state=SessionState.COMMANDING_ACTIVE, quality=ConnectionQuality.EXCELLENT,
                safety_state=SafetyState.NORMAL, drive_state=DriveState.ACTIVE,
                operation_mode=OperationMode.AUT,
                control_mode=ControlMode.JOINT_IMPEDANCE, command_mode=ClientCommandMode.TORQUE,
                tracking_performance=1.0, measured_position=q, measured_torque=z, commanded_position=q,
                commanded_torque=z, external_torque=z, ipo_position=q,
            )
            encode_command(ctrl.step(decode_monitoring(encode_monitoring(msg, self.setup.id))), self.setup.id)

    # ------------------------------------------------------------------ status

    def active_constraints(self) -> dict[str, int]:
        """Active rows per constraint in the last solved cycle."""
        res = self.ctrl.result
        if res is None:
            return {}
        out: dict[str, int] = {}
        i = 0
        for con in self.ctrl.constraints:
            out[con.name] = int(np.count_nonzero(res.diag.active[i:i + con.dim]))
            i += con.dim
        return out

    def status(self) -> dict[str, Any]:
        """The status answered on ``<cell>/<robot>/controller/status``."""
        age = time.perf_counter() - self.last_at
        st = self.ctrl.status
        return {
            "role": "controller",
            "robot": self.setup.entry.name,
            "pid": os.getpid(),
            "mode": self.mode,
            "solver": self.setup.scenario.controller.solver.kind,
            "dispatch": self.dispatch,
            "commanding": self.ctrl.commanding and not self.stale,
            "state": "none" if self.last_seq is None else ("stale" if self.stale else "fresh"),
            "state_age_ms": age * 1e3,
            "session_state": None if self._last_msg is None else self._last_msg.session_state.name,
            "quality": None if self._last_msg is None else self._last_msg.quality.name,
            "last_seq": self.last_seq,
            "cycles": self.cycles,
            "commanding_cycles": st.cycles,
            "late": self.late,
            "late_fraction": self.late / self.cycles if self.cycles else 0.0,
            "skipped": self.skipped,
            "backlog_skips": self.backlog_skips,
            "lead_polls": self.lead_polls,
            "duplicates": self.duplicates,
            "stale_events": self.stale_events,
            "reconnects": self.reconnects,
            "compute_us": self.compute.summary(),
            "reply_us": self.reply.summary(),
            "solver_failures": st.solver_failures,
            "clamped": st.clamped,
            "active_constraints": self.active_constraints(),
            "decode": {"accepted": self.stats.accepted, "rejected": dict(self.stats.rejected)},
            "driver": self._driver.name,
            "geometry": self._geometry_status(),
            "events": [f"{e.t:.3f} {e.kind}: {e.detail}" for e in st.events[-10:]],
            "gc": self.gc.summary(),
            "steal": self.steal.summary(),
            "errors": self.errors[-10:],
        }

    def _geometry_status(self) -> dict[str, Any] | None:
        if not self.geometry:
            return None
        cons = self._bus_obstacles()
        return {
            "peer": self._geometry_state.name,
            "waits": self.cp_waits,
            "events": self.geometry_events[-20:],
            "decode": {"accepted": self.cp_stats.accepted, "rejected": dict(self.cp_stats.rejected)},
            "constraints": {c.name: {"data_age_ms": c.data_age * 1e3, "conservative": c.conservative,
                                     "received": getattr(c.source, "received", 0)} for c in cons},
        }

    # ------------------------------------------------------------------ run

    def run(self, stop: StopFlag) -> int:
        """Run until stopped; returns the exit code (0 ok)."""
        set_timer_slack()
        # Lockstep with polling: pin only this thread (after the session is open), so Zenoh's
        # threads use any CPU: measured faster than all of them on the polling thread's CPU
        # (2.3 against 2.0 times real time); blocking waits are faster with everything pinned.
        threads_only = self.mode == "lockstep" and self.cell.timing.spin > 0.0
        if not threads_only:
            pin_cpus(self.setup.entry.controller.cpu)
        if self.mode == "realtime":  # lockstep holds the CPU: real-time throttling would stall it
            set_rt_priority(self.setup.entry.controller.rt_priority)
            log_advice(log)
        self.warm_up()
        keys = self.setup.keys
        timing = self.cell.timing
        bus = self.cell.controller_bus(self.setup.entry)
        proc = self.setup.entry.controller
        with bus_threads_pinned(proc.cpu, proc.bus_cpu, threads_only=threads_only):
            session = open_session(bus)
        self._cmd_pub = session.declare_publisher(keys.command, express=True)
        self.client_id = str(session.info.zid()).encode()  # the driver binds its FRI session to it
        self._diag_pub = session.declare_publisher(keys.diag)
        presence = Presence(session, keys.process("controller"), self.status, robot_id=self.setup.id,
                            heartbeat_period=timing.heartbeat_period)
        watch = PeerWatch(session, keys.process("driver"), timeout=timing.heartbeat_timeout)
        if self.geometry:
            self._cp_inbox = Inbox(session, keys.critical_points, capacity=4, keep_newest=True)
            self._cp_watch = PeerWatch(session, cell_process(self.cell.name, "geometry"),
                                       timeout=timing.heartbeat_timeout)
            if self.mode == "lockstep":
                self._wait_for_geometry(stop, presence)
        # Answering in the subscriber's callback saves the hand-off to the main thread (a thread
        # wake-up per state); the lockstep geometry barrier waits for messages, which a callback
        # must not do, so that case answers from the main loop.
        # With ``timing.spin`` the main loop polls instead (a CPU of its own keeps it awake).
        loop = (self.geometry and self.mode == "lockstep") or timing.spin > 0.0 or self._lead > 0.0
        self.dispatch = "loop" if loop else "callback"
        inbox: Inbox | None = None
        sub: Any = None
        if self.dispatch == "loop":
            inbox = Inbox(session, keys.state, capacity=64, keep_newest=True)
        else:
            sub = session.declare_subscriber(keys.state, self._on_state)
        log.info("controller %s up: %s mode, solver %s, %d tasks, %d constraint rows, answering in the %s, "
                 "connecting to %s", self.setup.entry.name, self.mode,
                 self.setup.scenario.controller.solver.kind, len(self.ctrl.tasks), self.ctrl.solver.n_rows,
                 self.dispatch, bus.connect)
        self.gc.freeze()
        code = 0
        try:
            if inbox is not None:
                self._loop(stop, inbox, presence, watch)
            else:
                self._watch_loop(stop, presence, watch)
        except Exception as exc:  # a bug: stop answering (the robot's session ends and it stops)
            self.errors.append(f"{type(exc).__name__}: {exc}")
            log.exception("controller loop failed; the robot stops when its session ends")
            code = 1
        finally:
            with self._lock:
                self._closing = True  # a callback still running answers nothing more
            if sub is not None:
                undeclare(sub)
            write_exit_files(self.summary_path, self.status, self.compute_path, self.compute)
            if self.cycle_log is not None and self.cycle_path is not None:
                self.cycle_log.save(self.cycle_path)
            presence.tick()
            watch.close()
            if self._cp_watch is not None:
                self._cp_watch.close()
            if self._cp_inbox is not None:
                self._cp_inbox.close()
            presence.close()
            if inbox is not None:
                inbox.close()
            undeclare(self._cmd_pub, self._diag_pub)
            close_session(session)
            self.gc.close()
            log.info("controller %s stopped (%s) after %d cycles", self.setup.entry.name, stop.name or "done",
                     self.cycles)
        return code

    def _housekeeping(self, now: float, presence: Presence, watch: PeerWatch) -> None:
        """Heartbeat, status queries, peer watching and the stale-state check."""
        presence.tick(now)
        self._driver = watch.update(now)
        if self._cp_watch is not None:
            self._geometry_state = self._cp_watch.update(now)
        silent = now - self.last_at > self.cell.timing.stale_timeout
        if silent and not self.stale and self.last_seq is not None:
            self._go_stale(now)

    def _watch_loop(self, stop: StopFlag, presence: Presence, watch: PeerWatch) -> None:
        """Callback dispatch: the main loop only keeps house; states are answered in `_on_state`."""
        while not stop:
            time.sleep(_HOUSEKEEPING)
            with self._lock:
                self._housekeeping(time.perf_counter(), presence, watch)
                failure = self._failure
            self.steal.update(time.perf_counter())  # outside the lock: a read takes ~20 µs
            if failure is not None:
                raise failure

    def _on_state(self, sample: Any) -> None:
        """Subscriber callback (Zenoh's thread): answer one state at once."""
        t_arr = time.perf_counter()
        with self._lock:
            if self._closing or self._failure is not None:
                return
            try:
                if self.cycle_log is not None:
                    self.cycle_log.add(math.nan, t_arr, 1, math.nan, math.nan, math.nan, math.nan, math.nan)
                if not self._backlogged(sample, t_arr):
                    self._answer([sample], t_arr)
            except Exception as exc:  # reported by the main loop, which then stops the process
                self._failure = exc
            self._done_at = time.perf_counter()

    def _backlogged(self, sample: Any, t_arr: float) -> bool:
        """Realtime, callback dispatch: True for a state queued too long to answer in time.

        Such a state waited behind the previous answer for longer than the driver's reply
        window (its reply would be useless); it is skipped, so that a controller that fell
        behind answers the newest state again. The callback answers states in arrival order,
        so a controller slower than the period for a while would otherwise answer every state
        a cycle late for good. A state counts as backlogged when it arrives as the previous
        callback returns (it was queued) and its arrival, relative to its robot time stamp, is
        later than the earliest such offset of the last ~1-2 s by more than the reply window
        (robot time runs with the wall clock in realtime; the offset window follows the
        driver's re-synchronisations).
        """
        if self.mode != "realtime":
            return False
        try:
            _rid, _n, seq, stamp = read_header(sample.payload.to_bytes(), MessageType.MONITORING)
        except DecodeError:
            return False  # _answer counts it
        rel = t_arr - stamp * 1e-9
        if self._rel_count >= 1000:
            self._rel_prev, self._rel_cur, self._rel_count = self._rel_cur, rel, 0
        self._rel_count += 1
        self._rel_cur = min(self._rel_cur, rel)
        queued = t_arr - self._done_at < _QUEUED
        late = rel - min(self._rel_prev, self._rel_cur) > self._window
        if queued and late and self.last_seq is not None and seq > self.last_seq:
            self.backlog_skips += 1
            return True
        return False

    def _loop(self, stop: StopFlag, inbox: Inbox, presence: Presence, watch: PeerWatch) -> None:
        """Loop dispatch: receive on the main thread (the lockstep geometry barrier may wait)."""
        spin = self.cell.timing.spin
        next_house = 0.0
        clog = self.cycle_log
        while not stop:
            t_wait = time.perf_counter()
            cpu = time.thread_time() if clog is not None else 0.0
            house = t_wait + _HOUSEKEEPING
            batch = self._recv_led(inbox, house) if self._lead > 0.0 else inbox.recv_batch(house, spin=spin)
            t_arr = time.perf_counter()
            if clog is not None:
                clog.add(t_wait, t_arr, len(batch), time.thread_time() - cpu,
                         math.nan, math.nan, math.nan, math.nan)
            if t_arr >= next_house or not batch:
                next_house = t_arr + _HOUSEKEEPING
                self._housekeeping(t_arr, presence, watch)
            if batch:
                self._answer(batch, t_arr, stop)
                if self._lead > 0.0 and self.last_seq is not None:
                    self._track_phase(t_arr, self.last_seq)
            self.steal.update(time.perf_counter())  # after the answer, off its latency

    def _recv_led(self, inbox: Inbox, house: float) -> list[Any]:
        """``timing.spin_lead``: block until just before the next state is due, then poll for it.

        Returns an empty list when ``house`` (the housekeeping deadline) passes first.
        """
        due = self._next_due
        if due is None:
            return inbox.recv_batch(house)
        wake = due - self._lead
        if time.perf_counter() < wake:
            batch = inbox.recv_batch(min(wake, house))
            if batch or time.perf_counter() < wake:
                return batch
        budget = due + 0.5 * self.dt - time.perf_counter()
        if budget <= 0.0:  # the prediction is off (a re-synchronised driver): block
            return inbox.recv_batch(house)
        self.lead_polls += 1
        return inbox.recv_batch(max(house, time.perf_counter() + budget), spin=budget)

    def _track_phase(self, t_arr: float, seq: int) -> None:
        """Predict when the state after ``seq`` arrives: the earliest arrival phase of ~0.5-1 s.

        The driver publishes state ``seq`` at ``seq·dt`` plus a constant offset of its clock, so
        ``t_arr - seq·dt`` is that offset plus the hop's latency; its minimum over the last
        500-1000 cycles is the hop without delays. A counter that went back (a new session)
        starts the estimate afresh.
        """
        rel = t_arr - seq * self.dt
        if self._phase_count >= 500 or (self._next_due is not None and rel > self._phase_cur + 1.0):
            reset = rel > min(self._phase_prev, self._phase_cur) + 1.0
            self._phase_prev = math.inf if reset else self._phase_cur
            self._phase_cur, self._phase_count = rel, 0
        self._phase_count += 1
        self._phase_cur = min(self._phase_cur, rel)
        self._next_due = (seq + 1) * self.dt + min(self._phase_prev, self._phase_cur)

    def _answer(self, batch: list[Any], t_arr: float, stop: StopFlag | None = None) -> None:
        """Answer the newest valid state of ``batch`` (received at ``t_arr``) with a command."""
        cpu = time.thread_time() if self.cycle_log is not None else 0.0
        msg = self._newest_valid(batch)
        if msg is None:
            return
        if msg.seq == self.last_seq and self._last_cmd is not None:
            self.duplicates += 1
            self._cmd_pub.put(self._last_cmd, attachment=self.client_id)
            return
        self._resync(msg)
        if not self._use_ext:
            msg.external_torque = self._zero_ext
        if self._cp_inbox is not None:
            self._feed_geometry(stop, msg)
        cmd = self.ctrl.step(msg)
        if self._cp_inbox is not None:
            self._geometry_events(msg)
        payload = self._encoder.encode(cmd.seq, cmd.joint_position, cmd.torque, time.monotonic_ns())
        self._cmd_pub.put(payload, attachment=self.client_id)
        t_sent = time.perf_counter()
        reply_us = (t_sent - t_arr) * 1e6
        commanding = self.ctrl.commanding
        cu = self.ctrl.status.compute_us
        if self.cycle_log is not None:
            self.cycle_log.set_last(4, msg.seq, t_sent, cu if commanding else math.nan,
                                    time.thread_time() - cpu)
        self._last_cmd = payload  # the encoder's buffer: unchanged until the next new state
        self._last_msg = msg
        self.last_seq = msg.seq
        self.last_at = t_arr
        self.cycles += 1
        self.reply.add(reply_us)
        if reply_us > self._reply_max:
            self._reply_max = reply_us
        if commanding:
            self.compute.add(cu)
            if cu > self._compute_max:
                self._compute_max = cu
        if reply_us > self._late_us:
            self.late += 1
        if self.cycles % self._diag_every == 0:
            self._diag_pub.put(self._encode_diag(msg, cmd.torque, reply_us, DiagFlags(0)))

    # ------------------------------------------------------------------ critical points

    def _wait_for_geometry(self, stop: StopFlag, presence: Presence, timeout: float = 10.0) -> None:
        """Lockstep: wait (bounded) until the geometry process is alive."""
        watch = self._cp_watch
        if watch is None:
            return
        end = time.perf_counter() + timeout
        while not stop and time.perf_counter() < end:
            now = time.perf_counter()
            presence.tick(now)
            if watch.update(now) == PeerState.ALIVE and watch.last_beat is not None:
                return
            time.sleep(0.005)
        log.warning("lockstep: no geometry process after %.0f s; obstacle data will be old", timeout)

    def _take_cp(self, sample: Any) -> None:
        from geometry.messages import decode_critical_points

        try:
            m = decode_critical_points(sample.payload.to_bytes(), robot_id=self.setup.id)
        except DecodeError as err:
            self.cp_stats.reject(err)
            if sum(self.cp_stats.rejected.values()) <= 10:
                log.warning("critical points rejected: %s", err)
            return
        self.cp_stats.accepted += 1
        if self._cp_newest is None or m.seq >= self._cp_newest.seq or m.cycle < self._cp_newest.cycle:
            self._cp_newest = m

    def _feed_geometry(self, stop: StopFlag | None, msg: MonitoringMessage) -> None:
        """Take the newest critical points (lockstep: wait for those of ``msg.seq``); feed them."""
        inbox, watch = self._cp_inbox, self._cp_watch
        if inbox is None or watch is None:
            return
        while (s := inbox.poll()) is not None:
            self._take_cp(s)
        if self.mode == "lockstep":
            end = time.perf_counter() + 0.5 * self.cell.timing.lockstep_timeout
            while not (stop is None or stop) and (self._cp_newest is None or self._cp_newest.seq < msg.seq):
                now = time.perf_counter()
                self._geometry_state = watch.update(now)
                if self._geometry_state != PeerState.ALIVE or now >= end:
                    break
                self.cp_waits += 1
                s = inbox.recv(min(end, now + _HOUSEKEEPING))
                if s is not None:
                    self._take_cp(s)
        # robot time of controller time 0 (the first commanding cycle; this cycle's time before it),
        # the same in every later session: the step about to run reads its time from the same origin
        origin = msg.time - self.ctrl.time_of(msg)
        m = self._cp_newest
        if m is not None and m.unpaired:
            # robots out of step (after a geometry outage): no new points, the rows keep their hold
            m = None
        for con in self._bus_obstacles():
            src = con.source
            if not isinstance(src, BusCriticalPointSource):  # pragma: no cover - filtered
                continue
            src.origin = origin
            if m is not None and m.m == len(src.pairs) and m.seq != src.seq:
                src.feed(m.rows, seq=m.seq, t_state=m.t_state)
            elif m is not None and m.m != len(src.pairs):
                self.cp_stats.reject(DecodeError("bad_dimension", f"{m.m} rows for {len(src.pairs)} pairs"))

    def _geometry_events(self, msg: MonitoringMessage) -> None:
        if not self.ctrl.commanding:
            return
        t = self.ctrl.time_of(msg)
        for con in self._bus_obstacles():
            was = self._conservative.get(con.name, False)
            if con.conservative != was:
                self._conservative[con.name] = con.conservative
                self.geometry_events.append(f"{t:.3f} {'stale' if con.conservative else 'fresh'} {con.name}")
                if con.conservative:
                    log.warning("%s: critical points %.1f ms old: no approach", con.name, con.data_age * 1e3)
                    detail = f"{con.name}: critical points {con.data_age * 1e3:.1f} ms old; no approach"
                    self.ctrl.event(t, "geometry_stale", detail)
                else:
                    log.info("%s: critical points fresh again", con.name)
                    self.ctrl.event(t, "geometry_fresh", f"{con.name}: critical points fresh again")

    def _newest_valid(self, batch: list[Any]) -> MonitoringMessage | None:
        """Decode from the newest sample back to the first valid one; count the rejected ones.

        Samples older than the one used are only checked (header and length, cheap) so that
        malformed ones are still counted; well-formed ones count as skipped. The message is the
        decoder's reused one (valid until the next decode).
        """
        chosen: MonitoringMessage | None = None
        n, rid = self._decoder.n, self.setup.id
        for i in range(len(batch) - 1, -1, -1):
            data = batch[i].payload.to_bytes()
            try:
                if chosen is None:
                    chosen = self._decoder.decode(data)
                    self.stats.accepted += 1
                else:
                    read_header(data, MessageType.MONITORING, n=n, robot_id=rid)
                    size = monitoring_size(n)
                    if len(data) != size:
                        raise DecodeError("bad_length", f"expected {size} bytes, got {len(data)}")
            except DecodeError as err:
                self.stats.reject(err)
                if sum(self.stats.rejected.values()) <= 10:
                    log.warning("state rejected: %s", err)
        return chosen

    def _resync(self, msg: MonitoringMessage) -> None:
        """Handle restarts, gaps and resumption before stepping on ``msg``.

        The velocity estimate follows the sequence counter, not the wall clock: a contiguous
        counter after a pause (a stalled driver, lockstep) continues it unchanged; a gap
        re-anchors it on the new position (keeping the estimate for short gaps, from rest for
        gaps longer than ``stale_timeout`` of robot time).
        """
        q = msg.measured_position
        last = self.last_seq
        if self.stale:
            gap_ms = (time.perf_counter() - self.last_at) * 1e3
            log.warning("state stream resumed after %.1f ms (seq %s -> %d)", gap_ms, last, msg.seq)
            self.ctrl.event(self.ctrl.time_of(msg), "state_resumed", f"after {gap_ms:.1f} ms")
            self.stale = False
        if last is None:
            if self.mode != "lockstep":
                self.ctrl.velocity.reset(q)
        elif msg.seq < last:
            self.reconnects += 1
            log.warning("state counter went back (%d -> %d): new robot session, control stack rebuilt", last,
                        msg.seq)
            self.ctrl = self._build()
            self.ctrl.velocity.reset(q)
            self.ctrl.event(0.0, "reconnect", f"robot session restarted at seq {msg.seq}")
        elif msg.seq > last + 1:
            gap = msg.seq - last - 1
            self.skipped += gap
            if gap * self.dt > self.cell.timing.stale_timeout:
                self.ctrl.velocity.reset(q)
            else:
                self.ctrl.velocity.reset(q, self.ctrl.velocity.value.copy())

    def _go_stale(self, now: float) -> None:
        self.stale = True
        self.stale_events += 1
        age_ms = (now - self.last_at) * 1e3
        log.warning("no state for %.1f ms (last seq %s): not commanding", age_ms, self.last_seq)
        msg = self._last_msg
        t = 0.0 if msg is None else self.ctrl.time_of(msg)
        self.ctrl.event(t, "state_stale", f"no state for {age_ms:.1f} ms; not commanding")
        if msg is not None:
            self._diag_pub.put(self._encode_diag(msg, self._zero_ext, 0.0, DiagFlags.STALE))

    def _encode_diag(self, msg: MonitoringMessage, tau: FloatArray, reply_us: float,
                     flags: DiagFlags) -> bytes:
        ctrl = self.ctrl
        enc = self._diag
        res = ctrl.result
        enc.q[:] = msg.measured_position
        enc.dq[:] = ctrl.velocity.value
        enc.tau[:] = tau
        enc.tau_ext[:] = msg.external_torque
        iterations = 0
        if res is not None:
            enc.scaling[:] = res.diag.scaling
            np.not_equal(res.diag.active, 0.0, out=enc.active, casting="unsafe")
            iterations = res.diag.iterations
            if res.diag.stopped:
                flags |= DiagFlags.STOPPED
        for i, task in enumerate(ctrl.tasks):
            e = task._terms.error
            enc.task_error[i] = math.sqrt(float(np.dot(e, e)))  # the 2-norm, as np.linalg.norm does it
        if ctrl.status.solver_failures != self._failures_seen:
            self._failures_seen = ctrl.status.solver_failures
            flags |= DiagFlags.SOLVER_FAILED
        commanding = ctrl.commanding and not (flags & DiagFlags.STALE)
        if commanding:
            flags |= DiagFlags.COMMANDING
        kinetic = ctrl.model.snapshot.kinetic_energy() if commanding else 0.0
        st = ctrl.status
        data = enc.encode(
            seq=msg.seq, stamp_ns=time.monotonic_ns(), session_state=int(msg.session_state),
            quality=int(msg.quality), flags=int(flags), iterations=iterations,
            counters=(self.cycles, self.late, st.solver_failures, st.clamped,
                      sum(self.stats.rejected.values()), self.skipped, self.stale_events),
            times=(ctrl.time_of(msg), st.compute_us, self._compute_max, reply_us, self._reply_max, kinetic),
        )
        self._compute_max = 0.0
        self._reply_max = 0.0
        return bytes(data)
