"""SimConfig validation: every error is a ConfigError naming the key and the reason."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mjfri_helpers import ROBOT_YAML

from drivers.mujoco_fri import MujocoFriRobot, SimConfig, load_sim_config, parse_sim_config
from service.config.robot import RobotConfig
from service.errors import ConfigError

EXAMPLE = ROBOT_YAML.parents[2] / "sim" / "iiwa14_push.yaml"


def _yaml(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "sim.yaml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("text", "key", "reason"),
    [
        ("physics_dtt: 0.001\n", "physics_dtt", "unknown key"),
        ("noise: {position_sdt: 0.1}\n", "noise.position_sdt", "unknown key"),
        ("wrenches: [{body: flange, forse: [1, 2, 3]}]\n", "wrenches[0].forse", "unknown key"),
        ("friction: [1, 2, 3]\n", "friction", "expected 7 values (one per joint), got 3"),
        ("hold: {stiffness: [1, 2, 3, 4, 5, 6, 7, 8]}\n", "hold.stiffness", "expected 7 values"),
        ("brake: {deceleration: {deg: [100, 100]}}\n", "brake.deceleration", "expected 7 values"),
        ("control_period: 0.001\nphysics_dt: 0.0003\n", "control_period",
         "not an integer multiple of physics_dt"),
        ("control_period: 0.0002\nphysics_dt: 0.0005\n", "control_period", "not an integer multiple"),
        ("physics_dt: -0.001\n", "physics_dt", "greater than 0"),
        ("wrenches: [{body: flange, force: [1, 2]}]\n", "wrenches[0].force", "at least 3"),
        ("wrenches: [{body: flange, t0: 1.0, t1: 1.5, ramp: 0.3}]\n", "wrenches[0].ramp",
         "exceed the window"),
        ("wrenches: [{body: flange, t0: 1.0, t1: 0.5}]\n", "wrenches[0].t1", "must be finite and > t0"),
        ("quality: {good_max: 0.5, fair_max: 0.2}\n", "quality.fair_max", "must be >= good_max (0.5)"),
        ("joint_impedance: {stiffness: -1}\n", "joint_impedance.stiffness", "must be finite and >= 0"),
        ("payload: {mass: 1.0, inertia: [1, 2]}\n", "payload.inertia", "expected 3 (diagonal) or 6 values"),
        ("integrator: rk4\n", "integrator", "Input should be"),
        ("mismatch: {mass_scale: {iiwa_link_2: 0}}\n", "mismatch.mass_scale", "scale of iiwa_link_2 must be"),
        ("brake: {deceleration: -1}\n", "brake.deceleration", "must be finite and > 0"),
        ("wrenches: [{body: flange, force: [1, .nan, 0]}]\n", "wrenches[0].force[1]", "finite number"),
    ],
)
def test_bad_yaml_names_file_key_and_reason(tmp_path: Path, text: str, key: str, reason: str) -> None:
    path = _yaml(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_sim_config(path, dof=7)
    message = str(info.value)
    assert f"{path}: {key}: " in message and reason in message, message


def test_parse_names_the_key(tmp_path: Path) -> None:
    expected = r"^cell\.sim: damping: expected 7 values \(one per joint\), got 6$"
    with pytest.raises(ConfigError, match=expected):
        parse_sim_config({"damping": [0.1] * 6}, dof=7, source="cell.sim")
    assert parse_sim_config({"damping": [0.1] * 6}).damping == [0.1] * 6  # no robot: not checked yet


@pytest.mark.parametrize(
    ("sim", "key"),
    [
        (SimConfig(damping=[0.1] * 6), "sim: damping: expected 7 values"),
        (SimConfig(joint_impedance={"stiffness": [1.0] * 8}), "sim: joint_impedance.stiffness: expected 7"),
        (SimConfig(mismatch={"mass_scale": {"iiwa_link_9": 1.2}}),
         "sim: mismatch.mass_scale.iiwa_link_9: unknown link"),
        (SimConfig(wrenches=[{"body": "hand"}]), "sim: wrenches[0].body: unknown body 'hand'"),
        (SimConfig(payload={"body": "gripper", "mass": 1.0}), "sim: payload.body: unknown body"),
    ],
)
def test_robot_checks_the_sim_against_the_robot(robot_cfg: RobotConfig, sim: SimConfig, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        MujocoFriRobot(robot_cfg, sim)
    assert str(info.value).startswith(key), str(info.value)


def test_defaults_and_example_file(robot_cfg: RobotConfig) -> None:
    default = SimConfig()
    assert default.substeps == 2 and default.control_period == 0.001
    sim = load_sim_config(EXAMPLE, dof=7)
    assert sim.brake.deceleration == pytest.approx(np.radians(300))
    assert sim.payload is not None and sim.payload.mass == 1.5
    robot = MujocoFriRobot(robot_cfg, sim, seed=3)
    assert robot.dt == 0.001 and robot.n == 7
    robot.reset(np.array([0.0, 0.5, 0.0, -1.0, 0.0, 0.8, 0.0]))
    robot.run_until_commanding()
    with pytest.raises(Exception, match="frozen"):
        sim.seed = 4  # type: ignore[misc]
