"""Rotational plane and cone limits: analytic angles and the behaviour at θ = 0."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from constraint_helpers import fd_dJdq, fd_jacobian, rows_at
from pydantic import TypeAdapter

from service.constraints.base import Constraint
from service.constraints.factory import ConstraintConfig, build_constraint
from service.constraints.rotational_cone import RotationalConeConstraint
from service.constraints.rotational_plane import RotationalPlaneConstraint
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray

ADAPTER: TypeAdapter[ConstraintConfig] = TypeAdapter(ConstraintConfig)


def _build(model: RobotModel, **cfg: Any) -> Constraint:
    return build_constraint(ADAPTER.validate_python(cfg), model)


def _q(q1: float = 0.0, b: float = 0.0, g: float = 0.0, d: float = 0.0, q7: float = 0.0) -> FloatArray:
    # tcp z axis of the iiwa: tilted by b - g + d about the y axis turned by q1 (q3 = q5 = 0)
    return np.array([q1, b, 0.0, g, 0.0, d, q7])


def cone(model: RobotModel, **kw: Any) -> RotationalConeConstraint:
    cfg: dict[str, Any] = {"kind": "rotational_cone", "name": "cone", "frame": "tcp", "axis": "z",
           "reference": [0, 0, 1], "max": {"deg": 30}, "acceleration_max": 5.0}
    cfg.update(kw)
    con = _build(model, **cfg)
    assert isinstance(con, RotationalConeConstraint)
    return con


def plane(model: RobotModel, **kw: Any) -> RotationalPlaneConstraint:
    cfg: dict[str, Any] = {"kind": "rotational_plane", "name": "plane", "frame": "tcp", "axis": "z",
           "normal": [1, 0, 0], "max": {"deg": 20}, "acceleration_max": 5.0}
    cfg.update(kw)
    con = _build(model, **cfg)
    assert isinstance(con, RotationalPlaneConstraint)
    return con


@pytest.mark.parametrize(
    ("b", "g", "d"), [(0.3, 0.0, 0.0), (0.4, 0.9, 0.1), (-0.2, 0.5, 0.25), (1.0, -0.5, 0.4)]
)
def test_cone_angle_is_the_analytic_tilt(model: RobotModel, b: float, g: float, d: float) -> None:
    con = cone(model, max={"deg": 170})
    for q1 in (0.0, 0.7):
        r = rows_at(con, model, _q(q1, b, g, d), np.zeros(7))
        assert r.c[0] == pytest.approx(abs(b - g + d), abs=1e-12)


@pytest.mark.parametrize(("b", "g", "d"), [(0.3, 0.0, 0.0), (0.4, 0.9, 0.1), (-0.2, 0.5, 0.25)])
def test_plane_signed_angle_is_the_analytic_tilt_and_matches_the_thesis_angle(
    model: RobotModel, b: float, g: float, d: float
) -> None:
    con = plane(model, max={"deg": 80})
    t = b - g + d
    r = rows_at(con, model, _q(0.0, b, g, d), np.zeros(7))
    assert r.c[0] == pytest.approx(t, abs=1e-12)  # signed: the normal is world x
    # q1 turns the tilt plane: θ_s = asin(sin q1 sin t) against the normal world y
    con_y = plane(model, normal=[0, 1, 0], max={"deg": 80})
    r = rows_at(con_y, model, _q(0.6, b, g, d), np.zeros(7))
    assert r.c[0] == pytest.approx(math.asin(math.sin(0.6) * math.sin(t)), abs=1e-12)
    # eq. 4.20-4.21: p = n × (u × n), θ = atan2(‖u × p‖, u · p) equals |θ_s|
    snap = model.update(_q(0.6, b, g, d), np.zeros(7))
    u, n = snap.frame("tcp").R[:, 2], np.array([0.0, 1.0, 0.0])
    p = np.cross(n, np.cross(u, n))
    theta = math.atan2(np.linalg.norm(np.cross(u, p)), u @ p)
    assert abs(r.c[0]) == pytest.approx(theta, abs=1e-12)


def test_plane_at_theta_zero_is_smooth_no_degeneracy(model: RobotModel) -> None:
    """u in the plane: the thesis's u_θ is 0/0 there; the signed angle has a clean row."""
    con = plane(model)
    q = _q(0.0, 0.4, 0.4, 0.0, 0.5)  # tilt 0: u = world z, in the plane x = 0
    rng = np.random.default_rng(0)
    dq = rng.uniform(-1, 1, 7)
    r = rows_at(con, model, q, dq)
    assert r.c[0] == pytest.approx(0.0, abs=1e-12)
    assert not con.degenerate
    np.testing.assert_allclose(con.direction, [0.0, 1.0, 0.0], atol=1e-12)  # u × n = z × x
    np.testing.assert_allclose(r.J, fd_jacobian(con, model, q), atol=1e-8)
    np.testing.assert_allclose(r.dJdq, fd_dJdq(con, model, q, dq), atol=1e-7)
    assert np.isfinite(r.lo).all() and np.isfinite(r.hi).all()


def test_plane_at_the_pole_uses_a_stable_direction_and_returns(model: RobotModel) -> None:
    con = plane(model, normal=[0, 0, 1])  # u = world z is normal to the plane: θ_s = 90°
    r = rows_at(con, model, _q(0.0, 1e-3), np.zeros(7))
    before, was_degenerate = con.direction.copy(), con.degenerate
    assert not was_degenerate
    r = rows_at(con, model, _q(), np.ones(7))
    assert con.degenerate
    assert r.c[0] == pytest.approx(math.pi / 2)
    assert np.isfinite(r.J).all() and np.isfinite(r.dJdq).all() and np.isfinite(r.dc).all()
    np.testing.assert_allclose(con.direction, before, atol=1e-3)  # continuous with the last one
    assert r.hi[0] < 0.0 and r.lo[0] <= r.hi[0]  # past the limit: return


def test_cone_at_theta_zero_is_inactive_and_finite(model: RobotModel) -> None:
    con = cone(model)
    r = rows_at(con, model, _q(0.2, 0.4, 0.4), np.ones(7))
    assert con.degenerate
    assert r.c[0] == pytest.approx(0.0, abs=1e-9)
    for arr in (r.J, r.dJdq, r.c, r.dc):
        assert np.isfinite(arr).all()
    assert r.lo[0] == -math.inf and r.hi[0] == math.inf  # far from θ_max: inactive
    assert abs(con.direction @ np.array([0.0, 0.0, 1.0])) < 1e-12  # e ⊥ a
    # near the limit the row is active
    r = rows_at(con, model, _q(0.0, math.radians(25)), np.zeros(7))
    assert math.isfinite(r.hi[0]) and r.lo[0] == -math.inf


def test_cone_direction_is_continuous_through_theta_zero(model: RobotModel) -> None:
    con = cone(model)
    rows_at(con, model, _q(0.0, 1e-4), np.zeros(7))
    e_before = con.direction.copy()
    np.testing.assert_allclose(e_before, [0.0, 1.0, 0.0], atol=1e-6)  # z × x-tilt
    rows_at(con, model, _q(0.0, 0.0), np.zeros(7))
    assert con.degenerate
    np.testing.assert_allclose(con.direction, e_before, atol=1e-6)


def test_cone_with_theta_min_pushes_away_from_the_axis_at_theta_zero(model: RobotModel) -> None:
    con = cone(model, min={"deg": 10}, max={"deg": 40})
    r = rows_at(con, model, _q(0.1, 0.3, 0.3), np.zeros(7))
    assert con.degenerate
    assert r.lo[0] > 0.0 and r.lo[0] <= r.hi[0]  # past θ_min: the box asks θ̈ > 0
    assert np.linalg.norm(r.J) > 0.1
    # the row's first-order prediction J δq is a lower bound of the true growth of θ from 0
    # (a cone-like distance), so pushing along Jᵀ raises θ at least as predicted
    for s in (1e-4, 1e-3):
        theta = rows_at(con, model, _q(0.1, 0.3, 0.3) + s * r.J[0], np.zeros(7)).c[0]
        assert theta >= s * float(r.J[0] @ r.J[0]) * (1 - 1e-3)


def test_inverted_cone_and_pi(model: RobotModel) -> None:
    """θ_max > 90°: the axis stays outside the opposite cone; at θ = π (u = -a) the row returns."""
    con = cone(model, reference=[0, 0, -1], max={"deg": 150})
    r = rows_at(con, model, _q(0.0, 0.3), np.zeros(7))
    assert r.c[0] == pytest.approx(math.pi - 0.3)
    assert r.hi[0] < 0.0  # past 150°
    r = rows_at(con, model, _q(), np.zeros(7))
    assert con.degenerate and r.c[0] == pytest.approx(math.pi)
    assert np.isfinite(r.J).all() and r.hi[0] < 0.0
