"""The Rerun monitor process: subscribes to every robot's state and diagnostics and logs them.

It never sits in a control loop: it reads ``<cell>/*/fri/state`` and ``<cell>/*/control/diag``
from ring channels (a slow monitor drops its own oldest samples, it never pushes back on the
publishers), keeps states decimated to ``rate_hz``, and every ``batch_s`` sends each time series
as one ``send_columns`` batch. The 3D scene (link capsules, skeleton, TCP trail, Cartesian
walls of the controller's constraints) is logged at ``SCENE_HZ``. The recording is flushed every
``flush_s`` and disconnected on SIGTERM/SIGINT, so an ``.rrd`` file is complete after a clean
stop and keeps everything up to the last flush after a hard kill.

Outputs: ``rrd`` (a file; the default when no display exists), ``spawn`` (starts a viewer bound
to 127.0.0.1 and streams to it), ``connect`` (streams to a running viewer's URL).

Timeline ``robot_time``: the robot's clock (sequence counter × period) of the message.
"""

from __future__ import annotations

import logging
import os
import shutil
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import zenoh

from drivers.fri.wire import DecodeError, DecodeStats, decode_monitoring
from service.bus.keys import cell_process
from service.bus.presence import Presence
from service.bus.session import close_session, open_session, undeclare
from service.config.cell import CellConfig, RobotSetup, load_robot_setup
from service.errors import PhriError
from service.model.robot_model import RobotModel
from service.monitor.scene import RobotScene, plate_pose, walls_of
from service.nodes.diag import decode_diag
from service.nodes.process import StopFlag

log = logging.getLogger(__name__)

SCENE_HZ = 20.0
"""Rate of the 3D scene [1/s]."""

STATE_SERIES = ("joints/q", "joints/tau_ext", "joints/tau_measured", "fri/quality", "fri/session_state",
                "fri/tracking")
"""Series (under ``<robot>/``) logged from the monitoring messages."""
DIAG_SERIES = ("joints/dq", "joints/tau", "solver/scaling", "solver/active_rows", "solver/iterations",
               "tasks/error", "energy/kinetic", "timing/compute_us", "timing/compute_us_max",
               "timing/reply_us", "timing/reply_us_max", "control/commanding")
"""Series (under ``<robot>/``) logged from the controller diagnostics."""


def has_display() -> bool:
    """True when a graphical display is available."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


@dataclass
class _Columns:
    """Rows waiting for the next batch of one entity."""

    t: list[float] = field(default_factory=list)
    rows: list[Any] = field(default_factory=list)

    def add(self, t: float, row: Any) -> None:
        self.t.append(t)
        self.rows.append(row)


class RobotStreams:
    """Decimation, buffers and the 3D scene of one robot."""

    def __init__(self, setup: RobotSetup, rate_hz: float) -> None:
        self.setup = setup
        self.name = setup.entry.name
        self.dt = setup.dt
        self.decim = max(1, round(1.0 / (rate_hz * self.dt)))
        self.scene_decim = max(1, round(1.0 / (SCENE_HZ * self.dt)))
        self.model = RobotModel(setup.robot)
        self.scene = RobotScene(self.model)
        self.q_min = np.array(setup.robot.limits.position_min)
        self.q_max = np.array(setup.robot.limits.position_max)
        self.cols: dict[str, _Columns] = {}
        self.trail: list[np.ndarray] = []
        self.task_names = [t.name for t in setup.scenario.controller.tasks]
        self.states = 0
        self.diags = 0
        self.rows = 0
        self.last_seq = -1

    def col(self, entity: str) -> _Columns:
        """The buffer of ``entity`` (created on first use)."""
        c = self.cols.get(entity)
        if c is None:
            c = self.cols[entity] = _Columns()
        return c


class MonitorNode:
    """The monitor process of a cell.

    Args:
        cell: The cell.
        output: ``rrd``, ``spawn``, ``connect`` or ``auto``.
        rrd: Recording file (default: the cell's ``monitor.rrd``).
        url: Viewer URL for ``connect`` (default: the cell's ``monitor.url``).
    """

    def __init__(self, cell: CellConfig, *, output: str = "auto", rrd: Path | None = None,
                 url: str | None = None) -> None:
        self.cell = cell
        cfg = cell.monitor
        if output == "auto":
            output = "spawn" if has_display() else "rrd"
        self.output = output
        self.rrd = rrd if rrd is not None else cfg.rrd
        self.url = url if url is not None else cfg.url
        self.robots = {r.name: RobotStreams(load_robot_setup(cell, r.name), cfg.rate_hz) for r in cell.robots}
        self.by_prefix = {self.robots[r.name].setup.keys.prefix: self.robots[r.name] for r in cell.robots}
        self.stats = DecodeStats()
        self.batches = 0
        self.flushes = 0
        self._viewer: subprocess.Popen[bytes] | None = None
        self._peers = 0
        self.stream = rr.RecordingStream(f"phri_{cell.name}")

    # ------------------------------------------------------------------ rerun setup

    def blueprint(self) -> rrb.Blueprint:
        """Default layout: the 3D cell beside per-robot time series."""
        tabs = []
        for name in self.robots:
            tabs.append(rrb.Vertical(
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin=f"{name}/joints/q", name=f"{name}: q against limits [rad]",
                                       contents=[f"{name}/joints/q/**", f"{name}/joints/q_min/**",
                                                 f"{name}/joints/q_max/**"]),
                    rrb.TimeSeriesView(origin=f"{name}/joints/dq", name=f"{name}: q̇ estimate [rad/s]"),
                ),
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin=f"{name}/joints/tau", name=f"{name}: overlay τ [Nm]"),
                    rrb.TimeSeriesView(origin=f"{name}/joints/tau_ext", name=f"{name}: τ_ext estimate [Nm]"),
                ),
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin=f"{name}/solver", name=f"{name}: scaling, active rows"),
                    rrb.TimeSeriesView(origin=f"{name}/tasks", name=f"{name}: task errors"),
                    rrb.TimeSeriesView(origin=f"{name}/energy", name=f"{name}: kinetic energy [J]"),
                ),
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin=f"{name}/timing", name=f"{name}: loop timing [µs]"),
                    rrb.TimeSeriesView(origin=f"{name}/fri", name=f"{name}: FRI session, quality"),
                ),
                name=name,
            ))
        return rrb.Blueprint(rrb.Horizontal(rrb.Spatial3DView(origin="world", name="cell"), rrb.Tabs(*tabs),
                                            column_shares=[2, 3]), collapse_panels=True)

    def _open_output(self) -> None:
        bp = self.blueprint()
        if self.output == "rrd":
            self.rrd.parent.mkdir(parents=True, exist_ok=True)
            self.stream.save(str(self.rrd), default_blueprint=bp)
            log.info("monitor writing %s", self.rrd)
        elif self.output == "spawn":
            exe = shutil.which("rerun")
            if exe is None:
                raise PhriError("monitor: no 'rerun' viewer executable on PATH (pip install rerun-sdk)")
            with socket.socket() as s:
                s.bind(("127.0.0.1", 0))
                port = s.getsockname()[1]
            self._viewer = subprocess.Popen([exe, "--bind", "127.0.0.1", "--port", str(port)])
            time.sleep(1.0)
            self.url = f"rerun+http://127.0.0.1:{port}/proxy"
            self.stream.connect_grpc(self.url, default_blueprint=bp)
            log.info("monitor streaming to a viewer at %s", self.url)
        elif self.output == "connect":
            self.stream.connect_grpc(self.url, default_blueprint=bp)
            log.info("monitor streaming to %s", self.url)
        else:
            raise PhriError(f"monitor: unknown output {self.output!r} (rrd, spawn, connect, auto)")
        self.stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for name, rs in self.robots.items():
            for wall in walls_of(list(rs.setup.scenario.controller.constraints)):
                centre, quat = plate_pose(wall.normal, wall.offset)
                plate = rr.Boxes3D(centers=[centre], half_sizes=[[0.6, 0.6, 0.002]], quaternions=[quat],
                                   colors=[[255, 120, 0, 60]], fill_mode="solid")
                self.stream.log(f"world/{name}/walls/{wall.name}", plate, static=True)
            for i in range(len(rs.q_min)):
                self.stream.log(f"{name}/joints/q_min/{i}", rr.SeriesLines(names=f"q{i} min", widths=0.5),
                                static=True)
                self.stream.log(f"{name}/joints/q_max/{i}", rr.SeriesLines(names=f"q{i} max", widths=0.5),
                                static=True)
            for i, tn in enumerate(rs.task_names):
                self.stream.log(f"{name}/tasks/error/{i}", rr.SeriesLines(names=tn), static=True)

    # ------------------------------------------------------------------ status

    def status(self) -> dict[str, Any]:
        """The status answered on ``<cell>/monitor/status``."""
        return {
            "role": "monitor",
            "pid": os.getpid(),
            "output": self.output,
            "rrd": str(self.rrd) if self.output == "rrd" else None,
            "url": self.url if self.output != "rrd" else None,
            "robots": {n: {"states": r.states, "diags": r.diags, "rows": r.rows}
                       for n, r in self.robots.items()},
            "rows": sum(r.rows for r in self.robots.values()),
            "peers": self._peers,
            "batches": self.batches,
            "flushes": self.flushes,
            "decode": {"accepted": self.stats.accepted, "rejected": dict(self.stats.rejected)},
        }

    # ------------------------------------------------------------------ run

    def run(self, stop: StopFlag) -> int:
        """Run until stopped; returns the exit code."""
        cfg = self.cell.monitor
        self._open_output()
        session = open_session(self.cell.monitor_bus())
        states = session.declare_subscriber(f"{self.cell.name}/*/fri/state", zenoh.handlers.RingChannel(8192))
        diags = session.declare_subscriber(f"{self.cell.name}/*/control/diag",
                                           zenoh.handlers.RingChannel(4096))
        presence = Presence(session, cell_process(self.cell.name, "monitor"), self.status,
                            heartbeat_period=self.cell.timing.heartbeat_period)
        next_batch = time.monotonic() + cfg.batch_s
        next_flush = time.monotonic() + cfg.flush_s
        try:
            while not stop:
                self._drain(states, diags)
                presence.tick()
                now = time.monotonic()
                self._peers = len(session.info.peers_zid())
                if now >= next_batch:
                    next_batch = now + cfg.batch_s
                    self.send_batches()
                if now >= next_flush:
                    next_flush = now + cfg.flush_s
                    self.stream.flush()
                    self.flushes += 1
                time.sleep(0.01)
            self._drain(states, diags)
            self.send_batches()
        finally:
            presence.tick()
            presence.close()
            undeclare(states, diags)
            close_session(session)
            self.stream.flush()
            self.stream.disconnect()
            if self._viewer is not None:
                log.info("viewer left running (pid %d)", self._viewer.pid)
            log.info("monitor stopped (%s): %s", stop.name or "done", self.status()["robots"])
        return 0

    def _robot_of(self, key: str) -> RobotStreams | None:
        prefix = key.rsplit("/", 2)[0]
        return self.by_prefix.get(prefix)

    def _drain(self, states: Any, diags: Any) -> None:
        while (s := states.try_recv()) is not None:
            rs = self._robot_of(str(s.key_expr))
            if rs is None:
                continue
            try:
                msg = decode_monitoring(s.payload.to_bytes(), robot_id=rs.setup.id)
            except DecodeError as err:
                self.stats.reject(err)
                continue
            self.stats.accepted += 1
            rs.states += 1
            self.on_state(rs, msg)
        while (s := diags.try_recv()) is not None:
            rs = self._robot_of(str(s.key_expr))
            if rs is None:
                continue
            try:
                d = decode_diag(s.payload.to_bytes(), robot_id=rs.setup.id)
            except DecodeError as err:
                self.stats.reject(err)
                continue
            self.stats.accepted += 1
            rs.diags += 1
            self.on_diag(rs, d)

    def on_state(self, rs: RobotStreams, msg: Any) -> None:
        """Buffer one monitoring message (decimated) and log the 3D scene when due."""
        seq = msg.seq
        if seq % rs.decim:
            return
        t = seq * rs.dt
        rs.rows += 1
        rs.col("joints/q").add(t, msg.measured_position)
        rs.col("joints/tau_ext").add(t, msg.external_torque)
        rs.col("joints/tau_measured").add(t, msg.measured_torque)
        rs.col("fri/quality").add(t, float(msg.quality))
        rs.col("fri/session_state").add(t, float(msg.session_state))
        rs.col("fri/tracking").add(t, msg.tracking_performance)
        if seq % rs.scene_decim == 0:
            self.log_scene(rs, t, msg.measured_position)

    def on_diag(self, rs: RobotStreams, d: Any) -> None:
        """Buffer one diagnostics message."""
        t = d.seq * rs.dt
        rs.col("joints/dq").add(t, d.dq)
        rs.col("joints/tau").add(t, d.tau)
        if d.scaling.size:
            rs.col("solver/scaling").add(t, d.scaling)
        rs.col("solver/active_rows").add(t, float(d.active.sum()))
        rs.col("solver/iterations").add(t, float(d.iterations))
        if d.task_error.size:
            rs.col("tasks/error").add(t, d.task_error)
        rs.col("energy/kinetic").add(t, d.times["kinetic_energy"])
        for k in ("compute_us", "compute_us_max", "reply_us", "reply_us_max"):
            rs.col(f"timing/{k}").add(t, d.times[k])
        rs.col("control/commanding").add(t, float(int(d.flags) & 1))

    def log_scene(self, rs: RobotStreams, t: float, q: np.ndarray) -> None:
        """Log the robot's capsules, skeleton and TCP trail at robot time ``t``."""
        pts, tcp = rs.scene.update(q)
        rs.trail.append(tcp)
        if len(rs.trail) > 400:
            del rs.trail[0]
        s = self.stream
        s.set_time("robot_time", duration=t)
        base = f"world/{rs.name}"
        s.log(f"{base}/skeleton", rr.LineStrips3D([pts], radii=0.01))
        if len(rs.scene.capsules):
            caps = rr.Capsules3D(lengths=rs.scene.lengths, radii=rs.scene.radii,
                                 translations=rs.scene.translations, quaternions=rs.scene.quaternions,
                                 fill_mode="majorwireframe")
            s.log(f"{base}/capsules", caps)
        s.log(f"{base}/tcp_trail", rr.LineStrips3D([np.array(rs.trail)], radii=0.003))

    def send_batches(self) -> None:
        """Send every buffered series with ``send_columns`` and clear the buffers."""
        for rs in self.robots.values():
            for entity, c in rs.cols.items():
                if not c.t:
                    continue
                t = np.array(c.t)
                vals = np.array(c.rows, dtype=float)
                index = [rr.TimeColumn("robot_time", duration=t)]
                self.stream.send_columns(f"{rs.name}/{entity}", indexes=index,
                                         columns=rr.Scalars.columns(scalars=vals))
                if entity == "joints/q":
                    ends = [rr.TimeColumn("robot_time", duration=np.array([t[0], t[-1]]))]
                    for i in range(rs.q_min.size):
                        for side, lim in (("q_min", rs.q_min), ("q_max", rs.q_max)):
                            self.stream.send_columns(f"{rs.name}/joints/{side}/{i}", indexes=ends,
                                                     columns=rr.Scalars.columns(scalars=np.full(2, lim[i])))
                c.t.clear()
                c.rows.clear()
            self.batches += 1
