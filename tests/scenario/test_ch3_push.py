"""Thesis ch. 3.4.2 (Fig. 3.13): a person pushes the joints towards their limits; SJS keeps them
inside and stays friendly, FIRAS under the same pushes kicks and vibrates.

Short form: the first push only (4.5 simulated seconds: the elbow is pushed down, joint 6 reaches
its upper limit after about 2.5 s and is held there against the push); the five pushes of the
full scenario and its variants as a long test.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from service.config.scenario import load_scenario
from service.scenario.recording import Recording
from service.scenario.runner import run_scenario
from service.scenario.study import run_study
from service.scenario.thesis.ch3 import run_metrics, scenario_limits

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "scenarios" / "ch3_push_sjs.yaml"
STUDY = ROOT / "configs" / "studies" / "ch3_push.yaml"
Q_LIM_DEG = np.array([160, 110, 160, 110, 160, 110, 165])
FIRAS = {
    "controller.constraints": [],
    "controller.solver": {
        "kind": "firas", "hierarchy": {"kind": "successive"},
        "position_min": {"deg": [-170, -120, -170, -120, -170, -120, -175]},
        "position_max": {"deg": [170, 120, 170, 120, 170, 120, 175]},
        "critical_distance": {"deg": 10}, "eta": 3.0,
    },
}


def _check_sjs(report):
    assert report["ok"] is True
    lim = report["limits"]["joint_limits"]
    print(f"{report['scenario']}: position excess {lim['position_max_violation_rel']:.3e} of range, "
          f"velocity excess {lim['velocity_max_violation_rel']:.3e} of limit")
    assert lim["position_max_violation_rel"] <= 1e-3
    assert lim["velocity_max_violation_rel"] <= 1e-2


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch3_push")
    ref, _ = scenario_limits(*load_scenario(SCENARIO))
    assert ref is not None
    runs = {}
    for label, overrides in (("sjs", {}), ("firas", FIRAS)):
        cfg, robot = load_scenario(SCENARIO, {"duration": 4.5, **overrides})
        result = run_scenario(cfg, robot, out / label, progress=False, figures=False)
        rec = Recording.load(result.series_path)
        _, physical = scenario_limits(cfg, robot)
        runs[label] = (result.report, rec, run_metrics(rec, result.report["dt"], ref, physical))
    return runs


def test_short_sjs_holds_the_pushed_joint_at_its_limit(short):
    report, rec, _ = short["sjs"]
    _check_sjs(report)
    q = np.degrees(rec["truth/q"])
    pushed = np.abs(rec["truth/tau_ext"]).max(axis=1) > 1.0
    at_limit = q[:, 5] > Q_LIM_DEG[5] - 0.05
    # Joint 6 reaches its limit and stays there for over a second while the push goes on.
    assert np.count_nonzero(at_limit & pushed) * report["dt"] > 1.0
    assert report["limits"]["hardware"]["position_max_violation_rel"] == 0.0


def test_short_sjs_is_friendly_where_firas_kicks(short):
    _, _, s = short["sjs"]
    _, _, f = short["firas"]
    for key in ("peak_torque_rate_nm_s", "hf_torque_rms_nm", "velocity_reversals",
                "velocity_violation_rel"):
        print(f"{key}: sjs {s[key]:.4g}, firas {f[key]:.4g}")
    # SJS: no vibration (little torque above 2 Hz), no kick (torque rate), the joint comes to
    # rest at the limit (few reversals).
    assert s["hf_torque_rms_nm"] < 0.2
    assert s["peak_torque_rate_nm_s"] < 200.0
    assert s["velocity_reversals"] <= 5
    # FIRAS bounces joint 6 in its critical zone under the same push.
    assert f["hf_torque_rms_nm"] > 20.0 * s["hf_torque_rms_nm"]
    assert f["peak_torque_rate_nm_s"] > 20.0 * s["peak_torque_rate_nm_s"]
    assert f["velocity_reversals"] > 20 * max(s["velocity_reversals"], 1)
    assert f["velocity_violation_rel"] > 1.0  # more than twice the Table 3.1 velocity limit


@pytest.mark.long
def test_full_push_study(tmp_path):
    result = run_study(STUDY, tmp_path)
    for label in ("sjs", "sjs_unfiltered_estimate", "sjs_fast_pushes"):
        (entry,) = result.by_label(label)
        _check_sjs(entry.report)
    (entry,) = result.by_label("sjs")
    q = np.degrees(Recording.load(entry.result.series_path)["truth/q"])
    # The pushes drive joint 6 to both of its limits and joint 4 to its lower limit.
    assert q[:, 5].max() > Q_LIM_DEG[5] - 0.1 and q[:, 5].min() < -Q_LIM_DEG[5] + 0.1
    assert q[:, 3].min() < -Q_LIM_DEG[3] + 0.1
    metrics = json.loads((tmp_path / "push_metrics.json").read_text())["runs"]
    assert metrics["firas"]["hf_torque_rms_nm"] > 20.0 * metrics["sjs"]["hf_torque_rms_nm"]
    assert metrics["firas"]["peak_torque_rate_nm_s"] > 5.0 * metrics["sjs"]["peak_torque_rate_nm_s"]
    assert (tmp_path / "fig_3_13_sjs.png").stat().st_size > 1000
