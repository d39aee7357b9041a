"""Robot config loading: every error names the file, the key and the reason; units convert."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from service.config.base import Angle, AngleList, StrictModel, load_yaml_model
from service.config.robot import load_robot_config
from service.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
IIWA = ROOT / "configs/robots/iiwa14"
PANDA = ROOT / "configs/robots/panda"


def _iiwa_yaml() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((IIWA / "robot.yaml").read_text(encoding="utf-8"))
    data["urdf"] = str(IIWA / "iiwa14.urdf")
    return data


def _load(tmp_path: Path, data: dict[str, Any]) -> tuple[Path, str]:
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        load_robot_config(path)
    return path, str(err.value)


def _assert_names(message: str, *parts: str) -> None:
    for part in parts:
        assert part in message, f"{part!r} missing from: {message}"


@pytest.mark.parametrize("yaml_path", [IIWA / "robot.yaml", PANDA / "robot.yaml"], ids=["iiwa14", "panda"])
def test_shipped_configs_load(yaml_path: Path) -> None:
    cfg = load_robot_config(yaml_path)
    assert cfg.dof == 7
    assert cfg.urdf.is_file()
    assert {"tcp", "flange", "elbow"} <= set(cfg.frames)


def test_iiwa_degrees_are_radians() -> None:
    lim = load_robot_config(IIWA / "robot.yaml").limits
    np.testing.assert_allclose(lim.position_max, np.radians([170, 120, 170, 120, 170, 120, 175]))
    np.testing.assert_allclose(lim.velocity_max, np.radians([85, 85, 100, 75, 130, 135, 135]))
    assert lim.torque_max == [320, 320, 176, 176, 110, 40, 40]


def test_unknown_key_top_level(tmp_path: Path) -> None:
    data = _iiwa_yaml()
    data["colour"] = "orange"
    path, msg = _load(tmp_path, data)
    _assert_names(msg, str(path), "colour", "unknown key")


def test_unknown_key_nested(tmp_path: Path) -> None:
    data = _iiwa_yaml()
    data["limits"]["jerk_max"] = [1.0] * 7
    path, msg = _load(tmp_path, data)
    _assert_names(msg, str(path), "limits.jerk_max", "unknown key")


def test_min_above_max(tmp_path: Path) -> None:
    data = _iiwa_yaml()
    data["limits"]["position_min"] = [-1.0, -1.0, 0.5, -1.0, -1.0, -1.0, -1.0]
    data["limits"]["position_max"] = [1.0, 1.0, 0.2, 1.0, 1.0, 1.0, 1.0]
    path, msg = _load(tmp_path, data)
    _assert_names(msg, str(path), "limits", "joint 2", "position_min (0.5)", "must be < position_max (0.2)")


def test_vector_of_wrong_length(tmp_path: Path) -> None:
    data = _iiwa_yaml()
    data["limits"]["velocity_max"] = [1.0] * 6
    path, msg = _load(tmp_path, data)
    _assert_names(msg, str(path), "limits", "velocity_max", "expected 7 values", "got 6")


def test_vectors_shorter_than_the_urdf(tmp_path: Path) -> None:
    data = _iiwa_yaml()
    data["limits"] = {
        "position_min": [-1.0] * 6, "position_max": [1.0] * 6,
        "velocity_max": [1.0] * 6, "torque_max": [1.0] * 6,
    }
    path, msg = _load(tmp_path, data)
    _assert_names(msg, str(path), "limits.position_min", "expected 7 values", "iiwa14.urdf", "got 6")


def test_missing_urdf(tmp_path: Path) -> None:
    data = _iiwa_yaml()
    data["urdf"] = "missing.urdf"
    path, msg = _load(tmp_path, data)
    _assert_names(msg, str(path), "urdf", "URDF file not found", str(tmp_path / "missing.urdf"))


def test_frame_not_in_urdf(tmp_path: Path) -> None:
    data = _iiwa_yaml()
    data["frames"]["tcp"] = "tool_tip"
    path, msg = _load(tmp_path, data)
    _assert_names(msg, str(path), "frames.tcp", "'tool_tip'", "not in iiwa14.urdf")


def test_required_frame_role_missing(tmp_path: Path) -> None:
    data = _iiwa_yaml()
    del data["frames"]["flange"]
    path, msg = _load(tmp_path, data)
    _assert_names(msg, str(path), "frames", "missing frame roles ['flange']")


def test_joint_not_in_urdf(tmp_path: Path) -> None:
    data = _iiwa_yaml()
    data["joints"] = [f"iiwa_joint_{i}" for i in range(1, 7)] + ["iiwa_joint_8"]
    path, msg = _load(tmp_path, data)
    _assert_names(msg, str(path), "joints", "not in iiwa14.urdf", "['iiwa_joint_8']")


def test_nonpositive_limit(tmp_path: Path) -> None:
    data = _iiwa_yaml()
    data["limits"]["torque_max"] = [320, 320, 176, 0, 110, 40, 40]
    path, msg = _load(tmp_path, data)
    _assert_names(msg, str(path), "limits", "torque_max", "every value must be > 0")


def test_unknown_angle_unit(tmp_path: Path) -> None:
    data = _iiwa_yaml()
    data["limits"]["velocity_max"] = {"grad": [1.0] * 7}
    path, msg = _load(tmp_path, data)
    _assert_names(msg, str(path), "limits.velocity_max", "{deg: ...}", "got keys ['grad']")


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.yaml"
    with pytest.raises(ConfigError, match="file not found") as err:
        load_robot_config(path)
    assert str(path) in str(err.value)


class _Angles(StrictModel):
    one: Angle
    many: AngleList


@pytest.mark.parametrize(
    ("one", "many", "expected_one", "expected_many"),
    [
        ({"deg": 90}, {"deg": [0, 45, -180]}, math.pi / 2, [0.0, math.pi / 4, -math.pi]),
        (0.5, [0.1, -0.2], 0.5, [0.1, -0.2]),
        ({"rad": 0.5}, {"rad": [0.1]}, 0.5, [0.1]),
    ],
    ids=["deg", "plain", "rad"],
)
def test_angle_fields_convert_to_radians(
    tmp_path: Path, one: object, many: object, expected_one: float, expected_many: list[float]
) -> None:
    path = tmp_path / "angles.yaml"
    path.write_text(yaml.safe_dump({"one": one, "many": many}), encoding="utf-8")
    got = load_yaml_model(path, _Angles)
    assert got.one == pytest.approx(expected_one, abs=1e-15)
    assert got.many == pytest.approx(expected_many, abs=1e-15)
