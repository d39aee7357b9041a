"""Model-error study: the worst-violation table against independent computations from the series."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from service.config.base import load_yaml_model
from service.config.scenario import load_scenario
from service.errors import PhriError
from service.scenario.study import StudyConfig
from service.scenario.thesis.ch4 import run_case
from service.scenario.thesis.model_error import (
    CASES,
    PAYLOAD,
    THESIS,
    Violations,
    check_identified_payload,
    excess_after_start,
    identified_payload_robot,
    load_rows,
    markdown,
    rows_from_runs,
    split_label,
    violations,
    worst_by_case,
    write_table,
)

ROOT = Path(__file__).resolve().parents[2]
STUDIES = sorted((ROOT / "configs" / "studies").glob("model_error_*.yaml"))


def test_studies_validate_and_cover_every_case() -> None:
    """Every run of the three studies loads (overrides valid) and each scenario has every case."""
    assert len(STUDIES) == 3
    for path in STUDIES:
        cfg = load_yaml_model(path, StudyConfig)
        by_scenario: dict[str, set[str]] = {}
        for run in cfg.runs:
            scenario, case = split_label(run.label)
            by_scenario.setdefault(scenario, set()).add(case)
            scen, _robot = load_scenario(run.scenario, dict(run.overrides))
            sim = scen.sim
            if case in ("mass_p10", "combined"):
                assert sim.mismatch.mass_scale == pytest.approx(1.1)
            if case == "mass_m10":
                assert sim.mismatch.mass_scale == pytest.approx(0.9)
            if case in ("payload_2kg", "combined"):
                assert sim.payload is not None and sim.payload.mass == pytest.approx(2.0)
            if case == "nominal":
                assert sim.payload is None and sim.mismatch.mass_scale == 1.0
        assert all(cases == set(CASES) for cases in by_scenario.values()), by_scenario


def test_split_label_rejects_unknown_cases() -> None:
    assert split_label("ch3_push.payload_2kg") == ("ch3_push", "payload_2kg")
    with pytest.raises(PhriError, match=r"expected '<scenario>\.<case>'"):
        split_label("ch3_push")
    with pytest.raises(PhriError, match="case of"):
        split_label("ch3_push.heavier")


def test_one_case_matches_the_series(tmp_path: Path) -> None:
    """ch3 circle with the unknown 2 kg payload (2 s): the table's joint excess equals the excess
    computed here from the recorded true joint positions and velocities; the table rebuilt from the
    run folder (`rows_from_runs`) is the same row."""
    path = ROOT / "configs" / "scenarios" / "ch3_circle_sjs.yaml"
    overrides = {"duration": 2.0, "sim.payload": {"body": "flange", "mass": 2.0, "com": [0.0, 0.0, 0.05],
                                                  "inertia": [0.003, 0.003, 0.002]}}
    label = "ch3_circle.payload_2kg"
    run = run_case(path, tmp_path / "runs" / label, label=label, overrides=overrides)
    q, dq = run.rec["truth/q"], run.rec["truth/dq"]
    v = violations(label, run.cfg, run.report, q=q, hardware=run.robot.limits)
    lim = next(c for c in run.cfg.controller.constraints if c.kind == "joint_limits")
    lo, hi = np.array(lim.position_min), np.array(lim.position_max)
    hw = run.robot.limits
    hlo, hhi = np.array(hw.position_min), np.array(hw.position_max)

    def beyond_start(a: np.ndarray, b: np.ndarray) -> float:
        worst = 0.0
        for j in range(q.shape[1]):
            e = [max(0.0, q[k, j] - b[j], a[j] - q[k, j]) / (b[j] - a[j]) for k in range(q.shape[0])]
            worst = max(worst, max(x - e[0] for x in e))
        return worst

    pos = max(beyond_start(lo, hi), beyond_start(hlo, hhi))
    vmax = np.array(lim.velocity_max)
    vel_rel = float(((np.abs(dq) - vmax).clip(0) / vmax).max())
    hvmax = np.array(hw.velocity_max)
    hw_rel = float(((np.abs(dq) - hvmax).clip(0) / hvmax).max())
    print(f"\nch3_circle payload 2 kg, 2 s: joint pos {v.joint_position_pct:.4f} % (start "
          f"{v.start_position_pct:.4f} %), joint vel {v.joint_velocity_pct:.4f} %, "
          f"hardware vel {v.hardware_velocity_pct:.4f} %")
    assert v.joint_position_pct == pytest.approx(100.0 * pos, abs=1e-9)
    assert v.joint_velocity_pct == pytest.approx(100.0 * vel_rel, abs=1e-9)
    assert v.hardware_velocity_pct == pytest.approx(100.0 * hw_rel, abs=1e-9)
    assert math.isnan(v.wall_mm) and math.isnan(v.rotation_deg)
    assert v.ok and v.case == "payload_2kg" and v.scenario == "ch3_circle"
    # the same row from the run folder through a one-run study
    study = tmp_path / "study.yaml"
    study.write_text(f"name: t\nruns:\n  - label: {label}\n    scenario: {path}\n"
                     f"    overrides: {json.dumps(overrides)}\n")
    again = rows_from_runs(study, tmp_path / "runs")
    assert len(again) == 1
    _same(again[0], v)
    # the table round-trips through its JSON
    files = write_table("model_error_test", [v], tmp_path / "table")
    assert [f.suffix for f in files] == [".json", ".md", ".png"]
    _same(load_rows(files[0])[0], v)


def _same(a: Violations, b: Violations) -> None:
    for key, value in asdict(b).items():
        other = getattr(a, key)
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(other), key
        else:
            assert other == value, key


def test_excess_counts_only_growth_beyond_the_start() -> None:
    """A joint that starts 2 deg beyond its limit and is pushed back counts 0; one that goes 1 deg
    further counts that degree; the start's excess is returned beside it."""
    lo, hi = np.radians([-100.0, -100.0]), np.radians([100.0, 100.0])
    back = np.radians([[102.0, 0.0], [101.0, 10.0], [99.0, 20.0]])
    assert excess_after_start(back, lo, hi) == pytest.approx((0.0, 2.0 / 200.0))
    further = np.radians([[102.0, 0.0], [103.0, 0.0], [101.0, -100.5]])
    worst, start = excess_after_start(further, lo, hi)
    assert worst == pytest.approx(1.0 / 200.0) and start == pytest.approx(2.0 / 200.0)
    with pytest.raises(PhriError, match="expected q"):
        excess_after_start(back[:, :1], lo, hi)


def _row(scenario: str, case: str, **kw: float) -> Violations:
    base = {"joint_position_pct": 0.0, "joint_velocity_pct": 0.0, "wall_mm": math.nan, "wall_pct": math.nan,
            "rotation_deg": math.nan, "cartesian_velocity_pct": math.nan}
    base.update(kw)
    return Violations(scenario, case, stops=0, solver_failures=0, ok=True, **base)


def test_worst_by_case_and_thesis_verdict() -> None:
    """Worst values, increases over nominal and the thesis verdict on hand-made rows."""
    rows = [
        _row("a", "nominal", joint_position_pct=0.2, joint_velocity_pct=1.0),
        _row("a", "payload_2kg", joint_position_pct=0.5, joint_velocity_pct=3.0),
        _row("b", "nominal", wall_mm=1.0, wall_pct=100 * 1e-3 / 0.82, rotation_deg=0.5),
        _row("b", "payload_2kg", wall_mm=9.0, wall_pct=100 * 9e-3 / 0.82, rotation_deg=2.5,
             cartesian_velocity_pct=1.0),
    ]
    w = worst_by_case(rows)
    assert w["payload_2kg"]["position_pct"] == pytest.approx(100 * 9e-3 / 0.82)
    assert w["payload_2kg"]["orientation_deg"] == pytest.approx(2.5)
    assert w["payload_2kg"]["velocity_pct"] == pytest.approx(3.0)
    assert w["payload_2kg"]["velocity_pct_increase"] == pytest.approx(2.0)
    assert w["payload_2kg"]["orientation_deg_increase"] == pytest.approx(2.0)
    assert rows[1].meets() == {"position": True, "orientation": True, "velocity": False}
    assert rows[3].meets() == {"position": False, "orientation": False, "velocity": True}
    assert THESIS == {"position_pct": 1.0, "orientation_deg": 2.0, "velocity_pct": 2.0}
    md = markdown("t", rows)
    assert "| b | payload_2kg |" in md and "thesis (real LBR)" in md


def test_identified_payload_robot_matches_the_simulated_payload(tmp_path: Path) -> None:
    """The URDF with the payload fused to the flange gives the controller's model the mass matrix and
    gravity MuJoCo computes for the simulated robot carrying `PAYLOAD` (3 random postures)."""
    import mujoco

    from drivers.mujoco_fri.config import PayloadConfig
    from drivers.mujoco_fri.robot import MujocoFriRobot
    from service.config.robot import load_robot_config
    from service.model.robot_model import RobotModel

    robot_yaml = identified_payload_robot(ROOT / "configs" / "robots" / "iiwa14" / "robot.yaml",
                                          PayloadConfig(**PAYLOAD), tmp_path)
    model = RobotModel(load_robot_config(robot_yaml))
    scen, robot_cfg = load_scenario(ROOT / "configs" / "scenarios" / "ch4_elbow_roof.yaml",
                                    {"sim.payload": PAYLOAD})
    sim = MujocoFriRobot(robot_cfg, scen.sim, seed=0)
    m = sim.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(3)
    lo, hi = np.array(robot_cfg.limits.position_min), np.array(robot_cfg.limits.position_max)
    for _ in range(3):
        q = rng.uniform(lo, hi)
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        col = np.zeros(m.nv)
        for i in range(m.nv):
            e = np.zeros(m.nv)
            e[i] = 1.0
            mujoco.mj_mulM(m, d, col, e)
            M[:, i] = col
        snap = model.update(q, np.zeros(7), 0.0)
        np.testing.assert_allclose(snap.M, M, atol=1e-9)
        np.testing.assert_allclose(snap.g, d.qfrc_bias, atol=1e-9)
    nominal = RobotModel(robot_cfg).update(q, np.zeros(7), 0.0)
    assert abs(nominal.M[4, 4] - snap.M[4, 4]) > 1e-3  # the payload is not the nominal model
    with pytest.raises(PhriError, match="expected a link"):
        identified_payload_robot(ROOT / "configs" / "robots" / "iiwa14" / "robot.yaml",
                                 PayloadConfig(body="gripper", mass=1.0), tmp_path / "bad")


@pytest.mark.long
def test_identified_payload_meets_the_figures(tmp_path: Path) -> None:
    """The two runs that fail with the payload unknown meet the thesis's figures with it identified."""
    rows = check_identified_payload(tmp_path)
    for r in rows:
        print(f"\n{r.scenario} identified payload: joint pos {r.joint_position_pct:.4f} %, joint vel "
              f"{r.joint_velocity_pct:.4f} %, wall {r.wall_mm:.4f} mm, ok {r.ok}")
        assert r.ok and all(r.meets().values())
