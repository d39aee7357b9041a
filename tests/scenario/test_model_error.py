"""Model-error study: the worst-violation table against independent computations from the series."""

from __future__ import annotations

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
    THESIS,
    Violations,
    load_rows,
    markdown,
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
    computed here from the recorded true joint positions and velocities."""
    path = ROOT / "configs" / "scenarios" / "ch3_circle_sjs.yaml"
    overrides = {"duration": 2.0, "sim.payload": {"body": "flange", "mass": 2.0, "com": [0.0, 0.0, 0.05],
                                                  "inertia": [0.003, 0.003, 0.002]}}
    run = run_case(path, tmp_path / "run", label="ch3_circle.payload_2kg", overrides=overrides)
    v = violations("ch3_circle.payload_2kg", run.cfg, run.report)
    q, dq = run.rec["truth/q"], run.rec["truth/dq"]
    lim = next(c for c in run.cfg.controller.constraints if c.kind == "joint_limits")
    lo, hi = np.array(lim.position_min), np.array(lim.position_max)
    hw = run.robot.limits
    hlo, hhi = np.array(hw.position_min), np.array(hw.position_max)
    pos = max(float((np.maximum(q - hi, lo - q).clip(0) / (hi - lo)).max()),
              float((np.maximum(q - hhi, hlo - q).clip(0) / (hhi - hlo)).max()))
    vmax = np.array(lim.velocity_max)
    vel_rel = max(float(((np.abs(dq) - vmax).clip(0) / vmax).max()),
                  float(((np.abs(dq) - np.array(hw.velocity_max)).clip(0) / np.array(hw.velocity_max)).max()))
    print(f"\nch3_circle payload 2 kg, 2 s: joint pos {v.joint_position_pct:.4f} %, "
          f"joint vel {v.joint_velocity_pct:.4f} %")
    assert v.joint_position_pct == pytest.approx(100.0 * pos, abs=1e-9)
    assert v.joint_velocity_pct == pytest.approx(100.0 * vel_rel, abs=1e-9)
    assert math.isnan(v.wall_mm) and math.isnan(v.rotation_deg)
    assert v.ok and v.case == "payload_2kg" and v.scenario == "ch3_circle"
    # the table round-trips through its JSON
    files = write_table("model_error_test", [v], tmp_path / "table")
    assert [f.suffix for f in files] == [".json", ".md", ".png"]
    back = load_rows(files[0])[0]
    for key, value in asdict(v).items():
        other = getattr(back, key)
        assert (math.isnan(value) and math.isnan(other)) if isinstance(value, float) and math.isnan(value) \
            else other == value, key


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
