"""Shared fixtures of the solver tests: the iiwa14 model and random states."""

from __future__ import annotations

import numpy as np
import pytest
from solver_doubles import iiwa_model

from service.model.robot_model import RobotModel


@pytest.fixture
def model() -> RobotModel:
    return iiwa_model()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)
