"""The two-iiwa cell of thesis 4.6.3 in one process (no bus): two emulated robots, two
controllers, and the geometry cycle feeding robot 1's bus-fed obstacle constraint, as the cell's
processes do in lockstep. Critical points can be withheld for a span of cycles (a geometry
process that is down)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from drivers.fri.protocol import SessionState
from drivers.mujoco_fri.robot import MujocoFriRobot
from geometry.distance import SceneConfig
from service.config.base import load_yaml_model
from service.config.scenario import load_scenario
from service.constraints.bus_source import ROW_FIELDS, BusCriticalPointSource
from service.constraints.obstacle import ObstacleConstraint
from service.control.build import build_controller
from service.control.controller import Controller
from service.model.robot_model import RobotModel

ROOT = Path(__file__).resolve().parents[2]
CELL_DIR = ROOT / "configs/cells/two_iiwa"


@dataclass
class InprocessRun:
    """Series of an in-process run (robot 1's controller time).

    Attributes:
        t: Time [s], shape (k,).
        q1, dq1, q2, dq2: True joint positions [rad] and velocities [rad/s], shape (k, 7).
        conservative, stopping: Robot 1's obstacle constraint held / stopped, shape (k,).
        data_age: Age of its data [s], shape (k,).
        failures: Solver failures of robot 1's controller.
        events: Robot 1's controller events.
        closed_form: Robot 1's solver took the augmented solver's closed form, shape (k,).
    """

    t: Any
    q1: Any
    dq1: Any
    q2: Any
    dq2: Any
    conservative: Any
    stopping: Any
    data_age: Any
    failures: int
    events: list[str]
    closed_form: Any


def _robot(name: str, scenario: str) -> tuple[MujocoFriRobot, Controller, Any]:
    cfg, rc = load_scenario(CELL_DIR / scenario)
    robot = MujocoFriRobot(rc, cfg.sim, seed=cfg.seed)
    q0 = np.array(cfg.initial.draw(cfg.seed), dtype=float)
    robot.reset(q0, None)
    ctrl = build_controller(cfg.controller, rc, robot.dt)
    ctrl.velocity.reset(q0, None)
    robot.connect()
    return robot, ctrl, rc


def run_inprocess(steps: int, *, withhold: tuple[int, int] | None = None,
                  r1: str = "r1.yaml", r2: str = "r2.yaml") -> InprocessRun:
    """Run both robots for ``steps`` commanding cycles.

    Args:
        steps: Cycles.
        withhold: ``(first, end)``: no critical points in cycles ``first <= k < end``.
        r1: Robot 1's scenario file in ``configs/cells/two_iiwa``.
        r2: Robot 2's scenario file there.
    """
    scene = load_yaml_model(CELL_DIR / "scene.yaml", SceneConfig).build()
    robots = {"r1": _robot("r1", r1), "r2": _robot("r2", r2)}
    geo = {n: RobotModel(rc, frames=scene.frames(n)) for n, (_, _, rc) in robots.items()}
    con = next(c for c in robots["r1"][1].constraints if isinstance(c, ObstacleConstraint))
    src = con.source
    if not isinstance(src, BusCriticalPointSource):
        raise TypeError("robot 1's obstacle constraint is not bus-fed")
    rows = np.zeros((len(src.pairs), ROW_FIELDS))
    for _ in range(5000):  # handshake, both robots stepping together, until both command
        states = [r.monitoring().session_state for r, _, _ in robots.values()]
        if all(st == SessionState.COMMANDING_ACTIVE for st in states):
            break
        for robot, ctrl, _ in robots.values():
            msg = robot.monitoring()
            if msg.session_state == SessionState.MONITORING_READY:
                robot.request_commanding()
            robot.command(ctrl.step(msg))
            robot.step()
    out = {k: np.zeros((steps, 7)) for k in ("q1", "dq1", "q2", "dq2")}
    t = np.zeros(steps)
    flags = np.zeros((steps, 2), dtype=bool)
    age = np.zeros(steps)
    closed = np.zeros(steps, dtype=bool)
    for k in range(steps):
        msgs = {n: r.monitoring() for n, (r, _, _) in robots.items()}
        off = withhold is not None and withhold[0] <= k < withhold[1]
        if not off:
            snaps = {n: geo[n].update(msgs[n].measured_position, robots[n][1].velocity.value, msgs[n].time)
                     for n in robots}
            scene.update(snaps)
            rows[:] = 0.0
            for i, cp in enumerate(scene.critical_points("r1")):
                if cp is not None:
                    rows[i, 0], rows[i, 1], rows[i, 2] = 1.0, cp.distance, cp.timestamp
                    rows[i, 3:6], rows[i, 6:9] = cp.robot_point, cp.obstacle_point
                    rows[i, 9:12] = cp.obstacle_velocity
        c1 = robots["r1"][1]
        m1 = msgs["r1"]
        src.origin = m1.time - c1.time_of(m1)  # as the controller process (`_feed_geometry`)
        if not off:
            src.feed(rows, seq=m1.seq, t_state=m1.time)
        for n, (robot, ctrl, _) in robots.items():
            robot.command(ctrl.step(msgs[n]))
            robot.step()
        tr1, tr2 = robots["r1"][0].truth(), robots["r2"][0].truth()
        out["q1"][k], out["dq1"][k], out["q2"][k], out["dq2"][k] = tr1.q, tr1.dq, tr2.q, tr2.dq
        t[k] = c1.time_of(m1)
        flags[k] = con.conservative, con.stopping
        age[k] = con.data_age
        closed[k] = bool(getattr(c1.solver, "closed_form_used", False))
    c1 = robots["r1"][1]
    events = [f"{e.t:.3f} {e.kind}: {e.detail}" for e in c1.status.events]
    return InprocessRun(t, out["q1"], out["dq1"], out["q2"], out["dq2"], flags[:, 0], flags[:, 1], age,
                        c1.status.solver_failures, events, closed)


def shortest(run: InprocessRun, *, frozen_r2_at: int | None = None) -> Any:
    """Shortest true distance of robot 1's rows per cycle [m] (robot 2 optionally frozen at a cycle)."""
    cfg = load_yaml_model(CELL_DIR / "scene.yaml", SceneConfig).model_copy(update={"cutoff": math.inf})
    scene = cfg.build()
    _, rc = load_scenario(CELL_DIR / "r1.yaml")
    m1, m2 = RobotModel(rc, frames=scene.frames("r1")), RobotModel(rc, frames=scene.frames("r2"))
    z = np.zeros(7)
    d = np.zeros(len(run.t))
    for k in range(len(run.t)):
        j = k if frozen_r2_at is None else frozen_r2_at
        scene.update({"r1": m1.update(run.q1[k], z), "r2": m2.update(run.q2[j], z)})
        d[k] = min(cp.distance for cp in scene.critical_points("r1") if cp is not None)
    return d
