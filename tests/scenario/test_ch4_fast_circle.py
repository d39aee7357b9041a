"""Thesis 4.6.1: the circle at 2.51 rad/s with the joint limits of Table 4.1 and a push (Fig. 4.7).

Short form in CI: 4 simulated seconds (1 s speed ramp, a push on the forearm from 2.5 s to 3.5 s);
the full study (16 s, with and without the elbow roof) as a long test. Ground truth only.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from service.scenario.study import run_study
from service.scenario.thesis import ch4

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "scenarios" / "ch4_fast_circle.yaml"
STUDY = ROOT / "configs" / "studies" / "ch4_fast_circle.yaml"
SHORT = {
    "duration": 4.0,
    "controller.tasks[0].reference.ramp_time": 1.0,
    "sim.wrenches[0].t0": 2.5,
    "sim.wrenches[0].t1": 3.5,
}


def test_fast_circle_tracks_and_keeps_the_limits(tmp_path: Path) -> None:
    run = ch4.run_case(SCENARIO, tmp_path, label="fast", overrides=SHORT)
    table = ch4.bound_table(run)
    assert all(row["ok"] for row in table.values()), table
    assert ch4.solver_events(run)["stops"] == 0
    t = run.rec["t"]
    e = np.linalg.norm(ch4.task_error(run, "ee_circle"), axis=1)
    before = (t > 1.5) & (t < 2.35)
    print(f"error before the push {1e3 * e[before].max():.3f} mm, "
          f"during and after it {1e3 * e[t > 2.35].max():.3f} mm")
    assert e[before].max() < 2e-3  # 0.88 m/s along the path: one control period of lag is 0.9 mm
    assert e[t > 2.35].max() < 2e-2
    assert np.abs(run.rec["truth/tau_ext"]).max() > 1.0  # the push happened


@pytest.mark.long
def test_full_study(tmp_path: Path) -> None:
    run_study(STUDY, tmp_path)
    summary = json.loads((tmp_path / "ch4_fast_circle_summary.json").read_text())
    for label, run in summary["runs"].items():
        assert run["all_bounds_ok"], (label, run["bounds"])
    metrics = json.loads((tmp_path / "fast_circle_metrics.json").read_text())
    assert metrics["joints"]["max_error_before_push_m"] < 2e-3
