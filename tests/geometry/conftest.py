"""Fixtures of the geometry tests (this folder is on sys.path under pytest)."""

from __future__ import annotations

import pytest
from geometry_paths import IIWA_YAML

from service.config.robot import RobotConfig, load_robot_config


@pytest.fixture(scope="session")
def iiwa_cfg() -> RobotConfig:
    return load_robot_config(IIWA_YAML)
