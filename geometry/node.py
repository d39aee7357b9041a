"""The geometry process: FCL critical points of every robot of a cell, on the bus.

``phri geometry <cell.yaml>`` subscribes to ``<cell>/*/fri/state`` (one channel, read by its main
thread: no Python runs on Zenoh's threads), takes the states of every robot of the cell's
collision scene (`GeometryConfig.scene`; others are counted and ignored), estimates each
robot's joint velocity from its measured positions (filtered differences, as the controller;
FRI gives no velocity), places the link capsules from one forward-kinematics call per robot
(`CollisionScene.set_joint_state`), runs the `CollisionScene` and publishes, per robot, the
critical points of its pairs on ``<cell>/<robot>/geometry/critical_points``
(`geometry.messages`), with the sequence counter and robot time of that robot's state.

Timing:

- ``lockstep``: one cycle as soon as every robot has a new state (the drivers step together
  because every controller of the scene waits for the message of its state's counter before it
  answers), so the run is deterministic. Timestamps are robot times (the drivers start together,
  so their clocks agree). Robots out of step (a driver that stepped without its controller at
  start-up, or robots that ran on while the geometry process was down) are brought level: a
  cycle needs new states only of the robots *behind* (robot time within half a period of the
  oldest) and answers only those; a robot ahead gets no message (its controller waits, then
  steps on old data, which holds its rows) until the others have caught up. While robots are out
  of step (robot times more than half a period apart) no critical points are computed from
  their states: the robots behind get an `UNPAIRED` message (their controllers' lockstep wait
  ends, their obstacle rows stay on the conservative hold and brake), so the first points after
  an outage are again of both robots' states at one robot time.
- ``realtime``: cycles at ``rate_hz`` on the newest states. The other robots' states are
  placed on the controlled robot's clock by their arrival times: a row's timestamp is the robot
  time of the oldest state it used.

A robot without rows (``avoid: []``) still gets a message each cycle (the lockstep barrier).
Liveliness, heartbeat and status as every cell process (``<cell>/geometry/...``).
"""

from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.fri.wire import DecodeError, DecodeStats, decode_monitoring
from geometry.distance import CollisionScene, SceneConfig
from geometry.messages import UNPAIRED, CriticalPointsEncoder
from service.bus.inbox import Inbox
from service.bus.keys import all_states, cell_process
from service.bus.presence import Presence
from service.bus.session import close_session, open_session, undeclare
from service.config.base import load_yaml_model
from service.config.cell import CellConfig, Mode, RobotSetup, load_robot_setup
from service.control.velocity import VelocityEstimator
from service.errors import ConfigError
from service.model.robot_model import RobotModel
from service.model.snapshot import ModelSnapshot
from service.nodes.gc_guard import GcGuard
from service.nodes.process import StopFlag, pin_cpus, set_rt_priority, set_timer_slack
from service.nodes.stats import TimingLog, write_exit_files

log = logging.getLogger(__name__)

_HOUSEKEEPING = 0.005


@dataclass(slots=True)
class _RobotState:
    setup: RobotSetup
    model: RobotModel
    velocity: VelocityEstimator
    encoder: CriticalPointsEncoder
    publisher: Any = None
    seq: int = -1
    t: float = -math.inf  # robot time of the newest state [s]
    arrival: float = -math.inf  # perf_counter at its arrival [s]
    fresh: bool = False  # a state newer than the last cycle arrived
    published: int = 0
    snap: ModelSnapshot | None = None
    q: Any = field(default=None)


def load_scene(cell: CellConfig) -> CollisionScene:
    """Load and build the cell's collision scene; its robots must be robots of the cell.

    Raises:
        ConfigError: No geometry section, a bad scene file, or unknown robot names.
    """
    if cell.geometry is None:
        raise ConfigError(f"cell {cell.name!r}: no geometry section")
    scene = load_yaml_model(cell.geometry.scene, SceneConfig).build()
    names = [r.name for r in cell.robots]
    unknown = sorted(set(scene.robots) - set(names))
    if unknown:
        raise ConfigError(f"{cell.geometry.scene}: robots {unknown} are not robots of the cell {names}")
    return scene


class GeometryNode:
    """The geometry process of one cell.

    Args:
        cell: The cell (with a ``geometry`` section).
        mode: Timing mode (default: the cell's).
        summary: Write the final status (JSON) here on exit.
        compute_log: Write every cycle's compute time [µs] (``.npy``) here on exit.
    """

    def __init__(self, cell: CellConfig, *, mode: Mode | None = None, summary: Path | None = None,
                 compute_log: Path | None = None) -> None:
        if cell.geometry is None:
            raise ConfigError(f"cell {cell.name!r}: no geometry section")
        self.cell = cell
        self.cfg = cell.geometry
        self.mode: Mode = mode or cell.timing.mode
        self.summary_path = summary
        self.compute_path = compute_log
        self.scene = load_scene(cell)
        self.stats = DecodeStats()
        self.compute = TimingLog(keep_all=compute_log is not None)
        self.stages = {k: TimingLog() for k in ("kinematics", "scene", "rows")}
        """Compute time of the cycle's stages [µs]: forward kinematics of every robot
        (`CollisionScene.set_joint_state`), `CollisionScene.compute`, rows."""
        self.robots: dict[str, _RobotState] = {}
        for name in self.scene.robots:
            setup = load_robot_setup(cell, name)
            model = RobotModel(setup.robot, frames=self.scene.frames(name))
            vel = VelocityEstimator(model.nv, setup.dt, self.cfg.velocity_filter_hz)
            enc = CriticalPointsEncoder(setup.id, len(self.scene.pair_names(name)))
            self.scene.attach_model(name, model.model)
            self.robots[name] = _RobotState(setup, model, vel, enc)
        self._by_key = {rs.setup.keys.state: name for name, rs in self.robots.items()}
        self._robot_list = list(self.robots.values())
        self.cycles = 0
        self.unpaired = 0
        """Lockstep cycles answered without critical points (robots out of step)."""
        self.skipped = 0
        self.last_seq = -1
        self._compute_max = 0.0
        self.errors: list[str] = []
        self.other_states = 0
        """States received of robots that are not in the scene (ignored)."""
        self.gc = GcGuard()

    # ------------------------------------------------------------------ status

    def status(self) -> dict[str, Any]:
        """The status answered on ``<cell>/geometry/status``."""
        return {
            "role": "geometry",
            "pid": os.getpid(),
            "mode": self.mode,
            "rate_hz": self.cfg.rate_hz,
            "cycles": self.cycles,
            "unpaired": self.unpaired,
            "pairs": self.scene.pair_count,
            "near_pairs": self.scene.near_count,
            "compute_us": self.compute.summary(),
            "stages_us": {k: v.summary() for k, v in self.stages.items()},
            "robots": {n: {"seq": rs.seq, "t": rs.t, "rows": rs.encoder.m, "published": rs.published}
                       for n, rs in self.robots.items()},
            "decode": {"accepted": self.stats.accepted, "rejected": dict(self.stats.rejected)},
            "other_states": self.other_states,
            "gc": self.gc.summary(),
            "errors": self.errors[-10:],
        }

    # ------------------------------------------------------------------ run

    def run(self, stop: StopFlag) -> int:
        """Run until stopped; returns the exit code (0 ok)."""
        set_timer_slack()
        pin_cpus(self.cfg.process.cpu)
        set_rt_priority(self.cfg.process.rt_priority)
        self._warm_up()
        timing = self.cell.timing
        session = open_session(self.cell.geometry_bus())
        # one channel for every robot's states, read by this thread: no Python runs on Zenoh's
        # threads (no GIL hand-off there, and no lock of Zenoh's held while waiting for the GIL)
        inbox = Inbox(session, all_states(self.cell.name), capacity=64 * len(self.robots), keep_newest=True)
        for rs in self.robots.values():
            rs.publisher = session.declare_publisher(rs.setup.keys.critical_points, express=True)
        presence = Presence(session, cell_process(self.cell.name, "geometry"), self.status,
                            heartbeat_period=timing.heartbeat_period)
        self.gc.freeze()
        log.info("geometry up: %s mode, %d robots, %d pairs, rate %.0f Hz, polling %.1f ms for each state",
                 self.mode, len(self.robots), self.scene.pair_count, self.cfg.rate_hz, self.cfg.spin * 1e3)
        code = 0
        try:
            self._loop(stop, presence, inbox)
        except Exception as exc:
            self.errors.append(f"{type(exc).__name__}: {exc}")
            log.exception("geometry loop failed")
            code = 1
        finally:
            write_exit_files(self.summary_path, self.status, self.compute_path, self.compute)
            presence.tick()
            presence.close()
            inbox.close()
            undeclare(*(rs.publisher for rs in self.robots.values()))
            close_session(session)
            self.gc.close()
            log.info("geometry stopped (%s) after %d cycles", stop.name or "done", self.cycles)
        return code

    def _warm_up(self, cycles: int = 20) -> None:
        """A few cycles at the scenarios' initial postures (first calls are slow)."""
        for _ in range(cycles):
            for name, rs in self.robots.items():
                q = np.array(rs.setup.scenario.initial.q, dtype=float)
                self.scene.set_joint_state(name, q, np.zeros(rs.model.nv), 0.0)
            self.scene.compute()
            for name, rs in self.robots.items():
                self.scene.write_rows(name, rs.encoder.rows)

    def _take(self, name: str, data: bytes, now: float) -> None:
        rs = self.robots[name]
        try:
            msg = decode_monitoring(data, n=rs.model.nv, robot_id=rs.setup.id)
        except DecodeError as err:
            self.stats.reject(err)
            if sum(self.stats.rejected.values()) <= 10:
                log.warning("state of %s rejected: %s", name, err)
            return
        self.stats.accepted += 1
        if msg.seq == rs.seq:
            return  # a lockstep re-send
        q = msg.measured_position
        if rs.seq < 0 or msg.seq < rs.seq or msg.seq > rs.seq + 1:
            gap = msg.seq - rs.seq - 1
            if rs.seq >= 0 and msg.seq > rs.seq:
                self.skipped += gap
            if rs.seq < 0 or msg.seq < rs.seq or gap * rs.setup.dt > self.cell.timing.stale_timeout:
                rs.velocity.reset(q)
            else:
                rs.velocity.reset(q, rs.velocity.value.copy())
        else:
            rs.velocity.update(q)
        rs.q = q
        rs.seq = msg.seq
        rs.t = msg.time
        rs.arrival = now
        rs.fresh = True

    def _loop(self, stop: StopFlag, presence: Presence, inbox: Inbox) -> None:
        lockstep = self.mode == "lockstep"
        period = 1.0 / self.cfg.rate_hz
        next_cycle = 0.0
        next_house = 0.0
        robots = list(self.robots.values())
        while not stop:
            now = time.perf_counter()
            # realtime: sleep until the next cycle, or (nothing new to compute) until a state arrives
            idle = lockstep or not any(rs.fresh for rs in robots) or any(rs.seq < 0 for rs in robots)
            wait = _HOUSEKEEPING if idle else max(0.0, min(_HOUSEKEEPING, next_cycle - now))
            batch = inbox.recv_batch(now + wait, spin=self.cfg.spin)
            now = time.perf_counter()
            for sample in batch:
                self._receive(sample, now)
            if now >= next_house:
                next_house = now + _HOUSEKEEPING
                presence.tick(now)
            if any(rs.seq < 0 for rs in robots):
                continue
            if lockstep:
                self._lockstep_cycle()
                continue
            else:
                if now < next_cycle or not any(rs.fresh for rs in robots):
                    continue
                next_cycle = max(next_cycle + period, now - period)
            self._cycle(lockstep, robots)

    def _receive(self, sample: Any, now: float) -> None:
        """Take one received state (``now``: its arrival [s, perf_counter])."""
        name = self._by_key.get(str(sample.key_expr))
        if name is None:  # a robot of the cell that is not in the scene
            self.other_states += 1
            if self.other_states == 1:
                log.info("ignoring states of robots outside the scene (first: %s)", sample.key_expr)
            return
        self._take(name, sample.payload.to_bytes(), now)

    def _lockstep_cycle(self) -> None:
        """Lockstep: one cycle once every robot behind has a new state.

        Robots behind: robot time within half a period of the oldest. While any robot is ahead,
        the cycle computes nothing and answers the robots behind with `UNPAIRED` messages.
        """
        robots = self._robot_list
        if any(rs.seq < 0 for rs in robots):
            return
        t_min = min(rs.t for rs in robots)
        behind = [rs for rs in robots if rs.t <= t_min + 0.5 * rs.setup.dt]
        if not all(rs.fresh for rs in behind):
            return
        if len(behind) < len(robots):
            self._unpaired(behind)
        else:
            self._cycle(True, behind)

    def _unpaired(self, answer: list[_RobotState]) -> None:
        """Lockstep, robots out of step: answer the robots behind without critical points."""
        self.unpaired += 1
        rejected = sum(self.stats.rejected.values())
        stamp = time.monotonic_ns()
        for rs in answer:
            rs.fresh = False
            payload = rs.encoder.finish(seq=rs.seq, stamp_ns=stamp, cycle=self.cycles, t_state=rs.t,
                                        time_shift=0.0, compute_us=0.0, near=0, rejected=rejected,
                                        flags=UNPAIRED)
            rs.publisher.put(payload)
            rs.published += 1

    def _cycle(self, lockstep: bool, answer: list[_RobotState]) -> None:
        """One geometry cycle on the newest states; publishes the rows of the robots ``answer``."""
        t0 = time.perf_counter()
        scene = self.scene
        for name, rs in self.robots.items():
            scene.set_joint_state(name, rs.q, rs.velocity.value, rs.t if lockstep else rs.arrival)
        t1 = time.perf_counter()
        scene.compute()
        t2 = time.perf_counter()
        for name, rs in self.robots.items():
            if any(rs is a for a in answer):
                self.scene.write_rows(name, rs.encoder.rows)
        t3 = time.perf_counter()
        compute_us = (t3 - t0) * 1e6
        self.stages["kinematics"].add((t1 - t0) * 1e6)
        self.stages["scene"].add((t2 - t1) * 1e6)
        self.stages["rows"].add((t3 - t2) * 1e6)
        self.compute.add(compute_us)
        self.cycles += 1
        self.last_seq = next(iter(self.robots.values())).seq
        near = self.scene.near_count
        rejected = sum(self.stats.rejected.values())
        stamp = time.monotonic_ns()
        for rs in self.robots.values():
            if not any(rs is a for a in answer):
                continue
            rs.fresh = False
            shift = 0.0 if lockstep else rs.t - rs.arrival
            payload = rs.encoder.finish(seq=rs.seq, stamp_ns=stamp, cycle=self.cycles, t_state=rs.t,
                                        time_shift=shift, compute_us=compute_us, near=near, rejected=rejected)
            rs.publisher.put(payload)
            rs.published += 1
