"""Task stacks from YAML: every kind parses, builds, tracks its frames and computes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydantic import TypeAdapter

from service.config.base import StrictModel, load_yaml_model
from service.errors import ConfigError
from service.model.robot_model import RobotModel
from service.tasks.factory import TaskConfig, build_task, build_tasks

STACK_YAML = """
tasks:
  - kind: cartesian_position
    name: ee
    frame: tcp
    coordinates: [x, y, z]
    stiffness: 800
    damping_ratio: 1.0
    reference:
      kind: circle
      radius: 0.35
      plane: yz
      angular_speed: 0.314
  - kind: cartesian_position
    name: elbow_height
    frame: elbow
    coordinates: [z]
    impedance: iwis
    stiffness: 300
    damping_ratio: 0.7
  - kind: orientation
    name: tool_down
    frame: tcp
    axes: [x, y]
    rpy: {deg: [180, 0, 0]}
    max_speed: 0.5
  - kind: cartesian_position
    name: octagon
    frame: iiwa_link_6
    stiffness: 100
    reference: {kind: polygon, radius: 0.3, sides: 8, plane: yz, through_centre: true,
                tolerance: 0.001, max_speed: 0.85}
  - kind: cartesian_position
    name: path
    frame: flange
    coordinates: [x, z]
    reference: {kind: waypoints, points: [[0, 0, 0.1], [0.1, 0, 0.1]], relative: true,
                tolerance: 0.005, max_speed: 0.2, speed_along_path: true}
  - kind: cartesian_position
    name: goal
    reference: {kind: goal, position: [0.5, 0.0, 0.6], max_speed: 0.4}
  - kind: joint_posture
    target: {deg: [50, 80, -90, -97, 0, 100, 0]}
    stiffness: 10
  - kind: joint_damping
    damping: 10
"""


class _Stack(StrictModel):
    tasks: list[TaskConfig]


def test_yaml_stack_builds_and_computes(tmp_path: Path, model: RobotModel) -> None:
    path = tmp_path / "stack.yaml"
    path.write_text(STACK_YAML, encoding="utf-8")
    stack = load_yaml_model(path, _Stack)
    assert "iiwa_link_6" not in model.snapshot.frames
    tasks = build_tasks(stack.tasks, model)
    assert "iiwa_link_6" in model.snapshot.frames  # the factory tracked it
    assert [t.dim for t in tasks] == [3, 1, 2, 3, 2, 3, 7, 7]
    q = np.radians([50.0, 80.0, -90.0, -97.0, 0.0, 100.0, 0.0])
    snap = model.update(q, np.full(7, 0.1))
    for t in tasks:
        t.reset(snap, 0.0)
    for t in tasks:
        terms = t.compute(snap, 0.01)
        for arr in terms:
            assert np.all(np.isfinite(arr)), t.name


def test_yaml_errors_name_the_key(tmp_path: Path, model: RobotModel) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(
        "tasks:\n  - kind: cartesian_position\n    reference: {kind: circle, radius: 0.1, "
        "plane: yz, angular_speed: 1, radiu: 2}\n",
        encoding="utf-8",
    )
    with pytest.raises(ConfigError, match=r"bad\.yaml: tasks\[0\].*reference.*radiu: unknown key"):
        load_yaml_model(path, _Stack)
    adapter: TypeAdapter[TaskConfig] = TypeAdapter(TaskConfig)
    with pytest.raises(ConfigError, match="no_such_frame"):
        build_task(
            adapter.validate_python({"kind": "cartesian_position", "frame": "no_such_frame"}), model
        )
    with pytest.raises(ConfigError, match="repeated axes"):
        build_task(adapter.validate_python({"kind": "orientation", "axes": ["x", "x"]}), model)
    with pytest.raises(ConfigError, match="speed limit needs damping"):
        build_task(
            adapter.validate_python(
                {
                    "kind": "cartesian_position",
                    "damping": 0,
                    "reference": {"kind": "goal", "max_speed": 0.1},
                }
            ),
            model,
        )
