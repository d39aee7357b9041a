"""Constraint configuration: YAML lists, defaults, validation errors and frame tracking."""

from __future__ import annotations

import math
import textwrap
from typing import Any

import numpy as np
import pytest
import yaml
from pydantic import TypeAdapter, ValidationError

from service.config.base import StrictModel
from service.config.robot import RobotConfig
from service.constraints import CartesianWallConstraint, JointLimitConstraint, ObstacleConstraint
from service.constraints.factory import ConstraintConfig, build_constraint, build_constraints
from service.constraints.joint_limits import DEFAULT_JOINT_ACCELERATION
from service.errors import ConfigError
from service.model.robot_model import RobotModel

ADAPTER: TypeAdapter[list[ConstraintConfig]] = TypeAdapter(list[ConstraintConfig])

TABLE_4_1 = textwrap.dedent("""
    - kind: joint_limits
      position_max: {deg: [165, 115, 165, 115, 165, 115, 170]}
      position_min: {deg: [-165, -115, -115, -165, -165, -115, -170]}
      velocity_max: {deg: [100, 120, 110, 130, 130, 180, 180]}
      acceleration_max: {deg: [300, 300, 300, 300, 300, 300, 300]}
    - kind: cartesian_wall
      name: elbow_roof
      frame: elbow
      axis: z
      max: 0.5
      velocity_max: 0.2
      velocity_min: -0.06
      acceleration_max: 0.2
    - kind: rotational_cone
      name: tool_cone
      frame: tcp
      axis: z
      reference: [0, 0, -1]
      max: {deg: 40}
      velocity_max: {deg: 90}
      acceleration_max: {deg: 300}
    - kind: rotational_plane
      name: tool_plane
      frame: flange
      axis: x
      normal: [0, 0, 1]
      max: {deg: 15}
      acceleration_max: 3.0
    - kind: obstacle
      safe_distance: 0.05
      approach_velocity_max: 0.3
      braking: 1.0
      geometry:
        bodies:
          - {kind: sphere, name: tool, frame: tcp, radius: 0.04}
          - {kind: capsule, name: forearm, frame: iiwa_link_5, a: [0, 0, 0], b: [0, 0, 0.2], radius: 0.07}
        obstacles:
          - {kind: box, name: table, center: [0.6, 0, 0.1], size: [0.8, 1.2, 0.2]}
          - {kind: sphere, name: head, center: [0.5, 0.5, 1.0], radius: 0.15}
""")


class _Holder(StrictModel):
    constraints: list[ConstraintConfig]


def test_yaml_list_builds_every_kind_and_tracks_frames(model: RobotModel) -> None:
    cfgs = ADAPTER.validate_python(yaml.safe_load(TABLE_4_1))
    cons = build_constraints(cfgs, model)
    assert [c.name for c in cons] == ["joint_limits", "elbow_roof", "tool_cone", "tool_plane", "obstacles"]
    assert [c.dim for c in cons] == [7, 1, 1, 1, 4]
    for frame in ("elbow", "tcp", "flange", "iiwa_link_5"):
        assert frame in model.snapshot.frames
    q = np.radians([50, 80, -90, -97, 0, 100, 0])  # initial configuration of ch. 4.6.1
    snap = model.update(q, np.zeros(7))
    for con in cons:
        r = con.compute(snap, 1e-3)
        for arr in (r.J, r.dJdq, r.c, r.dc):
            assert np.isfinite(arr[np.isfinite(r.c)]).all()
        assert (r.ddc_min <= r.ddc_max).all()
    joint = cons[0]
    assert isinstance(joint, JointLimitConstraint)
    np.testing.assert_allclose(np.degrees(joint.c_min[2:4]), [-115, -165])  # asymmetric, Table 4.1
    np.testing.assert_allclose(np.degrees(joint.a_max), 300)
    wall = cons[1]
    assert isinstance(wall, CartesianWallConstraint)
    assert wall.v_min[0] == -0.06 and wall.v_max[0] == 0.2 and wall.a_min[0] == -0.2
    assert wall.c_min[0] == -math.inf and wall.dc_max[0] == 0.2
    assert isinstance(cons[4], ObstacleConstraint)
    assert cons[4].pairs == ("tool/table", "tool/head", "forearm/table", "forearm/head")


def test_joint_limit_defaults_are_the_hardware_limits(model: RobotModel, robot_cfg: RobotConfig) -> None:
    (cfg,) = ADAPTER.validate_python([{"kind": "joint_limits"}])
    con = build_constraint(cfg, model)
    assert isinstance(con, JointLimitConstraint)
    np.testing.assert_allclose(con.c_max, robot_cfg.limits.position_max)
    np.testing.assert_allclose(con.c_min, robot_cfg.limits.position_min)
    np.testing.assert_allclose(con.v_max, robot_cfg.limits.velocity_max)
    np.testing.assert_allclose(con.v_min, -np.array(robot_cfg.limits.velocity_max))
    np.testing.assert_allclose(con.a_max, DEFAULT_JOINT_ACCELERATION)  # the iiwa file has none
    (cfg,) = ADAPTER.validate_python([{"kind": "joint_limits", "position_margin": {"deg": 5}}])
    con = build_constraint(cfg, model)
    np.testing.assert_allclose(np.degrees(con.c_max), [165, 115, 165, 115, 165, 115, 170])  # Table 6.1


@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ({"kind": "joint_limits", "position_max": [1.0, 2.0]}, "expected 7 values"),
        ({"kind": "joint_limits", "position_min": [0.5] * 7, "position_max": [0.4] * 7}, "c_min < c_max"),
        ({"kind": "cartesian_wall", "name": "w", "frame": "nope", "axis": "z", "max": 1.0,
          "acceleration_max": 1.0}, "frame"),
    ],
)
def test_build_errors_name_the_constraint(model: RobotModel, entry: dict[str, Any], match: str) -> None:
    (cfg,) = ADAPTER.validate_python([entry])
    with pytest.raises(ConfigError, match=match):
        build_constraint(cfg, model)


@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ({"kind": "cartesian_wall", "name": "w", "frame": "tcp", "axis": "z", "acceleration_max": 1.0},
         "give 'min', 'max' or both"),
        ({"kind": "cartesian_wall", "name": "w", "frame": "tcp", "normal": [0, 0, 0], "max": 1.0,
          "acceleration_max": 1.0}, "non-zero"),
        ({"kind": "cartesian_wall", "name": "w", "frame": "tcp", "axis": "z", "normal": [0, 0, 1],
          "max": 1.0, "acceleration_max": 1.0}, "exactly one"),
        ({"kind": "cartesian_wall", "name": "w", "frame": "tcp", "axis": "z", "max": 1.0, "min": 2.0,
          "acceleration_max": 1.0}, "must be <"),
        ({"kind": "cartesian_wall", "name": "w", "frame": "tcp", "axis": "z", "max": 1.0},
         "acceleration_max"),
        ({"kind": "rotational_plane", "name": "p", "frame": "tcp", "normal": [0, 0, 1], "max": {"deg": 95},
          "acceleration_max": 1.0}, "90"),
        ({"kind": "rotational_cone", "name": "c", "frame": "tcp", "reference": [0, 0, 1], "max": {"deg": 20},
          "min": {"deg": 30}, "acceleration_max": 1.0}, "min < max"),
        ({"kind": "obstacle", "safe_distance": 0.05, "braking": 1.0,
          "geometry": {"bodies": [{"kind": "sphere", "name": "t", "frame": "tcp"}],
                       "obstacles": [{"kind": "sphere", "name": "b", "center": [0, 0, 1], "radius": 0.1}],
                       "pairs": [["t", "x"]]}}, "unknown obstacle"),
        ({"kind": "joint_limits", "speed": 1.0}, "Extra inputs"),
        ({"kind": "wall"}, "does not match any of the expected tags"),
    ],
)
def test_validation_errors(entry: dict[str, Any], match: str) -> None:
    with pytest.raises(ValidationError, match=match):
        _Holder.model_validate({"constraints": [entry]})


def test_duplicate_names(model: RobotModel) -> None:
    cfgs = ADAPTER.validate_python([{"kind": "joint_limits"}, {"kind": "joint_limits"}])
    with pytest.raises(ConfigError, match="duplicate"):
        build_constraints(cfgs, model)
