"""The driver's and the controller's cycle logs across real processes, checked against each other
and against the processes' own latency and compute logs; steal totals in their status."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cell_helpers import processes, write_cell

from service.nodes.cycle_log import CONTROLLER_FIELDS, DRIVER_FIELDS, load
from service.nodes.cycle_report import attribute

CYCLES = 400
ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("timing", [{}, {"spin": 0.0002}], ids=["callback", "loop"])
def test_cycle_logs_of_a_lockstep_cell_agree_with_each_other_and_the_processes_logs(tmp_path, timing):
    cell = write_cell(tmp_path, mode="lockstep", timing=timing)
    d_log, c_log = tmp_path / "driver_cycles.npy", tmp_path / "controller_cycles.npy"
    lat, comp = tmp_path / "latency.npy", tmp_path / "compute.npy"
    d_sum, c_sum = tmp_path / "driver.json", tmp_path / "controller.json"
    with processes() as start:
        ctl = start("controller", ["controller", str(cell), "--cycle-log", str(c_log),
                                   "--compute-log", str(comp), "--summary", str(c_sum)], tmp_path)
        drv = start("driver", ["driver", str(cell), "--cycles", str(CYCLES), "--cycle-log", str(d_log),
                               "--latency-log", str(lat), "--summary", str(d_sum)], tmp_path)
        assert drv.wait(timeout=120) == 0, drv.log()
        ctl.stop()
    drv_t = load(d_log, DRIVER_FIELDS)
    ctl_t = load(c_log, CONTROLLER_FIELDS)
    d_status = json.loads(d_sum.read_text())
    assert drv_t.size == d_status["cycles"]  # one row per cycle
    assert np.all(np.isnan(drv_t["t_due"]))  # lockstep: no clock tick
    assert np.all(np.diff(drv_t["seq"]) == 1) and np.all(np.diff(drv_t["t_pub"]) > 0)
    replied = np.isfinite(drv_t["t_reply"])
    assert replied.sum() >= CYCLES
    # the driver's own latency log holds the same replies
    np.testing.assert_allclose((drv_t["t_reply"] - drv_t["t_pub"])[replied] * 1e6, np.load(lat), atol=1e-3)
    # one clock across the processes: publish <= take <= send <= arrival for every answered state
    answered = ctl_t[np.isfinite(ctl_t["seq"])]
    by_seq = {int(s): i for i, s in enumerate(answered["seq"])}
    rows = [(k, by_seq[int(s)]) for k, s in enumerate(drv_t["seq"]) if replied[k] and int(s) in by_seq]
    assert len(rows) >= CYCLES
    k, i = (np.array(x) for x in zip(*rows, strict=True))
    # and the command's stamp (taken when encoding it) lies between the take and the end of its
    # sending in the controller's log, and before its arrival in the driver's
    stamp = drv_t["t_sent"][k]
    assert np.all(drv_t["t_pub"][k] <= answered["t_take"][i])
    assert np.all(answered["t_take"][i] <= stamp) and np.all(stamp <= answered["t_sent"][i])
    assert np.all(stamp <= drv_t["t_reply"][k])
    # the answering thread's CPU time is positive and at most the answer's wall time (plus the few
    # µs of logging after the send); on a thread that moves between CPUs (Zenoh's, in callback
    # dispatch) the kernel's per-CPU clocks put single answers up to ~0.1 ms over
    cpu = answered["cpu_answer"]
    wall = answered["t_sent"] - answered["t_take"]
    assert np.all(cpu > 0.0) and np.all(cpu <= wall + 0.25e-3)
    assert np.mean(cpu <= wall + 20e-6) >= 0.99
    # its compute column is its compute log (the commanding cycles, in order)
    c = answered["compute_us"]
    np.testing.assert_allclose(c[np.isfinite(c)], np.load(comp))
    c_status = json.loads(c_sum.read_text())
    assert c_status["dispatch"] == ("loop" if timing else "callback")
    if c_status["dispatch"] == "callback":  # answered on Zenoh's thread: no wait of the main loop
        assert np.all(np.isnan(ctl_t["t_wait"])) and np.all(np.isnan(ctl_t["cpu_wait"]))
    else:
        assert np.all(ctl_t["cpu_wait"] >= 0.0) and np.all(ctl_t["t_take"] >= ctl_t["t_wait"])
    report = attribute(drv_t, ctl_t)
    assert report["cycles"] == drv_t.size and sum(report["by_cause"].values()) == report["bad"]
    # both report the steal on their CPUs
    for st in (d_status, c_status):
        assert st["steal"]["total_ms"] >= 0.0 and st["steal"]["cpus"]


def test_cycle_report_tool_reads_the_logs_and_names_bad_input(tmp_path):
    from service.nodes.cycle_log import CycleLog

    d = CycleLog(DRIVER_FIELDS, 10)
    c = CycleLog(CONTROLLER_FIELDS, 10)
    for k in range(10):
        t = 5.0 + k * 1e-3
        late = 0.7e-3 if k == 4 else 0.0
        d.add(k, t, t, t + 0.2e-3 + late, t + 0.15e-3 + late, 4, 3)
        c.add(t, t + 0.05e-3, 1, 0.0, k, t + 0.16e-3 + late, 100.0, 0.11e-3)
    d.save(tmp_path / "d.npy")
    c.save(tmp_path / "c.npy")
    tool = [sys.executable, str(ROOT / "tools" / "cycle_report.py")]
    out = subprocess.run([*tool, str(tmp_path / "d.npy"), str(tmp_path / "c.npy")], capture_output=True,
                         text=True, cwd=ROOT, check=False)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["bad"] == 1 and report["by_cause"]["compute_late"] == 1
    bad = subprocess.run([*tool, str(tmp_path / "c.npy"), str(tmp_path / "d.npy")], capture_output=True,
                         text=True, cwd=ROOT, check=False)
    assert bad.returncode == 2 and "columns" in bad.stderr
