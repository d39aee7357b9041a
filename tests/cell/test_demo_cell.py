"""``phri demo`` runs the default cell (driver, controller, monitor processes) and writes its outputs."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from test_monitor_scene import read_components

ROOT = Path(__file__).resolve().parents[2]
PNGS = ("joint_positions.png", "joint_velocities.png", "joint_torques.png", "external_torques.png",
        "summary.png")


def _demo(out, *args, timeout=600):
    p = subprocess.run([sys.executable, "-m", "service.cli", "demo", "--out", str(out), *args],
                       capture_output=True, text=True, timeout=timeout, check=False)
    assert p.returncode == 0, p.stdout + p.stderr
    return p.stdout


def _check(out, stdout, duration):
    rrd = out / "demo.rrd"
    assert f"recording (open with `rerun {rrd}`): {rrd}" in stdout
    for png in PNGS:
        assert (out / png).is_file() and (out / png).stat().st_size > 10_000, png
        assert f"figure:  {out / png}" in stdout
    report = json.loads((out / "report.json").read_text())
    assert report["ok"] and report["error"] == "", report["error"]
    assert report["mode"] == "lockstep" and report["steps"] == round(duration * 1000)
    assert report["final_session_state"] in ("COMMANDING_ACTIVE", 4)
    assert report["processes"] == {"iiwa.controller": 0, "iiwa.driver": 0, "monitor": 0}
    print(f"demo {duration} s: wall {report['wall_time_s']:.1f} s, rrd {rrd.stat().st_size} bytes")

    # the monitor's recording holds the whole run, as the driver measured it
    comp = read_components(rrd)
    q = comp["/iiwa/joints/q"]["Scalars:scalars"]
    t = np.array([t for t, _v in q])
    assert t.min() <= 0.15 and t.max() >= duration - 0.02
    rec = np.load(out / "cell" / "driver_series.npz")
    by_time = {round(x, 6): k for k, x in enumerate(rec["robot_time"])}
    hits = 0
    for ti, qi in q:
        k = by_time.get(round(ti, 6))
        if k is not None:
            np.testing.assert_array_equal(qi, rec["measured/q"][k])
            hits += 1
    assert hits >= 0.9 * duration * 100
    for e in ("/iiwa/joints/dq", "/iiwa/joints/tau", "/iiwa/energy/acceleration", "/iiwa/timing/reply_us"):
        assert len(comp[e]["Scalars:scalars"]) >= 0.9 * duration * 100, e
    assert "Capsules3D:lengths" in comp["/world/iiwa/capsules"]
    # the velocity figure's estimate is the controller's, read back from the recorded diagnostics
    series = np.load(out / "series.npz")
    err = np.abs(series["estimated/dq"] - series["truth/dq"]).max()
    assert 0.0 < err < 0.05
    return report


def test_demo_cell_short(tmp_path):
    out = tmp_path / "demo"
    stdout = _demo(out, "--duration", "1.0")
    _check(out, stdout, 1.0)


@pytest.mark.long
def test_demo_cell_full_run_yields_to_the_push(tmp_path):
    out = tmp_path / "demo"
    report = _check(out, _demo(out), 6.0)
    # the 20 N push (2.5-3.5 s) moves the TCP off the circle and the arm resumes it afterwards
    series = np.load(out / "series.npz")
    t = series["t"]
    err = np.linalg.norm(series["task/tcp_circle/error"], axis=1)
    assert err[(t > 2.6) & (t < 3.4)].max() > 0.01
    assert err[t > 5.0].max() < 0.003
    assert report["limits"]["hardware"]["position_max_violation"] == 0.0
    # lockstep across the processes: the in-process run's trajectory, bit for bit
    from service.scenario.runner import run_scenario_file

    inproc = run_scenario_file(ROOT / "configs" / "scenarios" / "demo_posture_push.yaml", tmp_path / "inproc",
                               progress=False, figures=False)
    np.testing.assert_array_equal(np.load(inproc.series_path)["truth/q"], series["truth/q"])


SESSION_DROP = "the session left COMMANDING_ACTIVE during the run"


def test_demo_cell_realtime_short(tmp_path):
    """``phri demo --mode realtime``: the driver paces the cell against the wall clock.

    Whether the session holds for the whole second depends on the machine's load (a loaded
    2-core machine misses replies and the driver ends the session, as a robot would); the run,
    its report and the monitor's recording must be complete and true either way.
    """
    out = tmp_path / "demo"
    p = subprocess.run([sys.executable, "-m", "service.cli", "demo", "--out", str(out), "--duration", "1.0",
                        "--mode", "realtime", "--no-figures"],
                       capture_output=True, text=True, timeout=600, check=False)
    report = json.loads((out / "report.json").read_text())
    assert p.returncode == (0 if report["ok"] else 1), p.stdout + p.stderr
    assert report["error"] in ("", SESSION_DROP), report["error"]
    assert report["mode"] == "realtime" and report["steps"] == 1000
    assert report["processes"] == {"iiwa.controller": 0, "iiwa.driver": 0, "monitor": 0}
    cell = yaml.safe_load((out / "cell" / "cell.yaml").read_text())
    assert cell["timing"]["mode"] == "realtime"
    print(f"realtime demo 1 s: ok={report['ok']}, missed {report['bus']['missed']}, "
          f"reply p50 {report['controller']['reply_us']['p50']:.0f} µs, "
          f"p99 {report['controller']['reply_us']['p99']:.0f} µs")

    # the recording shows what the driver measured and the session as the driver ran it
    comp = read_components(out / "demo.rrd")
    rec = np.load(out / "cell" / "driver_series.npz")
    by_time = {round(x, 6): k for k, x in enumerate(rec["robot_time"])}
    hits = 0
    for t, q in comp["/iiwa/joints/q"]["Scalars:scalars"]:
        k = by_time.get(round(t, 6))
        if k is not None:
            np.testing.assert_array_equal(q, rec["measured/q"][k])
            hits += 1
    assert hits >= 0.9 * 100
    for t, s in comp["/iiwa/fri/session_state"]["Scalars:scalars"]:
        k = by_time.get(round(t, 6))
        if k is not None:
            assert s == [rec["session_state"][k]]
    dq = comp["/iiwa/joints/dq"]["Scalars:scalars"]
    assert len(dq) >= 0.5 * 100 and max(np.abs(v).max() for _t, v in dq) > 0.0
