"""Shared fixtures of the emulated-robot tests: the iiwa14 configuration."""

from __future__ import annotations

import pytest
from mjfri_helpers import ROBOT_YAML

from service.config.robot import RobotConfig, load_robot_config


@pytest.fixture(scope="session")
def robot_cfg() -> RobotConfig:
    return load_robot_config(ROBOT_YAML)
