"""The Rerun monitor process: subscribes to every robot's state and diagnostics and logs them.

It never sits in a control loop: it reads ``<cell>/*/fri/state``, ``<cell>/*/control/diag`` and
``<cell>/*/geometry/critical_points`` into bounded inboxes (`Inbox`: a slow monitor drops its own
oldest samples, it never pushes back on the publishers), keeps states decimated to ``rate_hz``, and
every ``batch_s`` of a robot's time sends each time series as one ``send_columns`` batch and
flushes the recording (`MonitorNode.flush`); ``flush_s`` of wall time without a flush (no data
arriving) flushes too. The recording is disconnected on SIGTERM/SIGINT, so an ``.rrd`` file is
complete after a clean stop and keeps everything up to the last flush after a hard kill.

Memory stays bounded over a run of any length (RSS flat after warm-up):

- the ``.rrd`` file sink writes no footer (``write_footer=False``): the footer's manifest holds
  metadata of every chunk in memory until the file is closed, which grows with the recording.
  The file is a complete, valid recording without it (the viewer and ``rerun.chunk.RrdReader``
  read it); ``rerun rrd optimize <file> > <out>`` writes a compacted copy with a manifest where
  random access matters;
- the chunk batcher is driven by robot time, not by its wall-clock tick (`BATCHER_TICK` is only
  a backstop): each flush holds ``batch_s`` of robot time whatever the rate the messages arrive
  at (a burst after a stall, a lockstep cell faster than real time), so chunk sizes and the
  allocator's working set are the same at any feed speed;
- the inboxes hold copies of the payloads, not Zenoh samples: a received sample pins its whole
  receive buffer (tens of KiB for a message of a few hundred bytes), so a ring of samples
  grew by ~30 MiB per second of lag when the monitor was starved of CPU;
- every buffer is bounded: time-series rows live until the next batch, trails keep their last
  `REFERENCE_TRAIL` / `TCP_TRAIL` points, static geometry is logged once.

3D cell (``world/<robot>/...``, each robot in its base frame placed by the cell's collision
scene): link capsules, skeleton and TCP trail, the cones of rotational limits at their frame
with the frame's axis, rotational plane limits at their frame (the plane, the limited axis, the
two boundary cones ``θ_s = min``, ``θ_s = max``), the robot bodies of analytic obstacle
constraints at their frames (``SCENE_HZ``); static: Cartesian walls, analytic obstacles
(spheres, boxes; moved at ``SCENE_HZ`` when they have a velocity), the collision scene's static
obstacles (``world/obstacles``), TIMC waypoint paths and radii, the waypoints of Cartesian
tasks' ``waypoints``/``polygon`` references (relative ones placed at the first commanding
diagnostics); from the diagnostics (``SCENE_HZ``): each TIMC task's active waypoint coloured and
labelled by its mode, each Cartesian position task's current reference point and its trail;
critical points as arrows from the robot point to the obstacle point (``SCENE_HZ``, as
published by the geometry process). The other robot of a two-robot cell is drawn by its own
capsules.

Time series (``<robot>/...``): joint positions against their limits, velocity estimate, overlay
torque against the hardware limits ``±τ_max`` (the controller's clamp), the total torque
``τ = overlay + g(q)`` against the solver's torque rows (QP solvers with ``torque_max``),
measured and external torques, task scaling factors (DCTS ``sᵢ``; 1 for solvers without
scaling) and errors, active waypoint per waypoint task (``waypoints/<task>``) and TIMC mode
(``timc_mode/<task>``: 0 done, 1 interaction, 2 transition, 3 trajectory), active constraint
rows (total and per constraint), kinetic energy ``½ q̇ᵀ M q̇`` (the controller's, from its
velocity estimate), null-space kinetic energy of the first task ``½ q̇_Nᵀ M q̇_N`` with
``q̇_N = q̇ - M⁻¹Jᵀ Λ J q̇`` and acceleration energy ``½ τᵀ M(q)⁻¹ τ`` of the overlay torque
(the quantities of ch. 6, eq. 6.3; both computed here from the diagnostics' ``q``, ``q̇``,
``τ``), loop timing, FRI session and quality, smallest critical distance.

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
from collections import deque
from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import rerun as rr
import rerun.blueprint as rrb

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
    bodies_of,
    cone_lines,
    cones_of,
    paths_of,
    planes_of,
    plate_pose,
    reference_paths_of,
    scene_shapes,
    shapes_of,
    walls_of,
)
from service.nodes.diag import DiagFlags, DiagMessage, decode_diag
from service.nodes.process import StopFlag, pin_cpus, set_rt_priority
from service.tasks.factory import build_task
from service.tasks.timc import TimcMode, TimcTaskConfig

log = logging.getLogger(__name__)

SCENE_HZ = 20.0
"""Rate of the 3D scene [1/s]."""

STATE_SERIES = ("joints/q", "joints/tau_ext", "joints/tau_measured", "fri/quality", "fri/session_state",
                "fri/tracking")
"""Series (under ``<robot>/``) logged from the monitoring messages."""
DIAG_SERIES = ("joints/dq", "joints/tau", "joints/tau_total", "solver/scaling", "solver/active_rows",
               "solver/iterations", "tasks/error", "energy/kinetic", "energy/nullspace_kinetic",
               "energy/acceleration", "timing/compute_us", "timing/compute_us_max", "timing/reply_us",
               "timing/reply_us_max", "control/commanding")
"""Series (under ``<robot>/``) logged from the controller diagnostics (plus
``constraints/active/<name>`` per constraint, ``waypoints/<task>`` per waypoint task and
``timc_mode/<task>`` per TIMC task)."""
LIMIT_SERIES = ("joints/q_min", "joints/q_max", "joints/tau_max", "joints/tau_min", "joints/tau_total_max",
                "joints/tau_total_min")
"""Limit lines (under ``<robot>/``, one entity per joint ``/<i>``) drawn over the span of the data."""
MODE_COLORS = {0: [150, 150, 150], 1: [230, 60, 40], 2: [250, 190, 30], 3: [40, 190, 80]}
"""Colour of a TIMC active waypoint per mode (done, interaction, transition, trajectory)."""
REFERENCE_TRAIL = 400
"""Points kept in a reference's trail."""
TCP_TRAIL = 400
"""Points kept in the TCP trail."""
CP_SERIES = ("geometry/distance_min", "geometry/valid_rows")
"""Series (under ``<robot>/``) logged from the critical points."""
CONE_LENGTH = 0.15
"""Slant length of a drawn cone [m]."""


SPAWN_TIMEOUT = 20.0
"""Time a spawned viewer gets to listen [s]."""
BATCHER_TICK = 30.0
"""Wall-clock tick of the Rerun chunk batcher [s]: a backstop only; the monitor flushes every
``batch_s`` of robot time (and after ``flush_s`` of wall time without a flush)."""
FLUSH_TIMEOUT = 2.0
"""Longest wait of one flush for the sinks [s] (a stalled viewer connection)."""
INBOX = {"state": 8192, "diag": 4096, "critical_points": 4096}
"""Messages each inbox holds (the oldest are dropped beyond)."""


def _wait_listening(port: int, proc: subprocess.Popen[bytes], *, timeout: float) -> None:
    """Wait until ``127.0.0.1:port`` accepts connections.

    Raises:
        PhriError: ``proc`` exited, or nothing listened within ``timeout`` [s].
    """
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise PhriError(f"monitor: the viewer exited with {proc.returncode} before listening on {port}")
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise PhriError(f"monitor: the viewer did not listen on 127.0.0.1:{port} within {timeout:.0f} s")


def has_display() -> bool:
    """True when a graphical display is available."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class Inbox:
    """Received messages of one topic waiting for the monitor: ``(key, payload)`` copies, bounded.

    `put` is the Zenoh subscriber's callback (a Zenoh thread): it copies the payload out of the
    sample at once, so that the sample's receive buffer is released (a sample pins the whole
    buffer it arrived in, tens of KiB). Beyond ``capacity`` the oldest message is dropped and
    counted. ``deque`` appends and pops are atomic, the monitor's thread takes with `get`.

    Args:
        capacity: Messages held (> 0).

    Raises:
        PhriError: ``capacity`` not positive.
    """

    def __init__(self, capacity: int) -> None:
        if capacity <= 0:
            raise PhriError(f"monitor: inbox capacity must be > 0, got {capacity}")
        self.capacity = capacity
        self._queue: deque[tuple[str, bytes]] = deque(maxlen=capacity)
        self.dropped = 0
        """Messages dropped because the inbox was full."""

    def put(self, sample: Any) -> None:
        """Keep a copy of ``sample``'s key and payload (a ``zenoh.Sample``)."""
        if len(self._queue) == self.capacity:
            self.dropped += 1
        self._queue.append((str(sample.key_expr), sample.payload.to_bytes()))

    def get(self) -> tuple[str, bytes] | None:
        """The oldest message, or None when empty."""
        try:
            return self._queue.popleft()
        except IndexError:
            return None

    def __len__(self) -> int:
        return len(self._queue)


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
        self.tau_max = np.array(setup.robot.limits.torque_max, dtype=float)
        solver = setup.scenario.controller.solver
        bounds = getattr(solver, "torque_bounds", None)
        lo, hi = bounds(self.model.nv) if bounds is not None else (None, None)
        self.tau_total_bounds: tuple[np.ndarray, np.ndarray] | None = (
            (lo, hi) if lo is not None and hi is not None and np.isfinite(np.r_[lo, hi]).any() else None)
        """The solver's torque rows ``(τ_min, τ_max)`` [Nm] (None: the solver has none)."""
        self.limits: dict[str, np.ndarray] = {"joints/q_min": self.q_min, "joints/q_max": self.q_max,
                                              "joints/tau_max": self.tau_max, "joints/tau_min": -self.tau_max}
        if self.tau_total_bounds is not None:
            self.limits["joints/tau_total_min"] = self.tau_total_bounds[0]
            self.limits["joints/tau_total_max"] = self.tau_total_bounds[1]
        self.limit_of = {"joints/q": ("joints/q_min", "joints/q_max"),
                         "joints/tau": ("joints/tau_min", "joints/tau_max"),
                         "joints/tau_total": ("joints/tau_total_min", "joints/tau_total_max")}
        """Series -> its limit lines (drawn over the span of each batch of the series)."""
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
        self.planes = planes_of(list(ctrl.constraints))
        self.bodies = bodies_of(list(ctrl.constraints))
        self.shapes = shapes_of(list(ctrl.constraints))
        self.paths = paths_of(list(ctrl.tasks))
        self.reference_paths = reference_paths_of(list(ctrl.tasks))
        self.placed_paths: set[str] = set()
        self.timc_tasks = [i for i, t in enumerate(ctrl.tasks) if isinstance(t, TimcTaskConfig)]
        self.position_tasks = [i for i, t in enumerate(ctrl.tasks)
                               if getattr(t, "kind", None) == "cartesian_position"]
        self.reference_trails: dict[int, list[np.ndarray]] = {i: [] for i in self.position_tasks}
        self.next_diag_scene = -np.inf
        # the first task's Jacobian for the null-space kinetic energy, on a private model
        self.energy_model = RobotModel(setup.robot)
        self.first_task = build_task(ctrl.tasks[0], self.energy_model) if ctrl.tasks else None
        self._first_reset = False
        self.base_position, self.base_quaternion = base_pose(scene, self.name)
        self.states = 0
        self.diags = 0
        self.critical = 0
        self.rows = 0
        self.last_seq = -1
        self.t0: float | None = None
        self.next_cp_scene = -np.inf
        self.next_cp_row = -np.inf
        self.next_flush: float | None = None
        """Robot time [s] of the next batch and flush (None: at the first message)."""

    def energies(self, q: np.ndarray, dq: np.ndarray, t: float) -> tuple[float, np.ndarray]:
        """Null-space kinetic energy [J] of the first task and gravity ``g(q)`` [Nm] at ``(q, q̇)``.

        ``q̇_N = q̇ - M⁻¹Jᵀ Λ J q̇`` with ``Λ = (J M⁻¹ Jᵀ)⁺`` of the first task's ``J`` (the
        component of ``q̇`` that does not move task 1, dynamically consistent); ``½ q̇_Nᵀ M q̇_N``.
        """
        snap = self.energy_model.update(q, dq, t)
        task = self.first_task
        if task is None:
            return snap.kinetic_energy(), snap.g.copy()
        if not self._first_reset:
            task.reset(snap, t)
            self._first_reset = True
        J = task.compute(snap, t).J
        Jm = snap.M_inv @ J.T
        lam = np.linalg.pinv(J @ Jm, rcond=1e-8)
        dq_null = dq - Jm @ (lam @ (J @ dq))
        return 0.5 * float(dq_null @ snap.M @ dq_null), snap.g.copy()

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
        self.last_flush = time.monotonic()
        """Wall time (monotonic) [s] of the last flush."""
        self.inboxes = {topic: Inbox(n) for topic, n in INBOX.items()}
        """Received messages per topic (``state``, ``diag``, ``critical_points``)."""
        self._viewer: subprocess.Popen[bytes] | None = None
        self._peers = 0
        self.stream = rr.RecordingStream(
            f"phri_{cell.name}",
            batcher_config=rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=BATCHER_TICK)))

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
                    rrb.TimeSeriesView(origin=f"{name}/joints/tau",
                                       name=f"{name}: overlay τ against ±τ_max [Nm]",
                                       contents=[f"{name}/joints/tau/**", f"{name}/joints/tau_max/**",
                                                 f"{name}/joints/tau_min/**"]),
                    rrb.TimeSeriesView(origin=f"{name}/joints/tau_total",
                                       name=f"{name}: τ = overlay + g against the solver's limits [Nm]",
                                       contents=[f"{name}/joints/tau_total/**",
                                                 f"{name}/joints/tau_total_max/**",
                                                 f"{name}/joints/tau_total_min/**"]),
                    rrb.TimeSeriesView(origin=f"{name}/joints/tau_ext", name=f"{name}: τ_ext estimate [Nm]"),
                ),
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin=f"{name}/solver/scaling", name=f"{name}: task scaling factors"),
                    rrb.TimeSeriesView(origin=f"{name}/constraints", name=f"{name}: active constraint rows"),
                    rrb.TimeSeriesView(origin=f"{name}/tasks", name=f"{name}: task errors"),
                    rrb.TimeSeriesView(origin=f"{name}/waypoints", name=f"{name}: active waypoint"),
                    rrb.TimeSeriesView(origin=f"{name}/timc_mode",
                                       name=f"{name}: TIMC mode (1 interaction, 2 transition, 3 trajectory)"),
                ),
                rrb.Horizontal(
                    rrb.TimeSeriesView(origin=f"{name}/energy", name=f"{name}: kinetic energy [J]",
                                       contents=[f"{name}/energy/kinetic/**",
                                                 f"{name}/energy/nullspace_kinetic/**"]),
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
            self.stream.save(str(self.rrd), default_blueprint=bp, write_footer=False)
            log.info("monitor writing %s", self.rrd)
        elif self.output == "spawn":
            exe = shutil.which("rerun")
            if exe is None:
                raise PhriError("monitor: no 'rerun' viewer executable on PATH (pip install rerun-sdk)")
            with socket.socket() as s:
                s.bind(("127.0.0.1", 0))
                port = s.getsockname()[1]
            self._viewer = subprocess.Popen([exe, "--bind", "127.0.0.1", "--port", str(port)])
            _wait_listening(port, self._viewer, timeout=SPAWN_TIMEOUT)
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
            for ref in rs.reference_paths:
                if not ref.relative:
                    self.log_reference_path(rs, ref.name, ref.points)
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
            labels = {"joints/q_min": "q{} min", "joints/q_max": "q{} max", "joints/tau_max": "τ{} max",
                      "joints/tau_min": "τ{} min", "joints/tau_total_max": "τ{} solver max",
                      "joints/tau_total_min": "τ{} solver min"}
            for entity in rs.limits:
                for i in range(len(rs.q_min)):
                    s.log(f"{name}/{entity}/{i}", rr.SeriesLines(names=labels[entity].format(i), widths=0.5),
                          static=True)
            n = len(rs.q_min)
            for entity, prefix in (("joints/q", "q"), ("joints/dq", "q̇"), ("joints/tau", "τ"),
                                   ("joints/tau_total", "τ_total"), ("joints/tau_ext", "τ_ext"),
                                   ("joints/tau_measured", "τ_meas")):
                s.log(f"{name}/{entity}", rr.SeriesLines(names=[f"{prefix}{i}" for i in range(n)]),
                      static=True)
            if rs.task_names:
                s.log(f"{name}/tasks/error", rr.SeriesLines(names=rs.task_names), static=True)
                s.log(f"{name}/solver/scaling", rr.SeriesLines(names=rs.task_names), static=True)
            s.log(f"{name}/energy/nullspace_kinetic",
                  rr.SeriesLines(names=f"null space of {rs.task_names[0] if rs.task_names else '-'}"),
                  static=True)
            for i in rs.timc_tasks:
                s.log(f"{name}/timc_mode/{rs.task_names[i]}", rr.SeriesLines(names=rs.task_names[i]),
                      static=True)

    def log_reference_path(self, rs: RobotStreams, task: str, points: np.ndarray) -> None:
        """Log the placed waypoints of a Cartesian task's reference (static)."""
        base = f"world/{rs.name}/references/{task}"
        self.stream.log(f"{base}/path", rr.LineStrips3D([points], radii=0.001, colors=[[200, 80, 255]]),
                        static=True)
        self.stream.log(f"{base}/waypoints", rr.Points3D(points, radii=0.003, colors=[[200, 80, 255]]),
                        static=True)
        rs.placed_paths.add(task)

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
            "dropped": {topic: inbox.dropped for topic, inbox in self.inboxes.items()},
        }

    # ------------------------------------------------------------------ run

    def run(self, stop: StopFlag) -> int:
        """Run until stopped; returns the exit code."""
        cfg = self.cell.monitor
        pin_cpus(cfg.process.cpu)  # before the recording stream and the bus start their threads
        set_rt_priority(cfg.process.rt_priority)
        self._open_output()
        session = open_session(self.cell.monitor_bus())
        keys = {"state": "fri/state", "diag": "control/diag", "critical_points": "geometry/critical_points"}
        subs = [session.declare_subscriber(f"{self.cell.name}/*/{keys[topic]}", self.inboxes[topic].put)
                for topic in keys]
        presence = Presence(session, cell_process(self.cell.name, "monitor"), self.status,
                            heartbeat_period=self.cell.timing.heartbeat_period)
        self.last_flush = time.monotonic()
        log.info("monitor up: %d robots, output %s", len(self.cell.robots), self.output)
        try:
            while not stop:
                self._drain()
                presence.tick()
                self._peers = len(session.info.peers_zid())
                if time.monotonic() - self.last_flush >= cfg.flush_s:
                    self.flush()  # nothing arrived for a while: what is buffered goes out
                time.sleep(0.01)
            self._drain()
        finally:
            presence.tick()
            presence.close()
            undeclare(*subs)
            close_session(session)
            self.flush()
            self.stream.disconnect()
            if self._viewer is not None:
                log.info("viewer left running (pid %d)", self._viewer.pid)
            log.info("monitor stopped (%s): %s", stop.name or "done", self.status()["robots"])
        return 0

    def _robot_of(self, key: str) -> RobotStreams | None:
        prefix = key.rsplit("/", 2)[0]
        return self.by_prefix.get(prefix)

    def _drain(self) -> None:
        for topic, inbox in self.inboxes.items():
            while (msg := inbox.get()) is not None:
                self.handle(topic, *msg)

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
            self._flush_due(rs, msg.seq * rs.dt)
        elif topic == "diag":
            rs.diags += 1
            self.on_diag(rs, msg)
        else:
            rs.critical += 1
            self.on_critical_points(rs, msg)

    def _flush_due(self, rs: RobotStreams, t: float) -> None:
        """Flush when the robot time ``t`` [s] of ``rs``'s states reached its next batch.

        The states (every cycle, commanding or not) are the robot's clock; diagnostics and
        critical points ride along. A clock that jumps back (a restarted driver) starts over.
        """
        batch = self.cell.monitor.batch_s
        if rs.next_flush is None or t < rs.next_flush - 2.0 * batch:
            rs.next_flush = t + batch
        elif t >= rs.next_flush:
            rs.next_flush = t + batch
            self.flush()

    def flush(self) -> None:
        """Send every buffered series (`send_batches`) and flush the recording to its sinks."""
        self.send_batches()
        self.stream.flush(timeout_sec=FLUSH_TIMEOUT)
        self.flushes += 1
        self.last_flush = time.monotonic()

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

    def on_diag(self, rs: RobotStreams, d: DiagMessage) -> None:
        """Buffer one diagnostics message and log the task targets when due."""
        t = d.seq * rs.dt
        commanding = bool(d.flags & DiagFlags.COMMANDING)
        e_null, g = rs.energies(d.q, d.dq, t) if commanding else (0.0, None)
        rs.col("joints/dq").add(t, d.dq)
        rs.col("joints/tau").add(t, d.tau)
        if g is not None:
            rs.col("joints/tau_total").add(t, d.tau + g)
        rs.col("energy/nullspace_kinetic").add(t, e_null)
        if commanding:  # the task state is the solver's of this cycle only while commanding
            if d.scaling.size:
                rs.col("solver/scaling").add(t, d.scaling)
            if d.task_error.size:
                rs.col("tasks/error").add(t, d.task_error)
            for i, name in enumerate(rs.task_names[:d.waypoint.size]):
                if d.waypoint[i] >= 0.0:
                    rs.col(f"waypoints/{name}").add(t, float(d.waypoint[i]))
                if d.mode[i] >= 0.0:
                    rs.col(f"timc_mode/{name}").add(t, float(d.mode[i]))
            self.log_targets(rs, t, d)
        rs.col("solver/active_rows").add(t, float(d.active.sum()))
        rs.col("solver/iterations").add(t, float(d.iterations))
        for name, first, rows in rs.constraint_rows:
            if first + rows <= d.active.size:
                rs.col(f"constraints/active/{name}").add(t, float(d.active[first:first + rows].sum()))
        rs.col("energy/kinetic").add(t, d.times["kinetic_energy"])
        rs.col("energy/acceleration").add(t, rs.acceleration_energy(d.q, d.tau) if commanding else 0.0)
        for k in ("compute_us", "compute_us_max", "reply_us", "reply_us_max"):
            rs.col(f"timing/{k}").add(t, d.times[k])
        rs.col("control/commanding").add(t, float(int(d.flags) & 1))

    def log_targets(self, rs: RobotStreams, t: float, d: DiagMessage) -> None:
        """Log (at ``SCENE_HZ``) TIMC active waypoints by mode and Cartesian reference points."""
        for ref in rs.reference_paths:
            if ref.name not in rs.placed_paths and ref.task < d.waypoint.size and d.waypoint[ref.task] >= 0:
                points = ref.anchored(int(d.waypoint[ref.task]), d.target[ref.task])
                self.log_reference_path(rs, ref.name, points)
        if t < rs.next_diag_scene:
            return
        rs.next_diag_scene = t + 1.0 / SCENE_HZ - 0.5 * rs.dt
        s = self.stream
        s.set_time("robot_time", duration=t)
        base = f"world/{rs.name}"
        for i in rs.timc_tasks:
            if i >= d.mode.size:
                continue
            mode = int(d.mode[i])
            label = TimcMode(mode).name.lower() if mode in TimcMode._value2member_map_ else str(mode)
            s.log(f"{base}/timc/{rs.task_names[i]}/active",
                  rr.Points3D([d.target[i]], radii=0.006, colors=[MODE_COLORS.get(mode, [255, 255, 255])],
                              labels=[f"w{int(d.waypoint[i])} {label}"]))
        for i in rs.position_tasks:
            if i >= d.target.shape[0]:
                continue
            trail = rs.reference_trails[i]
            trail.append(d.target[i].copy())
            if len(trail) > REFERENCE_TRAIL:
                del trail[0]
            name = rs.task_names[i]
            s.log(f"{base}/references/{name}/target",
                  rr.Points3D([d.target[i]], radii=0.005, colors=[[200, 80, 255]], labels=[name]))
            s.log(f"{base}/references/{name}/trail",
                  rr.LineStrips3D([np.array(trail)], radii=0.001, colors=[[200, 80, 255, 120]]))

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
        if len(rs.trail) > TCP_TRAIL:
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
        for plane in rs.planes:
            R, p = rs.scene.frame_pose(plane.frame)
            top, bottom = plane.boundary_angles()
            strips = cone_lines(p, plane.normal, top, CONE_LENGTH) + cone_lines(p, plane.normal, bottom,
                                                                               CONE_LENGTH)
            centre, quat = plate_pose(plane.normal, 0.0)
            s.log(f"{base}/planes/{plane.name}",
                  rr.Boxes3D(centers=[p + centre], half_sizes=[[CONE_LENGTH, CONE_LENGTH, 0.001]],
                             quaternions=[quat], colors=[[255, 180, 0, 50]], fill_mode="solid"))
            s.log(f"{base}/planes/{plane.name}/limits",
                  rr.LineStrips3D(strips, radii=0.0008, colors=[[255, 180, 0]]))
            s.log(f"{base}/planes/{plane.name}/axis",
                  rr.Arrows3D(origins=[p], vectors=[CONE_LENGTH * (R @ plane.axis)], radii=0.003,
                              colors=[[255, 80, 0]]))
        for body in rs.bodies:
            R, p = rs.scene.frame_pose(body.frame)
            shape = body.placed(R, p)
            s.log(f"{base}/bodies/{body.constraint}/{body.name}", _shape_archetype(shape, shape.center))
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
                ends = [rr.TimeColumn("robot_time", duration=np.array([t[0], t[-1]]))]
                for side in rs.limit_of.get(entity, ()):
                    lim = rs.limits.get(side, np.zeros(0))
                    for i in range(lim.size):
                        if np.isfinite(lim[i]):
                            self.stream.send_columns(f"{rs.name}/{side}/{i}", indexes=ends,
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
