"""The Rerun monitor process: subscribes to every robot's state and diagnostics and logs them.

It never sits in a control loop: it reads ``<cell>/*/fri/state``, ``<cell>/*/control/diag`` and
``<cell>/*/geometry/critical_points`` from ring channels (a slow monitor drops its own oldest
samples, it never pushes back on the publishers), keeps states decimated to ``rate_hz``, and
every ``batch_s`` sends each time series as one ``send_columns`` batch. The recording is flushed
every ``flush_s`` and disconnected on SIGTERM/SIGINT, so an ``.rrd`` file is complete after a
clean stop and keeps everything up to the last flush after a hard kill.

3D cell (``world/<robot>/...``, each robot in its base frame placed by the cell's collision
scene): link capsules, skeleton and TCP trail, the cones of rotational limits at their frame
with the frame's axis (``SCENE_HZ``); static: Cartesian walls, analytic obstacles (spheres,
boxes; moved at ``SCENE_HZ`` when they have a velocity), the collision scene's static obstacles
(``world/obstacles``), TIMC waypoint paths; critical points as arrows from the robot point to the
obstacle point (``SCENE_HZ``, as published by the geometry process). The other robot of a
two-robot cell is drawn by its own capsules.

Time series (``<robot>/...``): joint positions against their limits, velocity estimate, overlay,
measured and external torques, task scaling factors and errors, active constraint rows (total
and per constraint), kinetic and acceleration energy (``½ τᵀ M(q)⁻¹ τ`` of the overlay torque,
the quantity of eq. 6.3, computed here from the diagnostics), loop timing, FRI session and
quality, smallest critical distance.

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
import pinocchio as pin
import rerun as rr
import rerun.blueprint as rrb
import zenoh

from drivers.fri.wire import DecodeError, DecodeStats, decode_monitoring
from geometry.messages import decode_critical_points
from service.bus.keys import cell_process
from service.bus.presence import Presence
from service.bus.session import close_session, open_session, undeclare
from service.config.base import load_yaml_model
from service.config.cell import CellConfig, RobotSetup, load_robot_setup
from service.constraints.factory import build_constraints
from service.errors import PhriError
from service.model.robot_model import RobotModel
from service.monitor.scene import (
    RobotScene,
    Shape,
    base_pose,
    cone_lines,
    cones_of,
    paths_of,
    plate_pose,
    scene_shapes,
    shapes_of,
    walls_of,
)
from service.nodes.diag import decode_diag
from service.nodes.process import StopFlag

log = logging.getLogger(__name__)

SCENE_HZ = 20.0
"""Rate of the 3D scene [1/s]."""

STATE_SERIES = ("joints/q", "joints/tau_ext", "joints/tau_measured", "fri/quality", "fri/session_state",
                "fri/tracking")
"""Series (under ``<robot>/``) logged from the monitoring messages."""
DIAG_SERIES = ("joints/dq", "joints/tau", "solver/scaling", "solver/active_rows", "solver/iterations",
               "tasks/error", "energy/kinetic", "energy/acceleration", "timing/compute_us",
               "timing/compute_us_max", "timing/reply_us", "timing/reply_us_max", "control/commanding")
"""Series (under ``<robot>/``) logged from the controller diagnostics (plus
``constraints/active/<name>`` per constraint)."""
CP_SERIES = ("geometry/distance_min", "geometry/valid_rows")
"""Series (under ``<robot>/``) logged from the critical points."""
CONE_LENGTH = 0.15
"""Slant length of a drawn cone [m]."""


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
    """Decimation, buffers and the 3D scene of one robot.

    Args:
        setup: The robot with its scenario.
        rate_hz: Rows per second of each time series.
        scene: The cell's collision-scene config (None: the cell has none).
    """

    def __init__(self, setup: RobotSetup, rate_hz: float, scene: object | None = None) -> None:
        self.setup = setup
        self.name = setup.entry.name
        self.dt = setup.dt
        self.decim = max(1, round(1.0 / (rate_hz * self.dt)))
        self.period = 1.0 / rate_hz
        self.scene_decim = max(1, round(1.0 / (SCENE_HZ * self.dt)))
        self.model = RobotModel(setup.robot)
        self.scene = RobotScene(self.model)
        self._data = self.model.model.createData()
        self.q_min = np.array(setup.robot.limits.position_min)
        self.q_max = np.array(setup.robot.limits.position_max)
        self.cols: dict[str, _Columns] = {}
        self.trail: list[np.ndarray] = []
        ctrl = setup.scenario.controller
        self.task_names = [t.name for t in ctrl.tasks]
        self.constraint_rows: list[tuple[str, int, int]] = []
        """``(name, first row, rows)`` of every constraint in the solver's row order."""
        start = 0
        for con in build_constraints(list(ctrl.constraints), RobotModel(setup.robot)):
            self.constraint_rows.append((con.name, start, con.dim))
            start += con.dim
        self.cones = cones_of(list(ctrl.constraints))
        self.shapes = shapes_of(list(ctrl.constraints))
        self.paths = paths_of(list(ctrl.tasks))
        self.base_position, self.base_quaternion = base_pose(scene, self.name)
        self.states = 0
        self.diags = 0
        self.critical = 0
        self.rows = 0
        self.last_seq = -1
        self.t0: float | None = None
        self.next_cp_scene = -np.inf
        self.next_cp_row = -np.inf

    def acceleration_energy(self, q: np.ndarray, tau: np.ndarray) -> float:
        """Acceleration energy ``½ τᵀ M(q)⁻¹ τ`` [J/s²] of an overlay torque ``τ`` [Nm] at ``q`` [rad]."""
        M = pin.crba(self.model.model, self._data, q)
        M = np.triu(M) + np.triu(M, 1).T
        return 0.5 * float(tau @ np.linalg.solve(M, tau))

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
        self.scene_cfg: Any = None
        if cell.geometry is not None:
            from geometry.distance import SceneConfig

            self.scene_cfg = load_yaml_model(cell.geometry.scene, SceneConfig)
        self.robots = {r.name: RobotStreams(load_robot_setup(cell, r.name), cfg.rate_hz, self.scene_cfg)
                       for r in cell.robots}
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
                    rrb.TimeSeriesView(origin=f"{name}/solver/scaling", name=f"{name}: task scaling factors"),
                    rrb.TimeSeriesView(origin=f"{name}/constraints", name=f"{name}: active constraint rows"),
                    rrb.TimeSeriesView(origin=f"{name}/tasks", name=f"{name}: task errors"),
                ),
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin=f"{name}/energy/kinetic", name=f"{name}: kinetic energy [J]"),
                    rrb.TimeSeriesView(origin=f"{name}/energy/acceleration",
                                       name=f"{name}: acceleration energy [J/s²]"),
                    rrb.TimeSeriesView(origin=f"{name}/geometry", name=f"{name}: critical distance [m]"),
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
        self.log_static()

    def log_static(self) -> None:
        """Log what does not move: base poses, walls, fixed obstacles, TIMC paths, limit and legend rows."""
        s = self.stream
        s.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if self.scene_cfg is not None:
            for shape in scene_shapes(self.scene_cfg):
                s.log(f"world/obstacles/{shape.name}", _shape_archetype(shape, shape.center), static=True)
        for name, rs in self.robots.items():
            base = f"world/{name}"
            s.log(base, rr.Transform3D(translation=rs.base_position,
                                       quaternion=rr.Quaternion(xyzw=rs.base_quaternion)), static=True)
            for wall in walls_of(list(rs.setup.scenario.controller.constraints)):
                centre, quat = plate_pose(wall.normal, wall.offset)
                plate = rr.Boxes3D(centers=[centre], half_sizes=[[0.6, 0.6, 0.002]], quaternions=[quat],
                                   colors=[[255, 120, 0, 60]], fill_mode="solid")
                s.log(f"{base}/walls/{wall.name}", plate, static=True)
            for shape in rs.shapes:
                if not np.any(shape.velocity):
                    s.log(f"{base}/obstacles/{shape.name}", _shape_archetype(shape, shape.center),
                          static=True)
            for path in rs.paths:
                s.log(f"{base}/timc/{path.name}/path", rr.LineStrips3D([path.points], radii=0.001,
                                                                       colors=[[80, 160, 255]]), static=True)
                s.log(f"{base}/timc/{path.name}/waypoints",
                      rr.Points3D(path.points, radii=0.002, colors=[[80, 160, 255]]), static=True)
                ends = path.points[[0, -1]]
                for label, r in (("r_i", path.r_i), ("r_e", path.r_e)):
                    s.log(f"{base}/timc/{path.name}/{label}",
                          rr.Ellipsoids3D(centers=ends, half_sizes=np.full((2, 3), r),
                                          colors=[[80, 160, 255, 40]],
                                          labels=[f"{label} first", f"{label} last"]), static=True)
            for i in range(len(rs.q_min)):
                s.log(f"{name}/joints/q_min/{i}", rr.SeriesLines(names=f"q{i} min", widths=0.5), static=True)
                s.log(f"{name}/joints/q_max/{i}", rr.SeriesLines(names=f"q{i} max", widths=0.5), static=True)
            n = len(rs.q_min)
            for entity, prefix in (("joints/q", "q"), ("joints/dq", "q̇"), ("joints/tau", "τ"),
                                   ("joints/tau_ext", "τ_ext"), ("joints/tau_measured", "τ_meas")):
                s.log(f"{name}/{entity}", rr.SeriesLines(names=[f"{prefix}{i}" for i in range(n)]),
                      static=True)
            if rs.task_names:
                s.log(f"{name}/tasks/error", rr.SeriesLines(names=rs.task_names), static=True)
                s.log(f"{name}/solver/scaling", rr.SeriesLines(names=rs.task_names), static=True)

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
        points = session.declare_subscriber(f"{self.cell.name}/*/geometry/critical_points",
                                            zenoh.handlers.RingChannel(4096))
        subs = (states, diags, points)
        presence = Presence(session, cell_process(self.cell.name, "monitor"), self.status,
                            heartbeat_period=self.cell.timing.heartbeat_period)
        next_batch = time.monotonic() + cfg.batch_s
        next_flush = time.monotonic() + cfg.flush_s
        try:
            while not stop:
                self._drain(*subs)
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
            self._drain(*subs)
            self.send_batches()
        finally:
            presence.tick()
            presence.close()
            undeclare(*subs)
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

    def _drain(self, states: Any, diags: Any, points: Any) -> None:
        for topic, sub in (("state", states), ("diag", diags), ("critical_points", points)):
            while (sample := sub.try_recv()) is not None:
                self.handle(topic, str(sample.key_expr), sample.payload.to_bytes())

    def handle(self, topic: str, key: str, payload: bytes) -> None:
        """Decode and log one received message; malformed ones are counted by reason.

        Args:
            topic: ``state``, ``diag`` or ``critical_points``.
            key: The sample's key expression (``<cell>/<robot>/...``).
            payload: The message bytes.
        """
        rs = self._robot_of(key)
        if rs is None:
            return
        try:
            if topic == "state":
                msg: Any = decode_monitoring(payload, robot_id=rs.setup.id)
            elif topic == "diag":
                msg = decode_diag(payload, robot_id=rs.setup.id)
            else:
                msg = decode_critical_points(payload, robot_id=rs.setup.id)
        except DecodeError as err:
            self.stats.reject(err)
            return
        self.stats.accepted += 1
        if topic == "state":
            rs.states += 1
            self.on_state(rs, msg)
        elif topic == "diag":
            rs.diags += 1
            self.on_diag(rs, msg)
        else:
            rs.critical += 1
            self.on_critical_points(rs, msg)

    def on_state(self, rs: RobotStreams, msg: Any) -> None:
        """Buffer one monitoring message (decimated) and log the 3D scene when due."""
        seq = msg.seq
        if seq % rs.decim:
            return
        t = seq * rs.dt
        if rs.t0 is None:
            rs.t0 = t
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
        for name, first, rows in rs.constraint_rows:
            if first + rows <= d.active.size:
                rs.col(f"constraints/active/{name}").add(t, float(d.active[first:first + rows].sum()))
        rs.col("energy/kinetic").add(t, d.times["kinetic_energy"])
        commanding = bool(int(d.flags) & 1)
        rs.col("energy/acceleration").add(t, rs.acceleration_energy(d.q, d.tau) if commanding else 0.0)
        for k in ("compute_us", "compute_us_max", "reply_us", "reply_us_max"):
            rs.col(f"timing/{k}").add(t, d.times[k])
        rs.col("control/commanding").add(t, float(int(d.flags) & 1))

    def on_critical_points(self, rs: RobotStreams, m: Any) -> None:
        """Log one critical-points message: arrows at ``SCENE_HZ``, the smallest distance at ``rate_hz``."""
        t = m.seq * rs.dt
        valid = m.rows[:, 0] == 1.0
        if t >= rs.next_cp_row:
            rs.next_cp_row = t + rs.period - 0.5 * rs.dt
            dmin = float(m.rows[valid, 1].min()) if valid.any() else np.inf
            rs.col("geometry/distance_min").add(t, dmin if np.isfinite(dmin) else np.nan)
            rs.col("geometry/valid_rows").add(t, float(valid.sum()))
        if t < rs.next_cp_scene:
            return
        rs.next_cp_scene = t + 1.0 / SCENE_HZ - 0.5 * rs.dt
        rows = m.rows[valid]
        self.stream.set_time("robot_time", duration=t)
        dist = rows[:, 1]
        colors = np.where((dist < 0.05)[:, None], [[230, 40, 40]], [[40, 200, 90]])
        self.stream.log(f"world/{rs.name}/critical_points",
                        rr.Arrows3D(origins=rows[:, 3:6], vectors=rows[:, 6:9] - rows[:, 3:6], radii=0.002,
                                    colors=colors, labels=[f"{v * 100:.1f} cm" for v in dist],
                                    show_labels=False))

    def log_scene(self, rs: RobotStreams, t: float, q: np.ndarray) -> None:
        """Log the robot's capsules, skeleton, TCP trail, cones and moving obstacles at robot time ``t``."""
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
        for cone in rs.cones:
            R, p = rs.scene.frame_pose(cone.frame)
            strips = cone_lines(p, cone.reference, cone.max, CONE_LENGTH)
            if cone.min > 0.0:
                strips += cone_lines(p, cone.reference, cone.min, CONE_LENGTH)
            s.log(f"{base}/cones/{cone.name}", rr.LineStrips3D(strips, radii=0.001, colors=[[255, 180, 0]]))
            s.log(f"{base}/cones/{cone.name}/axis",
                  rr.Arrows3D(origins=[p], vectors=[CONE_LENGTH * (R @ cone.axis)], radii=0.003,
                              colors=[[255, 80, 0]]))
        elapsed = t - (rs.t0 if rs.t0 is not None else t)
        for shape in rs.shapes:
            if np.any(shape.velocity):
                s.log(f"{base}/obstacles/{shape.name}",
                      _shape_archetype(shape, shape.center + elapsed * shape.velocity))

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


def _shape_archetype(shape: Shape, center: np.ndarray) -> Any:
    """The Rerun archetype of an obstacle at ``center`` [m]."""
    color = [[120, 120, 140, 110]]
    if shape.kind == "box" and shape.half_sizes is not None and shape.quaternion is not None:
        return rr.Boxes3D(centers=[center], half_sizes=[shape.half_sizes], quaternions=[shape.quaternion],
                          colors=color, fill_mode="solid", labels=[shape.name])
    if shape.kind == "capsule" and shape.a is not None and shape.b is not None:
        axis = shape.b - shape.a
        length = float(np.linalg.norm(axis))
        quat = np.array([0.0, 0.0, 0.0, 1.0])
        if length > 0.0:
            z = np.array([0.0, 0.0, 1.0])
            quat = np.asarray(pin.Quaternion.FromTwoVectors(z, axis / length).coeffs())
        start = center - 0.5 * axis
        return rr.Capsules3D(lengths=[length], radii=[shape.radius], translations=[start], quaternions=[quat],
                             colors=color, labels=[shape.name])
    return rr.Ellipsoids3D(centers=[center], half_sizes=[[shape.radius] * 3], colors=color, fill_mode="solid",
                           labels=[shape.name])
