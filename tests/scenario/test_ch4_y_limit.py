"""Thesis 4.6.1: the conflict between the circle and y_EE <= 0.2 m (Table 4.2), under pushes.

Short form in CI: 7 simulated seconds of the scenario (the end effector reaches the wall after
about 4.5 s and slides on it) with one sharp push past the wall at 6 s while the robot's
external-torque estimate is filtered at 20 Hz: the task gives way in y only, the torques stay
bounded through the transition, and the push that got a few millimetres past the wall returns
monotonically. Full study (four runs, up to 25 s) as a long test. Ground truth only.
"""

import json
from pathlib import Path

import pytest

from service.scenario.study import run_study
from service.scenario.thesis import ch4

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "configs" / "scenarios" / "ch4_y_limit_push.yaml"
STUDY = ROOT / "configs" / "studies" / "ch4_y_limit.yaml"
SHORT = {
    "duration": 7.0,
    "sim.ext_torque_filter_hz": 20.0,
    "sim.wrenches": [{"name": "push_past_wall", "body": "iiwa_link_5", "force": [0.0, 30.0, 0.0],
                      "t0": 6.0, "t1": 6.6, "ramp": 0.05}],
}


@pytest.fixture(scope="module")
def short(tmp_path_factory: pytest.TempPathFactory) -> ch4.Ch4Run:
    out = tmp_path_factory.mktemp("ch4_y_limit")
    return ch4.run_case(SCENARIO, out, label="push_through", overrides=SHORT)


def test_task_is_sacrificed_in_y_only(short: ch4.Ch4Run) -> None:
    m = ch4.conflict_metrics(short, wall="ee_y_limit", task="ee_circle", axis=1, settle=0.3)
    print(json.dumps(m))
    assert m["duration_s"] > 0.8  # the wall was reached and the task gave way
    assert m["max_error_along_m"] > 0.05
    assert m["max_error_across_m"] < 5e-3  # x and z keep tracking
    assert m["torque_rate_max_nm_s"] < 5e3  # no blow-up at the singular transition
    assert m["transition_torque_rate_max_nm_s"] < 5e3
    assert ch4.solver_events(short)["stops"] == 0


def test_push_past_the_wall_recovers_smoothly(short: ch4.Ch4Run) -> None:
    rc = ch4.recovery_metrics(short, wall="ee_y_limit")
    print(json.dumps(rc))
    assert 0.2 < rc["excess_max_mm"] < 10.0  # the push did get past, a little
    assert rc["recovery_time_s"] < 0.5
    assert rc["regrowths"] == 0
    assert rc["torque_rate_max_nm_s"] < 5e3
    table = ch4.bound_table(short)
    assert table["joint_limits"]["ok"], table
    assert table["elbow_roof"]["ok"], table


@pytest.mark.long
def test_full_study(tmp_path: Path) -> None:
    run_study(STUDY, tmp_path)
    metrics = json.loads((tmp_path / "y_limit_metrics.json").read_text())
    summary = json.loads((tmp_path / "ch4_y_limit_summary.json").read_text())
    for label in ("pushes", "no_push"):
        run = summary["runs"][label]
        assert run["all_bounds_ok"], run["bounds"]
        assert run["events"]["stops"] == 0, run["events"]
        c = metrics[label]["conflict"]
        assert c["max_error_along_m"] > 0.3
        assert c["max_error_across_m"] < 5e-3
        assert c["transition_torque_rate_max_nm_s"] < 5e3
    rc = metrics["push_through"]["recovery"]
    assert rc["recovery_time_s"] < 0.5 and rc["regrowths"] == 0
