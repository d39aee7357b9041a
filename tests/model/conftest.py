"""Fixtures of the model tests: every arm of ``model_helpers.ARMS``, loaded through its config."""

from __future__ import annotations

import numpy as np
import pytest
from model_helpers import ARMS, Arm, States, random_states

from service.config.robot import RobotConfig, load_robot_config
from service.model.robot_model import RobotModel


@pytest.fixture(scope="session", params=ARMS, ids=[a.name for a in ARMS])
def arm(request: pytest.FixtureRequest) -> Arm:
    return request.param  # type: ignore[no-any-return]


@pytest.fixture(scope="session")
def cfg(arm: Arm) -> RobotConfig:
    return load_robot_config(arm.yaml)


@pytest.fixture
def model(cfg: RobotConfig, arm: Arm) -> RobotModel:
    return RobotModel(cfg, frames=arm.extra_frames)


@pytest.fixture
def states(model: RobotModel, arm: Arm) -> States:
    lo, hi, vmax = (np.asarray(a) for a in (model.q_min, model.q_max, model.dq_max))
    return random_states(lo, hi, vmax, seed=len(arm.name))
