"""In-process scenario runner: the MuJoCo FRI robot and the controller core in one loop."""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from drivers.fri.protocol import SessionState
from drivers.mujoco_fri import MujocoFriRobot
from service.config.robot import RobotConfig
from service.config.scenario import ScenarioConfig, load_scenario
from service.control.build import build_controller
from service.errors import PhriError
from service.scenario.evaluation import TruthEvaluator, summarize
from service.scenario.recording import Recording
from service.scenario.report_json import json_default

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class RunResult:
    """Where a run wrote its outputs, and its report."""

    report: dict[str, Any]
    report_path: Path
    series_path: Path
    figures: list[Path]


def run_scenario_file(path: Path | str, out_dir: Path | str, *, progress: bool = True,
                      figures: bool = True) -> RunResult:
    """Load a scenario YAML and run it (see `run_scenario`)."""
    cfg, robot = load_scenario(path)
    return run_scenario(cfg, robot, Path(out_dir), progress=progress, figures=figures)


def run_scenario(cfg: ScenarioConfig, robot_cfg: RobotConfig, out_dir: Path, *,
                 progress: bool = True, figures: bool = True) -> RunResult:
    """Run a scenario in-process and write ``report.json``, ``series.npz`` and PNG figures.

    Args:
        cfg: The scenario.
        robot_cfg: Its robot.
        out_dir: Output folder (created).
        progress: Show a progress bar.
        figures: Write PNG figures.

    Returns:
        The report and the paths written.
    """
    if cfg.mode != "inprocess":
        raise PhriError(f"mode {cfg.mode!r} needs the cell runtime; this runner runs 'inprocess'")
    out_dir.mkdir(parents=True, exist_ok=True)
    robot = MujocoFriRobot(robot_cfg, cfg.sim, seed=cfg.seed)
    dt = robot.dt
    q0 = np.array(cfg.initial.draw(cfg.seed), dtype=float)
    dq0 = None if cfg.initial.dq is None else np.array(cfg.initial.dq, dtype=float)
    robot.reset(q0, dq0)
    ctrl = build_controller(cfg.controller, robot_cfg, dt)
    ctrl.velocity.reset(q0, dq0)
    evaluator = TruthEvaluator(cfg.controller, robot_cfg, dt)

    robot.connect()
    handshake = 0
    while robot.monitoring().session_state != SessionState.COMMANDING_ACTIVE:
        msg = robot.monitoring()
        if msg.session_state == SessionState.MONITORING_READY:
            robot.request_commanding()
        robot.command(ctrl.step(msg))
        robot.step()
        handshake += 1
        if handshake > 5000:
            raise PhriError("session did not reach COMMANDING_ACTIVE within 5000 cycles")

    steps = math.ceil(cfg.duration / dt - 1e-9)
    rec = Recording(steps // cfg.record_every + 1)
    use_ext = cfg.controller.use_external_torque
    zero_ext = np.zeros(robot.n)
    wall = time.perf_counter()
    bar = tqdm(total=steps, desc=cfg.name, unit="cyc", disable=not progress, mininterval=0.5)
    ok = True
    error = ""
    for k in range(steps):
        msg = robot.monitoring()
        if not use_ext:
            msg.external_torque = zero_ext
        cmd = ctrl.step(msg)
        robot.command(cmd)
        try:
            robot.step()
        except PhriError as exc:
            ok, error = False, f"{type(exc).__name__}: {exc}"
            log.error("run stopped: %s", error)
            break
        if k % cfg.record_every == 0:
            _record(rec, robot, ctrl, evaluator, msg, cmd.torque)
        if k % 200 == 0:
            bar.update(min(200, steps - k))
    bar.close()
    wall = time.perf_counter() - wall

    metrics = summarize(rec, robot_cfg, evaluator, dt * cfg.record_every)
    events: list[dict[str, Any]] = [
        {"t": e.t, "kind": e.kind, "detail": e.detail} for e in ctrl.status.events
    ]
    events += [{"t": float(t), "kind": str(kind), "detail": str(detail)} for t, kind, detail in robot.events]
    events.sort(key=lambda e: float(e["t"]))
    final_state = robot.monitoring().session_state
    ok = ok and final_state == SessionState.COMMANDING_ACTIVE and ctrl.status.solver_failures == 0
    report: dict[str, Any] = {
        "scenario": cfg.name,
        "solver": cfg.controller.solver.kind,
        "mode": cfg.mode,
        "dt": dt,
        "steps": rec.rows * cfg.record_every,
        "duration_s": rec.rows * cfg.record_every * dt,
        "ok": bool(ok),
        "error": error,
        "final_session_state": final_state.name,
        **metrics,
        "controller": {
            "solver_failures": ctrl.status.solver_failures,
            "clamped_cycles": ctrl.status.clamped,
        },
        "robot_counters": dict(robot.counters),
        "wall_time_s": wall,
        "real_time_factor": rec.rows * cfg.record_every * dt / wall if wall > 0 else 0.0,
        "events": events,
    }
    report_path = out_dir / "report.json"
    report_path.write_text(json.dumps(report, indent=2, allow_nan=False, default=json_default))
    series_path = out_dir / "series.npz"
    rec.save(series_path)
    figs: list[Path] = []
    if figures:
        from service.scenario.figures import write_figures

        figs = write_figures(rec, robot_cfg, evaluator, out_dir, title=cfg.name)
    return RunResult(report, report_path, series_path, figs)



def _record(rec: Recording, robot: MujocoFriRobot, ctrl: Any, evaluator: TruthEvaluator,
            msg: Any, tau_overlay: np.ndarray) -> None:
    truth = robot.truth()
    row = rec.begin_row()
    t = ctrl.time_of(msg)
    rec.put(row, "t", t)
    rec.put(row, "truth/q", truth.q)
    rec.put(row, "truth/dq", truth.dq)
    rec.put(row, "truth/ddq", truth.ddq)
    rec.put(row, "truth/tau_motor", truth.tau_motor)
    rec.put(row, "truth/tau_ext", truth.tau_ext_true)
    rec.put(row, "measured/q", msg.measured_position)
    rec.put(row, "estimated/dq", ctrl.velocity.value)
    rec.put(row, "estimated/tau_ext", msg.external_torque)
    rec.put(row, "command/tau", tau_overlay)
    rec.put(row, "compute_us", ctrl.status.compute_us)
    rec.put(row, "session_state", float(msg.session_state))
    rec.put(row, "quality", float(msg.quality))
    if ctrl.result is not None:
        rec.put(row, "solver/scaling", ctrl.result.diag.scaling)
        rec.put(row, "solver/active_rows", float(np.count_nonzero(ctrl.result.diag.active)))
    evaluator.record(rec, row, t, truth.q, truth.dq, tau_overlay)
