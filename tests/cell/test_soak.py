"""Soak of a realtime cell (tools/soak.py): the repeated push schedule, and a 60 s run (long)."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]


def _soak() -> ModuleType:
    spec = importlib.util.spec_from_file_location("soak", ROOT / "tools" / "soak.py")
    if spec is None or spec.loader is None:
        raise ImportError("tools/soak.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["soak"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_pushes_repeat_every_period() -> None:
    soak = _soak()
    w = [{"name": "push", "body": "flange", "force": [0, 0, -20], "t0": 2.5, "t1": 3.5, "ramp": 0.1}]
    out = soak.repeat_wrenches(w, 6.0, 20.0)
    assert [(x["t0"], x["t1"]) for x in out] == [(2.5 + 6 * k, 3.5 + 6 * k) for k in range(4)]
    assert [x["name"] for x in out] == ["push_0", "push_1", "push_2", "push_3"]
    assert all(x["force"] == [0, 0, -20] and x["ramp"] == 0.1 for x in out)
    with pytest.raises(ValueError, match="after the period"):
        soak.repeat_wrenches(w, 3.0, 20.0)
    with pytest.raises(ValueError, match="never ends"):
        soak.repeat_wrenches([{"name": "hold", "body": "flange", "t0": 1.0, "t1": None}], 6.0, 20.0)


def test_prepared_cell_is_valid_and_on_fresh_loopback_ports(tmp_path: Path) -> None:
    """The copied cell loads, every endpoint is a loopback port, pushes cover the run."""
    from service.config.cell import load_cell, load_robot_setup

    soak = _soak()
    cell_path, info = soak.prepare(ROOT / "configs" / "cells" / "default.yaml", tmp_path, 60.0, None)
    cell = load_cell(cell_path)
    assert all(ep.startswith("tcp/127.0.0.1:") for ep in cell.every_listen())
    assert "tcp/127.0.0.1:7447" not in cell.every_listen()
    setup = load_robot_setup(cell, "iiwa")
    t1 = [w.t1 for w in setup.scenario.sim.wrenches]
    assert len(t1) == info["robots"]["iiwa"]["pushes"] >= 10 and max(t for t in t1 if t is not None) > 60.0
    assert cell.security.mode == "on" and cell.monitor.output == "rrd"
    data = yaml.safe_load(cell_path.read_text(encoding="utf-8"))
    assert data["timing"]["mode"] == "realtime"


def test_rss_growth_ends_with_commanding_not_with_the_wind_down() -> None:
    """A process that copies its cycle log on exit grows after commanding ended: not counted."""
    soak = _soak()
    samples = [(0.0, 1000), (30.0, 1100), (60.0, 1200), (300.0, 1210), (600.0, 1212), (601.0, 1800)]
    g = soak.rss_growth(samples, 60.0, 600.0)
    assert g == {"warm_kb": 1200, "end_kb": 1212, "growth_pct": pytest.approx(1.0), "peak_kb": 1212}
    everything = soak.rss_growth(samples, 60.0)
    assert everything["end_kb"] == 1800 and everything["peak_kb"] == 1800
    assert soak.rss_growth([], 60.0, 600.0)["growth_pct"] is None


def test_driver_entry_counts_the_time_in_a_session_not_the_cycles_since_the_first() -> None:
    """A driver that dropped its sessions: every cycle came after the first commanding one, a
    quarter of them were COMMANDING_ACTIVE."""
    soak = _soak()
    d = {"cycles": 1000, "commanding_cycles": 1000,
         "session_cycles": {"IDLE": 0, "MONITORING_WAIT": 600, "MONITORING_READY": 150,
                            "COMMANDING_WAIT": 0, "COMMANDING_ACTIVE": 250},
         "robot_counters": {"late": 30, "missed": 10, "session_ended": 12}}
    e = soak.driver_entry(d)
    assert e["commanding_cycles"] == 1000
    assert e["commanding_active_fraction"] == pytest.approx(0.25)
    assert e["late_or_missed_fraction"] == pytest.approx(0.04) and e["session_drops"] == 12
    assert soak.driver_entry({})["commanding_active_fraction"] is None  # a driver that wrote nothing


@pytest.mark.long
def test_soak_60s(tmp_path: Path) -> None:
    """60 s of the default cell under repeated pushes: issue 8's soak bounds."""
    soak = _soak()
    rt = 50 if os.geteuid() == 0 else None
    report = soak.run(ROOT / "configs" / "cells" / "default.yaml", tmp_path, 60.0, None, rt_priority=rt,
                      cycle_logs=True)
    print("\n" + soak.format_report(report))
    s = report["summary"]
    d = report["drivers"]["iiwa"]
    assert d["commanding_cycles"] >= 60000, d
    assert d["commanding_active_fraction"] >= 0.999, d  # cycles since the first active one are not all active
    assert report["recording_bytes"] > 0
    a = d["attribution"]  # every bad cycle has a cause
    assert a["cycles"] == d["cycles"] and sum(a["by_cause"].values()) == a["bad"]
    for name in ("iiwa.driver", "iiwa.controller"):
        assert report["rss"][name]["growth_pct"] is not None
    assert s["session_drops"] == 0, s
    assert s["late_fraction"] <= 1e-3, s
    assert s["rss_growth_pct_max"] <= 5.0, report["rss"]


def test_host_floor_grades_a_raw_udp_link_as_the_robot(tmp_path: Path) -> None:
    """The floor after the cell: 2 s of the driver's loop over UDP, each cycle graded."""
    soak = _soak()
    cell = {"robots": [{"driver": {}, "controller": {}}]}
    fl = soak._floor(cell, 2.0, 150.0, tmp_path)
    g = fl["fri"]
    assert g["cycles"] == 2000
    assert 0 < fl["n"] <= g["cycles"] - g["missed_fraction"] * g["cycles"]
    assert fl["p50"] >= 100.0  # the pong's 150 µs of work is in every round trip
    assert g["commanding_fraction"] > 0.0 and fl["work_us"] == 150.0


def test_host_floor_with_a_pong_slower_than_the_reply_window_never_commands(tmp_path: Path) -> None:
    soak = _soak()
    cell = {"robots": [{"driver": {}, "controller": {}}]}
    g = soak._floor(cell, 1.0, 1200.0, tmp_path)["fri"]
    assert g["commanding_fraction"] == 0.0 and g["session_drops"] == 0
    assert g["late_fraction"] + g["missed_fraction"] > 0.9
