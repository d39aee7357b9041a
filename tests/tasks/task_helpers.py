"""Helpers shared by the task tests (imported by name: this folder is on sys.path under pytest)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray

ROBOT_YAML = Path(__file__).resolve().parents[2] / "configs" / "robots" / "iiwa14" / "robot.yaml"


def random_state(
    model: RobotModel, rng: np.random.Generator, speed: float = 1.0
) -> tuple[FloatArray, FloatArray]:
    """A random configuration inside 90 % of the limits and a random velocity [rad/s]."""
    lo, hi = 0.9 * np.asarray(model.q_min), 0.9 * np.asarray(model.q_max)
    q = rng.uniform(lo, hi)
    dq = rng.uniform(-speed, speed, model.nv)
    return q, dq
