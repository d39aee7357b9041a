"""The default demo as a whole cell (``phri demo``): driver, controller and monitor on the bus.

The default cell (``configs/cells/default.yaml``: one LBR iiwa 14, its controller and the Rerun
monitor) runs the demo scenario to its end, headless, and the run's outputs land in one folder:

1. A copy of the default cell is written to ``<out>/cell/cell.yaml`` with fresh loopback ports (a
   cell already running on the default ports is not disturbed), the given timing mode, the run
   length of the scenario, the monitor writing ``<out>/demo.rrd``, and the bus secured as under
   ``phri up`` (credentials created in ``<out>/cell``).
2. The monitor process starts first and listens; the driver and the controller (started by
   `service.launcher.Launcher`) connect to it, so it sees the run from its first cycle.
3. The launcher watches them until the driver has run the scenario's duration, then stops the
   cell in its safe order; the monitor, stopped last, finishes the recording.
4. The driver's recording of the ground truth is evaluated as every scenario run is
   (`TruthEvaluator`, `summarize`) into ``report.json`` and the PNG figures.

Lockstep is the default timing: deterministic (the trajectory equals the in-process run's), as
fast as the machine computes, and independent of the load of a small machine; realtime paces
1 ms cycles against the wall clock like the robot and needs CPUs to spare.
"""

from __future__ import annotations

import json
import logging
import math
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from service.bus.session import close_session, open_session
from service.config.cell import Mode, load_cell, load_robot_setup
from service.errors import PhriError
from service.nodes.process import StopFlag
from service.scenario.report_json import json_default

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CELL = ROOT / "configs" / "cells" / "default.yaml"
"""The cell ``phri demo`` runs."""

_COPY = ("t", "truth/q", "truth/dq", "truth/ddq", "truth/tau_motor", "truth/tau_ext", "measured/q",
         "estimated/tau_ext", "command/tau", "session_state", "quality", "latency_us")
"""Channels of the driver's recording carried into the run's series."""


@dataclass(frozen=True, slots=True)
class DemoResult:
    """Outputs of a demo run.

    Attributes:
        report: The report (also in ``report_path``).
        report_path: ``<out>/report.json``.
        rrd: The monitor's recording.
        figures: PNG figures.
        series_path: The evaluated series (``.npz``).
    """

    report: dict[str, Any]
    report_path: Path
    rrd: Path
    figures: list[Path]
    series_path: Path


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def write_demo_cell(out: Path, *, cell_path: Path = DEFAULT_CELL, scenario: Path | None = None,
                    mode: Mode = "lockstep", duration: float | None = None) -> Path:
    """Write the run's copy of ``cell_path`` into ``out/cell``; returns its path.

    Args:
        out: Output folder of the run.
        cell_path: The cell to copy (one robot).
        scenario: Replace the robot's scenario (None: the cell's).
        mode: Timing mode.
        duration: Run length [s] (None: the scenario's duration).

    Raises:
        ConfigError: The cell or scenario is invalid.
        PhriError: The cell has more than one robot.
    """
    cell = load_cell(cell_path)
    if len(cell.robots) != 1:
        raise PhriError(f"{cell_path}: the demo runs a one-robot cell, this one has {len(cell.robots)}")
    data = yaml.safe_load(cell_path.read_text(encoding="utf-8"))
    work = (out / "cell").resolve()
    work.mkdir(parents=True, exist_ok=True)
    robot = data["robots"][0]
    sc = scenario.resolve() if scenario is not None else cell.robots[0].scenario.resolve()
    robot["scenario"] = str(sc)
    for role in ("driver", "controller"):
        proc = dict(robot.get(role) or {})
        proc["listen"] = [_free_endpoint()]
        proc.pop("connect", None)
        robot[role] = proc
    monitor_ep = _free_endpoint()
    # the robot processes connect to the (already listening) monitor: it sees the first cycle
    robot["driver"]["connect"] = [monitor_ep]
    robot["controller"]["connect"] = [*robot["driver"]["listen"], monitor_ep]
    setup = load_robot_setup(cell.model_copy(update={"robots": [cell.robots[0].model_copy(
        update={"scenario": sc})]}), None)
    data["timing"] = {**(data.get("timing") or {}), "mode": mode}
    data["duration"] = float(duration if duration is not None else setup.scenario.duration)
    data["monitor"] = {**(data.get("monitor") or {}), "enabled": True, "output": "rrd",
                       "rrd": str((out / "demo.rrd").resolve()),
                       "process": {"listen": [monitor_ep], "connect": []}}
    data["log_dir"] = str(work / "logs")
    data["security"] = {"mode": "on", "credentials": str(work / "credentials")}
    path = work / "cell.yaml"
    path.write_text("# written by phri demo from " + str(cell_path) + "\n"
                    + yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def run_demo(out: Path, *, cell_path: Path = DEFAULT_CELL, scenario: Path | None = None,
             mode: Mode = "lockstep", duration: float | None = None, figures: bool = True,
             timeout: float | None = None) -> DemoResult:
    """Run the demo cell to its end and write report, series, figures and the monitor's ``.rrd``.

    Args:
        out: Output folder.
        cell_path: The cell (default: ``configs/cells/default.yaml``).
        scenario: Replace the robot's scenario (None: the cell's).
        mode: ``lockstep`` (default) or ``realtime``.
        duration: Run length [s] (None: the scenario's).
        figures: Write the PNG figures.
        timeout: Give up after this long [s] (None: from the run length).

    Returns:
        The outputs; ``report["ok"]`` says whether the run, the processes and the recording
        are complete.

    Raises:
        ConfigError: An invalid cell or scenario (before anything starts).
        PhriError: A process failed or the run did not end in time.
    """
    from service.bus.security import write_credentials
    from service.launcher import Launcher

    out = out.resolve()
    path = write_demo_cell(out, cell_path=cell_path, scenario=scenario, mode=mode, duration=duration)
    cell = load_cell(path)
    setup = load_robot_setup(cell, None)
    if cell.duration is None:
        raise PhriError("demo cell without a duration")
    work = path.parent
    write_credentials(cell.security.credentials, cell.identities())
    rrd = cell.monitor.rrd
    rrd.unlink(missing_ok=True)
    steps = math.ceil(cell.duration / setup.dt - 1e-9)
    if timeout is None:
        timeout = 120.0 + (steps * 0.01 if mode == "lockstep" else 3.0 * cell.duration)
    logs = work / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    phri = [sys.executable, "-m", "service.cli"]
    wall = time.perf_counter()
    with (logs / "monitor.log").open("ab") as mon_log:
        monitor = subprocess.Popen([*phri, "monitor", str(path), "--rrd", str(rrd), "--secure"],
                                   stdout=mon_log, stderr=mon_log, start_new_session=True)
    # a client of the monitor only (the robot processes are not up yet, or gone at the end)
    client = open_session(cell.secure_bus(cell.bus.model_copy(
        update={"listen": [], "connect": list(cell.monitor.process.listen)}), "status"))
    try:
        if not _wait_status(client, cell, monitor, timeout=60.0):
            raise PhriError(f"the monitor did not come up; see {logs / 'monitor.log'}")
        launcher = Launcher(path, cell, mode=mode, monitor=False, security="on", max_restarts=0)
        for child in launcher.children:
            if child.role == "driver":
                child.argv += ["--record", str(work / "driver_series.npz"), "--summary",
                               str(work / "driver.json")]
            elif child.role == "controller":
                child.argv += ["--summary", str(work / "controller.json"), "--compute-log",
                               str(work / "compute_us.npy")]
        handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
        stop = StopFlag()
        timer = threading.Timer(timeout, _expire, args=(stop,))
        timer.daemon = True
        launcher.start()
        timer.start()
        try:
            code = launcher.watch(stop)
        finally:
            timer.cancel()
            codes = launcher.stop()
            for sig, handler in handlers.items():
                signal.signal(sig, handler)
        expired = stop.signum == signal.SIGALRM
        monitor_status = _monitor_status(client, cell)
    finally:
        close_session(client)
        if monitor.poll() is None:
            monitor.send_signal(signal.SIGTERM)
        try:
            monitor_code: int | None = monitor.wait(timeout=30.0)
        except subprocess.TimeoutExpired:
            monitor.kill()
            monitor_code = monitor.wait()
    wall = time.perf_counter() - wall
    if expired:
        raise PhriError(f"the demo did not finish within {timeout:.0f} s; logs in {logs}")
    if stop and not expired:
        raise PhriError(f"the demo was interrupted ({stop.name}); logs in {logs}")
    raw = work / "driver_series.npz"
    if code != 0 or not raw.is_file():
        raise PhriError(f"the demo cell failed (launcher exit {code}, children {codes}); logs in {logs}")
    return _evaluate(out, work, setup, mode, rrd, wall=wall, figures=figures,
                     processes={**codes, "monitor": monitor_code}, monitor_status=monitor_status)


def _expire(stop: StopFlag) -> None:
    if stop.signum is None:
        stop.signum = signal.SIGALRM


def _monitor_status(session: Any, cell: Any) -> dict[str, Any] | None:
    from service.bus.keys import cell_process
    from service.bus.presence import query_status

    key = cell_process(cell.name, "monitor").status
    value = query_status(session, key, timeout=0.5).get(key)
    return value if isinstance(value, dict) else None


def _wait_status(session: Any, cell: Any, proc: subprocess.Popen[bytes], *, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            return False
        if _monitor_status(session, cell) is not None:
            return True
        time.sleep(0.1)
    return False


def _evaluate(out: Path, work: Path, setup: Any, mode: Mode, rrd: Path, *, wall: float, figures: bool,
              processes: dict[str, int | None], monitor_status: dict[str, Any] | None) -> DemoResult:
    from service.scenario.evaluation import TruthEvaluator, summarize
    from service.scenario.recording import Recording

    cfg, robot, dt = setup.scenario, setup.robot, setup.dt
    drv = json.loads((work / "driver.json").read_text())
    ctl = json.loads((work / "controller.json").read_text())
    src = Recording.load(work / "driver_series.npz")
    rec = Recording(src.rows)
    evaluator = TruthEvaluator(cfg.controller, robot, dt)
    compute = np.load(work / "compute_us.npy")
    dq_est = _diag_velocity(rrd, setup.entry.name, src["robot_time"], src["truth/dq"].shape[1])
    for k in range(src.rows):
        row = rec.begin_row()
        for ch in _COPY:
            if ch in src:
                rec.put(row, ch, src[ch][k])
        rec.put(row, "compute_us", float(compute[min(k, compute.size - 1)]) if compute.size else 0.0)
        rec.put(row, "estimated/dq", dq_est[k])
        evaluator.record(rec, row, float(src["t"][k]), src["truth/q"][k], src["truth/dq"][k],
                         src["command/tau"][k])
    metrics = summarize(rec, robot, evaluator, dt)
    active = bool(np.all(src["session_state"] == 4.0))
    mon = monitor_status or {}
    mon_robot: dict[str, Any] = next(iter((mon.get("robots") or {}).values()), {})
    recorded = rrd.is_file() and rrd.stat().st_size > 0 and int(mon_robot.get("states", 0)) > 0
    clean = all(c == 0 for c in processes.values())
    problems = [msg for bad, msg in (
        (not active, "the session left COMMANDING_ACTIVE during the run"),
        (ctl["solver_failures"] != 0, f"{ctl['solver_failures']} solver failures"),
        (not recorded, "the monitor recorded nothing"),
        (not clean, f"processes exited with {processes}"),
    ) if bad]
    sim_s = rec.rows * dt
    active_s = (drv["wall_end"] - drv["wall_first_active"]) if drv.get("wall_first_active") else wall
    report: dict[str, Any] = {
        "scenario": cfg.name,
        "cell": str(work / "cell.yaml"),
        "solver": cfg.controller.solver.kind,
        "mode": mode,
        "dt": dt,
        "steps": rec.rows,
        "duration_s": sim_s,
        "ok": not problems,
        "error": "; ".join(problems),
        "final_session_state": drv["session_state"],
        **metrics,
        "controller": {"solver_failures": ctl["solver_failures"], "clamped_cycles": ctl["clamped"],
                       "late": ctl["late"], "reply_us": ctl["reply_us"]},
        "bus": {"latency_us": drv["latency_us"], "missed": drv["missed"], "decode": drv["decode"]},
        "monitor": {"rrd": str(rrd), "rrd_bytes": rrd.stat().st_size if rrd.is_file() else 0,
                    "robots": mon.get("robots"), "batches": mon.get("batches"),
                    "decode": mon.get("decode")},
        "processes": processes,
        "wall_time_s": wall,
        "real_time_factor": sim_s / active_s if active_s > 0 else 0.0,
        "events": drv["events"] + ctl["events"],
    }
    out.mkdir(parents=True, exist_ok=True)
    report_path = out / "report.json"
    report_path.write_text(json.dumps(report, indent=2, default=json_default))
    series_path = out / "series.npz"
    rec.save(series_path)
    pngs: list[Path] = []
    if figures:
        from service.scenario.figures import write_figures

        pngs = write_figures(rec, robot, evaluator, out, title=f"{cfg.name} (cell, {mode})")
    return DemoResult(report, report_path, rrd, pngs, series_path)


def _diag_velocity(rrd: Path, robot: str, robot_time: np.ndarray, n: int) -> np.ndarray:
    """The controller's velocity estimate [rad/s] from the diagnostics the monitor recorded.

    Read back from the ``.rrd`` (``<robot>/joints/dq`` at the diagnostics rate) and interpolated
    linearly onto ``robot_time`` [s]; zeros where the recording has none.

    Returns:
        Shape ``(len(robot_time), n)``.
    """
    import pyarrow as pa
    import rerun.chunk as rc

    out = np.zeros((robot_time.size, n))
    if not rrd.is_file():
        return out
    ts: list[float] = []
    rows: list[list[float]] = []
    for chunk in rc.RrdReader(rrd).stream():
        if chunk.entity_path != f"/{robot}/joints/dq":
            continue
        rb = chunk.to_record_batch()
        if "robot_time" not in rb.schema.names or "Scalars:scalars" not in rb.schema.names:
            continue
        ts.extend((rb.column("robot_time").cast(pa.int64()).to_numpy() * 1e-9).tolist())
        rows.extend(rb.column("Scalars:scalars").to_pylist())
    if not ts:
        return out
    t = np.asarray(ts)
    v = np.asarray(rows, dtype=float)
    order = np.argsort(t, kind="stable")
    t, v = t[order], v[order]
    for j in range(min(n, v.shape[1])):
        out[:, j] = np.interp(robot_time, t, v[:, j])
    return out

