"""Helpers of the constraint tests (imported by name: this folder is on sys.path under pytest)."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from service.constraints.base import Constraint
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray

ROBOT_YAML = Path(__file__).resolve().parents[2] / "configs" / "robots" / "iiwa14" / "robot.yaml"
DT = 1e-3


def random_state(
    model: RobotModel, rng: np.random.Generator, speed: float = 1.0
) -> tuple[FloatArray, FloatArray]:
    """A random configuration inside 90 % of the limits and a random velocity [rad/s]."""
    q = rng.uniform(0.9 * np.asarray(model.q_min), 0.9 * np.asarray(model.q_max))
    dq = rng.uniform(-speed, speed, model.nv)
    return q, dq


class Rows(NamedTuple):
    J: FloatArray
    dJdq: FloatArray
    c: FloatArray
    dc: FloatArray
    lo: FloatArray
    hi: FloatArray


def rows_at(con: Constraint, model: RobotModel, q: FloatArray, dq: FloatArray, t: float = 0.0) -> Rows:
    """Copies of the constraint rows at ``(q, q̇, t)``."""
    snap = model.update(q, dq, t)
    r = con.compute(snap, DT)
    return Rows(r.J.copy(), r.dJdq.copy(), r.c.copy(), r.dc.copy(), r.ddc_min.copy(), r.ddc_max.copy())


def fd_jacobian(con: Constraint, model: RobotModel, q: FloatArray, h: float = 1e-6) -> FloatArray:
    """Central finite-difference ``∂c/∂q`` (columns), at zero velocity."""
    z = np.zeros_like(q)
    J = np.zeros((con.dim, len(q)))
    for j in range(len(q)):
        dqj = np.zeros_like(q)
        dqj[j] = h
        J[:, j] = (rows_at(con, model, q + dqj, z).c - rows_at(con, model, q - dqj, z).c) / (2 * h)
    return J


def fd_dJdq(con: Constraint, model: RobotModel, q: FloatArray, dq: FloatArray, h: float = 1e-6) -> FloatArray:
    """Central finite difference of ``J_c(q(t)) q̇`` along ``q(t) = q + t q̇`` (zero q̈)."""
    Jp = rows_at(con, model, q + h * dq, dq).J
    Jm = rows_at(con, model, q - h * dq, dq).J
    return (Jp @ dq - Jm @ dq) / (2 * h)
