"""Thesis 4.6.1: the circle under the elbow roof, strict (augmented) vs soft (successive) hierarchy.

Short form in CI: the circle at 1.0 rad/s (instead of 0.314) for 5.5 simulated seconds, which
reaches the roof after about 3.5 s and saturates the joint limits of Table 4.1 as the full run
does after 11-12 s. Full study (25 s, four runs) as a long test. Ground truth only.
"""

import json
from pathlib import Path
from typing import Any

import pytest

from service.scenario.recording import Recording
from service.scenario.runner import RunResult
from service.scenario.study import StudyConfig, StudyEntry, StudyResult, run_study
from service.scenario.thesis import ch4

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "scenarios" / "ch4_elbow_roof.yaml"
STUDY = ROOT / "configs" / "studies" / "ch4_elbow_roof.yaml"
JOINT_LIMITS = {
    "kind": "joint_limits",
    "name": "joint_limits",
    "position_min": {"deg": [-165, -115, -165, -115, -165, -115, -170]},
    "position_max": {"deg": [165, 115, 165, 115, 165, 115, 170]},
    "velocity_max": {"deg": [100, 120, 110, 130, 130, 180, 180]},
    "acceleration_max": {"deg": [300, 300, 300, 300, 300, 300, 300]},
}
Short = tuple[Path, ch4.Ch4Run, ch4.Ch4Run]
SHORT: dict[str, Any] = {"duration": 5.5, "controller.tasks[0].reference.angular_speed": 1.0}


@pytest.fixture(scope="module")
def short(tmp_path_factory: pytest.TempPathFactory) -> Short:
    out = tmp_path_factory.mktemp("ch4_elbow_roof")
    strict = ch4.run_case(SCENARIO, out / "strict", label="strict", overrides=SHORT)
    soft = ch4.run_case(SCENARIO, out / "soft", label="soft", overrides={
        **SHORT, "controller.solver.kind": "successive", "controller.constraints": [JOINT_LIMITS]})
    return out, strict, soft


def test_bounds_hold_and_the_roof_is_reached(short: Short) -> None:
    _, strict, soft = short
    for run in (strict, soft):
        table = ch4.bound_table(run)
        assert all(row["ok"] for row in table.values()), (run.label, table)
        assert ch4.solver_events(run)["stops"] == 0, ch4.solver_events(run)
    elbow = strict.rec["constraint/elbow_roof/c"][:, 0]
    assert elbow.max() > 0.5 - 1e-3, "the elbow never reached its roof"
    assert elbow.max() < 0.5 + 1e-3
    # The saturation loop of Fig. 4.1 (strict: the roof) and of Fig. 3.7 (soft: joints) was active.
    assert strict.rec["solver/active_rows"].max() >= 1
    assert soft.rec["solver/active_rows"].max() >= 1


def test_strict_beats_soft(short: Short) -> None:
    _, strict, soft = short
    e_strict = ch4.rms(ch4.task_error(strict, "ee_circle"))
    e_soft = ch4.rms(ch4.task_error(soft, "ee_circle"))
    print(f"RMS error: strict {1e3 * e_strict:.3f} mm, soft {1e3 * e_soft:.3f} mm")
    assert e_strict < 2e-3
    assert e_soft > 5.0 * e_strict


def test_figures_and_summary(short: Short) -> None:
    out, strict, soft = short
    cfg = StudyConfig.model_validate({"name": "ch4_elbow_roof_short", "runs": [
        {"label": "strict", "scenario": SCENARIO}, {"label": "soft", "scenario": SCENARIO}]})
    result = StudyResult(cfg)
    for run in (strict, soft):
        entry = StudyEntry(run.label, run.seed, _result(out / run.label, run))
        entry._recording = run.rec
        result.entries.append(entry)
    # The study reloads each run's scenario from the study config: give it the runs' overrides.
    cfg.runs[0].overrides.update(SHORT)
    cfg.runs[1].overrides.update({**SHORT, "controller.solver.kind": "successive",
                                  "controller.constraints": [JOINT_LIMITS]})
    figs = ch4.elbow_roof_figures(result, out / "figs") + ch4.summary(result, out / "figs")
    names = {p.name for p in figs}
    assert {"fig4_3_elbow.png", "fig4_3_joints.png", "fig4_4_paths.png", "fig4_5_error.png"} <= names
    assert all(p.stat().st_size > 0 for p in figs)
    metrics = json.loads((out / "figs" / "elbow_roof_metrics.json").read_text())
    assert metrics["strict_beats_soft"] is True
    summary = json.loads((out / "figs" / "ch4_elbow_roof_short_summary.json").read_text())
    assert summary["runs"]["strict"]["all_bounds_ok"] is True


def _result(out: Path, run: ch4.Ch4Run) -> RunResult:
    return RunResult(run.report, out / "report.json", out / "series.npz", [])


@pytest.mark.long
def test_full_study(tmp_path: Path) -> None:
    result = run_study(STUDY, tmp_path)
    runs = {r.label: r for r in ch4.study_runs(result)}
    # soft_roof: the successive hierarchy meets a genuine conflict (Table 4.1's 0.2 m/s² roof
    # deceleration cannot hold joint 2 at its limit, 19.99 s) and stops; the stop keeps every
    # joint inside its box too.
    for label in ("strict", "strict_joints", "soft", "soft_roof"):
        table = ch4.bound_table(runs[label])
        assert all(row["ok"] for row in table.values()), (label, table)
    metrics = json.loads((tmp_path / "elbow_roof_metrics.json").read_text())
    print(f"RMS: strict {1e3 * metrics['strict_rms_m']:.3f} mm, soft {1e3 * metrics['soft_rms_m']:.3f} mm")
    assert metrics["strict_beats_soft"] is True
    assert Recording.load(tmp_path / "strict" / "series.npz")["constraint/elbow_roof/c"].max() > 0.499
