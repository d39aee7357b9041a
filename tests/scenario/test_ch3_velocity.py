"""Thesis ch. 3.4.2 (Fig. 3.12): the circle r = 0.35 m at 0.314 rad/s with the reduced velocity
limits of Table 3.2 (joint 2: 10°/s, joint 3: 15°/s), SJS at δt = 5 ms.

Short form: 8 simulated seconds (joint 6 reaches its position limit after about 1 s, joint 3
runs at its velocity limit from about 3 s, joint 2 from about 6.5 s); the full turn as a long test.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from service.config.scenario import load_scenario
from service.scenario.recording import Recording
from service.scenario.runner import run_scenario
from service.scenario.study import run_study

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "scenarios" / "ch3_velocity_circle_sjs.yaml"
STUDY = ROOT / "configs" / "studies" / "ch3_velocity_limits.yaml"
V_MAX_DEG = np.array([100, 10, 15, 130, 130, 180, 180])  # Table 3.2
Q_MAX_DEG = np.array([160, 110, 160, 110, 160, 110, 165])


def _check(report, series_path):
    assert report["ok"] is True
    lim = report["limits"]["joint_limits"]
    print(f"position excess {lim['position_max_violation_rel']:.3e} of range, velocity excess "
          f"{lim['velocity_max_violation_rel']:.3e} of limit, tracking {report['tracking']['circle']}")
    assert lim["position_max_violation_rel"] <= 1e-3
    assert lim["velocity_max_violation_rel"] <= 1e-2
    rec = Recording.load(series_path)
    dq = np.degrees(np.abs(rec["truth/dq"]))
    q = np.degrees(rec["truth/q"])
    # Not vacuous: joints 2 and 3 run at their reduced velocity limits, joint 6 at its position limit.
    for j in (2, 3):
        assert dq[:, j - 1].max() > 0.99 * V_MAX_DEG[j - 1], f"joint {j} never reached its velocity limit"
    assert q[:, 5].max() > Q_MAX_DEG[5] - 0.2
    return rec


def test_short_sjs_saturates_the_reduced_velocity_limits(tmp_path):
    cfg, robot = load_scenario(SCENARIO, {"duration": 8.0})
    result = run_scenario(cfg, robot, tmp_path, progress=False, figures=False)
    _check(result.report, result.series_path)
    # The joints left free follow the circle within a centimetre and a half.
    assert result.report["tracking"]["circle"]["max"] < 0.015


@pytest.mark.long
def test_full_velocity_limits_study(tmp_path):
    result = run_study(STUDY, tmp_path)
    (entry,) = result.by_label("sjs")
    _check(entry.report, entry.result.series_path)
    metrics = json.loads((tmp_path / "velocity_limits_metrics.json").read_text())["runs"]["sjs"]
    assert metrics["hf_torque_rms_nm"] < 0.1  # smooth while saturated (no chattering)
    assert math.isfinite(metrics["peak_torque_rate_nm_s"])
    assert (tmp_path / "fig_3_12_sjs.png").stat().st_size > 1000
