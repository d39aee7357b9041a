"""Thesis ch. 3.4.1: the circle with Table 3.1 joint limits, FIRAS vs variable-gain FIRAS vs SJS.

Short form (7 simulated seconds: joint 5 reaches its limit after about 4 s) in CI; the full
20 s study as a long test. Ground truth only (report.json, series.npz).
"""

import importlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from service.config.base import load_yaml_model
from service.config.scenario import load_scenario
from service.scenario.recording import Recording
from service.scenario.runner import run_scenario
from service.scenario.study import StudyConfig, StudyEntry, StudyResult, run_study

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "configs" / "scenarios"
STUDY = ROOT / "configs" / "studies" / "ch3_circle_methods.yaml"
SHORT_S = 7.0
SJS_Q_MAX_DEG = np.array([160, 110, 160, 110, 160, 110, 165])


def _short_study(out: Path) -> Path:
    runs = [
        {"label": label, "scenario": str(SCENARIOS / f"ch3_circle_{name}.yaml"),
         "overrides": {"duration": SHORT_S}}
        for label, name in (("firas", "firas"), ("firas_variable", "firas_variable"), ("sjs", "sjs"))
    ]
    path = out / "study.yaml"
    path.write_text(yaml.safe_dump({
        "name": "ch3_circle_short", "runs": runs,
        "figures": ["service.scenario.thesis.ch3:circle_comparison"],
    }))
    return path


def run_without_run_figures(study_path: Path, out: Path) -> StudyResult:
    """`run_study` without each run's standard figures (the study's own figures are drawn)."""
    cfg = load_yaml_model(study_path, StudyConfig)
    result = StudyResult(cfg)
    for run in cfg.runs:
        scenario, robot = load_scenario(run.scenario, run.overrides)
        run_result = run_scenario(scenario, robot, out / run.label, progress=False, figures=False)
        result.entries.append(StudyEntry(run.label, scenario.seed, run_result))
    for fig in cfg.figures:
        module, _, name = fig.partition(":")
        getattr(importlib.import_module(module), name)(result, out)
    return result


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    base = tmp_path_factory.mktemp("ch3_circle")
    out = base / "out"
    result = run_without_run_figures(_short_study(base), out)
    metrics = json.loads((out / "circle_methods_metrics.json").read_text())["runs"]
    return result, metrics, out


def _entry(result, label):
    (entry,) = result.by_label(label)
    return entry


def _check_sjs(entry, *, joints_at_limit):
    report = entry.report
    assert report["ok"] is True
    lim = report["limits"]["joint_limits"]
    print(f"{entry.label}: position excess {lim['position_max_violation_rel']:.3e} of range, "
          f"velocity excess {lim['velocity_max_violation_rel']:.3e} of limit")
    assert lim["position_max_violation_rel"] <= 1e-3
    assert lim["velocity_max_violation_rel"] <= 1e-2
    # Not vacuous: the named joints did run into their (upper) SJS limits.
    q = np.degrees(Recording.load(entry.result.series_path)["truth/q"])
    for j in joints_at_limit:
        assert q[:, j - 1].max() > SJS_Q_MAX_DEG[j - 1] - 0.2, f"joint {j} never reached its limit"


def test_short_sjs_keeps_the_joints_within_their_limits(short):
    result, _, _ = short
    _check_sjs(_entry(result, "sjs"), joints_at_limit=[5])


def _check_ordering(metrics):
    f, fv, s = metrics["firas"], metrics["firas_variable"], metrics["sjs"]
    for key in ("peak_torque_rate_nm_s", "hf_torque_rms_nm", "velocity_reversals"):
        print(f"{key}: firas {f[key]:.4g}, firas_variable {fv[key]:.4g}, sjs {s[key]:.4g}")
    # FIRAS throws joint 5 back and forth in the critical zone (Fig. 3.9a): torque peaks,
    # energy above 2 Hz, many velocity reversals; the joint also overshoots the zone's border.
    assert f["peak_torque_rate_nm_s"] > 50.0 * s["peak_torque_rate_nm_s"]
    assert f["hf_torque_rms_nm"] > 50.0 * s["hf_torque_rms_nm"]
    assert f["velocity_reversals"] > 10 * s["velocity_reversals"]
    assert f["position_violation_rel"] > s["position_violation_rel"]
    # The damping zone of the variable gain removes the oscillations (Fig. 3.9b).
    assert fv["hf_torque_rms_nm"] < f["hf_torque_rms_nm"] / 50.0
    assert fv["peak_torque_rate_nm_s"] < f["peak_torque_rate_nm_s"] / 50.0
    # SJS: smooth (Fig. 3.9c).
    assert s["hf_torque_rms_nm"] < 0.05
    assert s["peak_torque_rate_nm_s"] < 100.0


def test_short_firas_oscillates_where_sjs_is_smooth(short):
    _, metrics, _ = short
    _check_ordering(metrics)


def test_short_all_methods_follow_the_circle_until_the_limits(short):
    _, metrics, _ = short
    for label, m in metrics.items():
        # Before joint 5 reaches its limit every method tracks within a millimetre; the
        # saturated joints then cost some tracking, but the circle is never lost.
        assert m["tracking_max_mm"] < 40.0, label


def test_short_figures_and_tables_are_written(short):
    _, metrics, out = short
    for name in ("fig_3_8_tcp.png", "fig_3_9_joints_torques.png", "circle_methods_metrics.md"):
        assert (out / name).stat().st_size > 500, name
    md = (out / "circle_methods_metrics.md").read_text()
    for label in ("firas", "firas_variable", "sjs"):
        assert f"| {label} |" in md
    assert metrics["sjs"]["method"] == "SJS (successive)"
    assert metrics["firas"]["method"].startswith("FIRAS (η = 3")


@pytest.mark.long
def test_full_circle_study(tmp_path):
    result = run_study(STUDY, tmp_path)
    metrics = json.loads((tmp_path / "circle_methods_metrics.json").read_text())["runs"]
    _check_sjs(_entry(result, "sjs"), joints_at_limit=[5, 7])
    _check_ordering(metrics)
    # A stiffer field makes FIRAS worse (Fig. 3.2: the gain sets how hard the field kicks).
    assert (metrics["firas_eta10"]["peak_torque_rate_nm_s"] > metrics["firas"]["peak_torque_rate_nm_s"]
            > metrics["firas_eta1"]["peak_torque_rate_nm_s"])
    assert all(math.isfinite(m["hf_torque_rms_nm"]) for m in metrics.values())
