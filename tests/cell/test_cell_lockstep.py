"""Lockstep across real processes reproduces the in-process run exactly."""

import json
import signal

import numpy as np
from cell_helpers import POSTURE, processes, write_cell

from service.config.scenario import load_scenario
from service.scenario.runner import run_scenario

CHANNELS = ("t", "truth/q", "truth/dq", "truth/ddq", "truth/tau_motor", "measured/q", "estimated/tau_ext",
            "command/tau")


def test_lockstep_processes_reproduce_inprocess_trajectory(tmp_path):
    cfg, robot = load_scenario(POSTURE)
    inproc = run_scenario(cfg, robot, tmp_path / "inprocess", progress=False, figures=False)
    ref = np.load(inproc.series_path)
    steps = inproc.report["steps"]

    cell = write_cell(tmp_path / "bus", mode="lockstep")
    series = tmp_path / "bus" / "series.npz"
    with processes() as start:
        args = ["driver", str(cell), "--cycles", str(steps), "--record", str(series)]
        drv = start("driver", args, tmp_path)
        summary = tmp_path / "controller.json"
        ctl = start("controller", ["controller", str(cell), "--summary", str(summary)], tmp_path)
        assert drv.wait(timeout=120) == 0, drv.log()
        assert ctl.alive(), ctl.log()
        ctl.signal(signal.SIGTERM)
        assert ctl.wait(timeout=30) == 0, ctl.log()
    st = json.loads(summary.read_text())
    assert st["dispatch"] == "callback"  # answered on Zenoh's thread, no hand-off
    assert st["decode"]["rejected"] == {} and st["backlog_skips"] == 0
    assert st["gc"]["frozen"] > 10_000  # the set-up's objects are out of the collector's reach
    got = np.load(series)
    assert got["truth/q"].shape == ref["truth/q"].shape == (steps, 7)
    for ch in CHANNELS:
        np.testing.assert_array_equal(got[ch], ref[ch], err_msg=ch)
    assert np.all(got["replied"] == 1.0)
    assert np.all(got["session_state"] == 4.0)  # COMMANDING_ACTIVE throughout
    # the motion is real: the arm travelled towards the posture target
    assert np.abs(got["truth/q"][-1] - got["truth/q"][0]).max() > 0.05


def test_scenario_run_in_lockstep_mode_reports_like_inprocess(tmp_path):
    from service.nodes.bus_run import run_scenario_on_bus

    cfg, robot = load_scenario(POSTURE)
    ref = run_scenario(cfg, robot, tmp_path / "inprocess", progress=False, figures=False).report
    got = run_scenario_on_bus(POSTURE, "lockstep", tmp_path / "lockstep", figures=False)
    assert got["ok"] and got["mode"] == "lockstep" and got["steps"] == ref["steps"]
    for key in ("limits", "torque", "tracking", "energy"):
        assert got[key] == ref[key], key
    assert got["bus"]["missed"] == 0 and got["bus"]["decode"]["rejected"] == {}
    out = tmp_path / "lockstep"
    assert (out / "report.json").is_file() and (out / "series.npz").is_file()
