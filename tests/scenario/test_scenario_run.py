"""End-to-end: scenario config validation, an in-process run, the report's keys, the demo."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from service.cli import main
from service.config.scenario import load_scenario
from service.errors import ConfigError
from service.scenario.runner import run_scenario

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "configs" / "scenarios" / "demo_posture_push.yaml"


def _scenario(tmp_path: Path, mutate=None, name="s.yaml") -> Path:
    data = yaml.safe_load(DEMO.read_text())
    data["robot"] = str(ROOT / "configs" / "robots" / "iiwa14" / "robot.yaml")
    data["duration"] = 0.3
    if mutate:
        mutate(data)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    ("mutate", "key", "reason"),
    [
        (lambda d: d.update(colour="red"), "colour", "unknown key"),
        (lambda d: d["controller"]["tasks"][0].update(stiffnes=3), "controller.tasks[0]", "unknown key"),
        (lambda d: d["initial"].update(q=[0.0] * 6), "initial.q", "expected 7 values"),
        (lambda d: d["sim"].update(control_period=0.0012), "control_period", "multiple"),
        (lambda d: d.update(robot="/nonexistent/robot.yaml"), "robot", "not found"),
        (lambda d: d["sim"]["wrenches"][0].update(t0=3.0, t1=2.0), "sim.wrenches[0]", "t1"),
        (lambda d: d["controller"].update(solver={"kind": "nope"}), "controller.solver", "nope"),
    ],
)
def test_bad_scenario_config_names_file_key_reason(tmp_path, mutate, key, reason):
    path = _scenario(tmp_path, mutate)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert str(path) in msg
    assert key in msg
    assert reason in msg


def test_cli_check_exit_code_and_message(tmp_path, capsys):
    bad = _scenario(tmp_path, lambda d: d.update(colour="red"))
    assert main(["scenario", "check", str(bad)]) == 2
    assert "colour: unknown key" in capsys.readouterr().err
    good = _scenario(tmp_path, name="good.yaml")
    assert main(["scenario", "check", str(good)]) == 0


def test_run_writes_report_series_figures(tmp_path):
    path = _scenario(tmp_path, lambda d: d.update(duration=3.0))
    cfg, robot = load_scenario(path)
    result = run_scenario(cfg, robot, tmp_path / "out", progress=False)
    report = json.loads(result.report_path.read_text())
    for key in ("scenario", "solver", "mode", "dt", "steps", "duration_s", "ok"):
        assert key in report
    assert report["ok"] is True
    assert report["steps"] == 3000 and report["dt"] == pytest.approx(1e-3)
    hw = report["limits"]["hardware"]
    assert set(hw) == {"position_max_violation", "position_max_violation_rel",
                       "velocity_max_violation_rel", "acceleration_max_violation_rel"}
    torque = report["torque"]
    assert len(torque["max_abs_nm"]) == 7 and len(torque["max_rate_nm_per_s"]) == 7
    assert 0 < torque["peak_ratio_to_limit"] < 1
    assert set(report["tracking"]) == {"tcp_circle", "posture", "damping"}
    assert set(report["energy"]) >= {"kinetic_max_j", "acceleration_energy_mean", "nullspace_kinetic_max_j"}
    assert set(report["timing"]) >= {"compute_us_p50", "compute_us_p99", "compute_us_max"}
    assert isinstance(report["events"], list) and any(e["kind"] == "session" for e in report["events"])
    series = np.load(result.series_path, allow_pickle=False)
    q = series["truth/q"]
    assert q.shape == (3000, 7)
    # the circle moves the arm; the push (from t = 2.5 s) shows in the estimated external torque
    assert np.ptp(q, axis=0).max() > 0.01
    t = series["t"]
    tau_ext = series["estimated/tau_ext"]
    assert np.abs(tau_ext[t > 2.8]).max() > 1.0
    assert np.abs(tau_ext[t < 2.4]).max() < 0.5
    # figures are written and are PNGs
    assert result.figures and all(f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in result.figures)
    # the report's kinetic energy equals ½ q̇ᵀ M q̇ recomputed independently with pinocchio
    import pinocchio as pin

    from service.model.robot_model import RobotModel

    m = RobotModel(robot).model
    d = m.createData()
    k = int(np.argmax(series["kinetic_energy"]))
    dq = series["truth/dq"][k]
    M = pin.crba(m, d, series["truth/q"][k])
    M = np.triu(M) + np.triu(M, 1).T
    assert report["energy"]["kinetic_max_j"] == pytest.approx(0.5 * dq @ M @ dq, rel=1e-9)
    assert math.isfinite(report["timing"]["compute_us_p99"])


def test_demo_writes_rrd_and_pngs(tmp_path, capsys):
    short = _scenario(tmp_path, lambda d: d.update(duration=0.5), name="demo.yaml")
    assert main(["demo", "--scenario", str(short), "--out", str(tmp_path / "demo"), "--quiet"]) == 0
    out = capsys.readouterr().out
    rrd = tmp_path / "demo" / "demo.rrd"
    assert str(rrd) in out and rrd.stat().st_size > 1000
    assert (tmp_path / "demo" / "summary.png").exists()
    from rerun.chunk import RrdReader

    entities = {chunk.entity_path for chunk in RrdReader(str(rrd)).stream()}
    assert {"/iiwa/joints/q", "/iiwa/joints/tau_ext", "/world/iiwa/skeleton"} <= entities
