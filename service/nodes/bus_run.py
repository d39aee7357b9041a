"""Run a scenario across real processes (``phri scenario run --mode lockstep|realtime``).

The scenario becomes a one-robot cell on fresh loopback ports; a driver and a controller
process run it for the scenario's duration; the driver's recording of the ground truth is then
evaluated exactly as the in-process runner does (same `TruthEvaluator`, `summarize` and
figures), so the reports of the three modes compare key for key. In lockstep mode the series
equals the in-process one.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from service.config.cell import Mode
from service.config.scenario import load_scenario
from service.errors import PhriError
from service.scenario.evaluation import TruthEvaluator, summarize
from service.scenario.recording import Recording
from service.scenario.report_json import json_default

_COPY = ("t", "truth/q", "truth/dq", "truth/ddq", "truth/tau_motor", "truth/tau_ext", "measured/q",
         "estimated/tau_ext", "command/tau", "session_state", "quality", "latency_us")


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def placement(mode: Mode) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """The measured best CPU placement for ``mode``: (driver, controller, timing) settings.

    Realtime: both processes on the first CPU under SCHED_FIFO (they take turns within a cycle;
    each hand-off is a switch on that CPU, not the wake-up of an idle one). Lockstep: one CPU
    each and both poll (``timing.spin``), so neither CPU ever sleeps between the hand-offs
    (tools/bench_cell.py: 1.6x real time against 1.35x without polling, on a loaded 2-vCPU VM).
    With a single CPU: nothing pinned.
    """
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return {}, {}, {}
    if mode == "realtime":
        rt = {"cpu": [cpus[0]], "rt_priority": 10}
        return rt, dict(rt), {}
    return {"cpu": [cpus[0]]}, {"cpu": [cpus[1]]}, {"spin": 0.001}


def write_scenario_cell(scenario: Path, mode: Mode, folder: Path) -> Path:
    """A one-robot cell file for ``scenario`` on fresh loopback endpoints; returns its path."""
    drv, ctl, timing = placement(mode)
    cell = {
        "name": "run",
        "timing": {"mode": mode, **timing},
        "robots": [{"name": "robot", "scenario": str(scenario.resolve()),
                    "driver": {"listen": [_free_endpoint()], **drv},
                    "controller": {"listen": [_free_endpoint()], **ctl}}],
        "monitor": {"enabled": False},
    }
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")
    return path


def run_scenario_on_bus(scenario: Path, mode: Mode, out_dir: Path, *, figures: bool = True,
                        timeout: float | None = None) -> dict[str, Any]:
    """Run ``scenario`` with a driver and a controller process and write the run's outputs.

    Writes ``report.json``, ``series.npz`` and (optionally) PNG figures into ``out_dir`` (the
    cell file, logs and the processes' summaries go to ``out_dir/cell``).

    Returns:
        The report.

    Raises:
        PhriError: A process failed or the run did not finish in time.
    """
    cfg, robot = load_scenario(scenario)
    dt = float(cfg.sim.control_period)
    steps = math.ceil(cfg.duration / dt - 1e-9)
    work = out_dir / "cell"
    cell = write_scenario_cell(scenario, mode, work)
    raw = work / "driver_series.npz"
    phri = [sys.executable, "-m", "service.cli"]
    if timeout is None:
        timeout = 120.0 + (steps * 0.01 if mode == "lockstep" else 3.0 * cfg.duration)
    log = (work / "processes.log").open("ab")
    wall = time.perf_counter()
    ctl = subprocess.Popen([*phri, "controller", str(cell), "--summary", str(work / "controller.json"),
                            "--compute-log", str(work / "compute_us.npy")], stdout=log, stderr=log)
    drv = subprocess.Popen([*phri, "driver", str(cell), "--cycles", str(steps), "--record", str(raw),
                            "--summary", str(work / "driver.json")], stdout=log, stderr=log)
    try:
        code = drv.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        code = None
    finally:
        for p in (drv, ctl):
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        log.close()
    wall = time.perf_counter() - wall
    if code != 0 or not raw.is_file():
        raise PhriError(f"{mode} run of {scenario} failed (driver exit {code}); see {work / 'processes.log'}")
    drv_st = json.loads((work / "driver.json").read_text())
    ctl_st = json.loads((work / "controller.json").read_text())
    src = Recording.load(raw)
    rec = Recording(src.rows)
    evaluator = TruthEvaluator(cfg.controller, robot, dt)
    compute = np.load(work / "compute_us.npy")
    for k in range(src.rows):
        row = rec.begin_row()
        for ch in _COPY:
            if ch in src:
                rec.put(row, ch, src[ch][k])
        rec.put(row, "compute_us", float(compute[min(k, compute.size - 1)]) if compute.size else 0.0)
        evaluator.record(rec, row, float(src["t"][k]), src["truth/q"][k], src["truth/dq"][k],
                         src["command/tau"][k])
    metrics = summarize(rec, robot, evaluator, dt)
    active = bool(np.all(src["session_state"] == 4.0))
    ok = active and ctl_st["solver_failures"] == 0
    sim_s = rec.rows * dt
    active_s = (drv_st["wall_end"] - drv_st["wall_first_active"]) if drv_st["wall_first_active"] else wall
    report: dict[str, Any] = {
        "scenario": cfg.name,
        "solver": cfg.controller.solver.kind,
        "mode": mode,
        "dt": dt,
        "steps": rec.rows,
        "duration_s": sim_s,
        "ok": ok,
        "error": "" if active else "the session left COMMANDING_ACTIVE during the run",
        "final_session_state": drv_st["session_state"],
        **metrics,
        "controller": {"solver_failures": ctl_st["solver_failures"], "clamped_cycles": ctl_st["clamped"],
                       "late": ctl_st["late"], "reply_us": ctl_st["reply_us"]},
        "robot_counters": drv_st["robot_counters"],
        "bus": {"latency_us": drv_st["latency_us"], "missed": drv_st["missed"], "resent": drv_st["resent"],
                "overruns": drv_st["overruns"], "decode": drv_st["decode"]},
        "wall_time_s": wall,
        "real_time_factor": sim_s / active_s if active_s > 0 else 0.0,
        "events": drv_st["events"] + ctl_st["events"],
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "report.json").write_text(json.dumps(report, indent=2, default=json_default))
    rec.save(out_dir / "series.npz")
    if figures:
        from service.scenario.figures import write_figures

        write_figures(rec, robot, evaluator, out_dir, title=f"{cfg.name} ({mode})")
    return report

