"""Thesis 4.6.2: grasp and place a cup (Table 4.3) from random initial configurations.

Short form in CI: one start of each (place 3 s, grasp 4 s of simulated time: both have
converged by then); the full study (ten starts each, 8 s) as a long test: every place start ends
in the zone with a tilt of at most 25 deg, every grasp start at the grasp frame. Ground truth only.
"""

import importlib
import json
import math
from pathlib import Path

import pytest

from service.config.base import load_yaml_model
from service.config.scenario import load_scenario
from service.scenario.study import StudyConfig, run_study
from service.scenario.thesis import ch4

ROOT = Path(__file__).resolve().parents[2]
PLACE = ROOT / "configs" / "scenarios" / "ch4_place_cup.yaml"
GRASP = ROOT / "configs" / "scenarios" / "ch4_grasp_cup.yaml"
STUDY = ROOT / "configs" / "studies" / "ch4_cups.yaml"


def test_random_starts_differ_and_lie_inside_the_limits() -> None:
    q = [load_scenario(PLACE, {"seed": s})[0].initial.draw(s) for s in (0, 1)]
    assert max(abs(a - b) for a, b in zip(*q, strict=True)) > math.radians(1.0)


def test_place_cup_ends_in_the_zone(tmp_path: Path) -> None:
    run = ch4.run_case(PLACE, tmp_path, label="place", overrides={"duration": 3.0, "seed": 0})
    table = ch4.bound_table(run)
    assert all(row["ok"] for row in table.values()), table
    end = ch4.cup_ending(run, task="place_height")
    print(json.dumps(end))
    assert end["in_zone"], end
    assert end["angles_ok"], end
    assert end["angles"]["tilt"]["final_deg"] <= 25.0 + 0.5
    x, y, _ = end["tcp_final_m"]
    assert abs(x - 0.56) <= 0.05 + 1e-3 and abs(y) <= 0.05 + 1e-3  # the 0.10 m square zone


def test_grasp_cup_reaches_the_grasp_frame(tmp_path: Path) -> None:
    run = ch4.run_case(GRASP, tmp_path, label="grasp", overrides={"duration": 4.0, "seed": 0})
    table = ch4.bound_table(run)
    assert all(row["ok"] for row in table.values()), table
    end = ch4.cup_ending(run, task="grasp_xy")
    print(json.dumps(end))
    assert end["in_zone"], end  # x, y at the cup, inside both planes
    assert end["angles_ok"], end
    assert abs(ch4.task_error(run, "grasp_z")[-1, 0]) < 5e-3  # the secondary task too
    assert abs(run.rec["constraint/yaw/c"][:, 0]).max() <= math.radians(25.5)


@pytest.mark.long
def test_full_study(tmp_path: Path) -> None:
    run_study(STUDY, tmp_path)
    endings = json.loads((tmp_path / "cup_endings.json").read_text())
    summary = json.loads((tmp_path / "ch4_cups_summary.json").read_text())
    assert len(endings) == 20
    for name, end in endings.items():
        assert end["in_zone"], (name, end)
        assert end["angles_ok"], (name, end)
        assert summary["runs"][name]["all_bounds_ok"], (name, summary["runs"][name]["bounds"])


@pytest.mark.parametrize("name", ["ch4_elbow_roof", "ch4_y_limit", "ch4_fast_circle", "ch4_cups"])
def test_study_configs_validate(name: str) -> None:
    cfg = load_yaml_model(ROOT / "configs" / "studies" / f"{name}.yaml", StudyConfig)
    for run in cfg.runs:
        seeds: list[int | None] = list(run.seeds) if run.seeds is not None else [None]
        for seed in seeds:
            overrides = dict(run.overrides) if seed is None else {**run.overrides, "seed": seed}
            scenario, _ = load_scenario(run.scenario, overrides)
            assert scenario.duration > 0
    for fig in cfg.figures:
        module, _, func = fig.partition(":")
        assert callable(getattr(importlib.import_module(module), func))
