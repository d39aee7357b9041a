"""Shared fixtures of the constraint tests: the iiwa14 model."""

from __future__ import annotations

import pytest
from constraint_helpers import ROBOT_YAML

from service.config.robot import RobotConfig, load_robot_config
from service.model.robot_model import RobotModel


@pytest.fixture(scope="session")
def robot_cfg() -> RobotConfig:
    return load_robot_config(ROBOT_YAML)


@pytest.fixture
def model(robot_cfg: RobotConfig) -> RobotModel:
    return RobotModel(robot_cfg, frames=("elbow",))
