"""Finite-difference checks of J_c, J̇_c q̇ and ċ of every constraint on random iiwa14 states."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from constraint_helpers import fd_dJdq, fd_jacobian, random_state, rows_at
from pydantic import TypeAdapter

from service.constraints.base import Constraint
from service.constraints.factory import ConstraintConfig, build_constraint
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray

ADAPTER: TypeAdapter[ConstraintConfig] = TypeAdapter(ConstraintConfig)
N_STATES = 6


def _build(model: RobotModel, cfg: dict[str, Any]) -> Constraint:
    return build_constraint(ADAPTER.validate_python(cfg), model)


def _unit(rng: np.random.Generator) -> list[float]:
    v = rng.normal(size=3)
    return [float(x) for x in v / np.linalg.norm(v)]


def _check(
    con: Constraint, model: RobotModel, rng: np.random.Generator, *, dJdq_tol: float = 1e-7,
    skip: Callable[[FloatArray], bool] | None = None,
) -> None:
    worst_J = worst_d = 0.0
    done = 0
    while done < N_STATES:
        q, dq = random_state(model, rng)
        if skip is not None and skip(q):
            continue
        r = rows_at(con, model, q, dq)
        J_fd = fd_jacobian(con, model, q)
        scale = 1.0 + np.abs(J_fd).max()
        np.testing.assert_allclose(r.J, J_fd, atol=1e-6 * scale)
        np.testing.assert_allclose(r.dc, r.J @ dq + 0.0, atol=1e-12)
        d_fd = fd_dJdq(con, model, q, dq)
        np.testing.assert_allclose(r.dJdq, d_fd, atol=dJdq_tol * (1.0 + np.abs(d_fd).max()))
        worst_J = max(worst_J, float(np.abs(r.J - J_fd).max()))
        worst_d = max(worst_d, float(np.abs(r.dJdq - d_fd).max()))
        done += 1
    print(f"\n{con.name}: max |J - J_fd| {worst_J:.2e}, max |J̇q̇ - fd| {worst_d:.2e}")


def test_joint_limits_rows(model: RobotModel) -> None:
    con = _build(model, {"kind": "joint_limits"})
    rng = np.random.default_rng(0)
    q, dq = random_state(model, rng)
    r = rows_at(con, model, q, dq)
    np.testing.assert_array_equal(r.J, np.eye(7))
    np.testing.assert_array_equal(r.c, q)
    np.testing.assert_array_equal(r.dc, dq)
    np.testing.assert_array_equal(r.dJdq, np.zeros(7))


@pytest.mark.parametrize("frame", ["tcp", "elbow", "iiwa_link_6"])
def test_cartesian_wall_fd(model: RobotModel, frame: str) -> None:
    rng = np.random.default_rng(1)
    con = _build(model, {
        "kind": "cartesian_wall", "name": f"wall_{frame}", "frame": frame, "point": [0.03, -0.05, 0.08],
        "normal": _unit(rng), "max": 0.5, "acceleration_max": 1.0,
    })
    _check(con, model, rng)


def test_cartesian_wall_value_is_the_point_coordinate(model: RobotModel) -> None:
    con = _build(model, {"kind": "cartesian_wall", "name": "roof", "frame": "elbow", "axis": "z",
                         "max": 0.5, "acceleration_max": 0.2})
    q, dq = random_state(model, np.random.default_rng(2))
    r = rows_at(con, model, q, dq)
    snap = model.update(q, dq)
    assert r.c[0] == pytest.approx(snap.frame("elbow").p[2])
    np.testing.assert_allclose(r.J[0], snap.frame("elbow").J[2])


@pytest.mark.parametrize("axis", ["x", "z", [0.3, -0.2, 0.9]])
def test_rotational_plane_fd(model: RobotModel, axis: str | list[float]) -> None:
    rng = np.random.default_rng(3)
    normal = _unit(rng)
    con = _build(model, {
        "kind": "rotational_plane", "name": "plane", "frame": "tcp", "axis": axis, "normal": normal,
        "max": {"deg": 30}, "acceleration_max": 5.0,
    })

    def near_pole(q: FloatArray) -> bool:  # keep away from u = ±n, where the angle has no derivative
        return abs(math.cos(rows_at(con, model, q, np.zeros(7)).c[0])) < 0.1

    _check(con, model, rng, skip=near_pole)


@pytest.mark.parametrize("frame", ["tcp", "elbow"])
def test_rotational_cone_fd(model: RobotModel, frame: str) -> None:
    rng = np.random.default_rng(4)
    con = _build(model, {
        "kind": "rotational_cone", "name": "cone", "frame": frame, "axis": "z", "reference": _unit(rng),
        "max": {"deg": 60}, "acceleration_max": 5.0,
    })

    def near_axis(q: FloatArray) -> bool:
        return abs(math.sin(rows_at(con, model, q, np.zeros(7)).c[0])) < 0.1

    _check(con, model, rng, skip=near_axis)


def _obstacle(model: RobotModel, bodies: list[dict[str, Any]], obstacles: list[dict[str, Any]]) -> Constraint:
    return _build(model, {
        "kind": "obstacle", "safe_distance": 0.05, "approach_velocity_max": 0.5, "braking": 2.0,
        "geometry": {"bodies": bodies, "obstacles": obstacles},
    })


SPHERE = {"kind": "sphere", "name": "ball", "center": [0.4, 0.3, 0.6], "radius": 0.1}
BOX = {"kind": "box", "name": "table", "center": [0.5, -0.2, 0.1], "size": [0.6, 0.8, 0.1],
       "rpy": {"deg": [10, -5, 30]}}
POINT = {"kind": "sphere", "name": "tcp", "frame": "tcp"}
BALL = {"kind": "sphere", "name": "wrist", "frame": "iiwa_link_6", "center": [0.0, 0.02, 0.05],
        "radius": 0.07}
CAPSULE = {"kind": "capsule", "name": "forearm", "frame": "iiwa_link_4", "a": [0, 0, 0],
           "b": [0, 0.2, 0.15], "radius": 0.06}


@pytest.mark.parametrize(
    ("body", "obstacle"),
    [(POINT, SPHERE), (BALL, SPHERE), (CAPSULE, SPHERE), (POINT, BOX), (BALL, BOX), (CAPSULE, BOX)],
    ids=["point-sphere", "ball-sphere", "capsule-sphere", "point-box", "ball-box", "capsule-box"],
)
def test_obstacle_jacobian_is_the_distance_gradient(
    model: RobotModel, body: dict[str, Any], obstacle: dict[str, Any]
) -> None:
    con = _obstacle(model, [body], [obstacle])
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(N_STATES):
        q, dq = random_state(model, rng)
        r = rows_at(con, model, q, dq)
        if abs(r.c[0]) < 1e-3:  # touching: the distance has no derivative
            continue
        J_fd = fd_jacobian(con, model, q)
        np.testing.assert_allclose(r.J, J_fd, atol=2e-6)
        np.testing.assert_allclose(r.dc, r.J @ dq, atol=1e-12)  # static obstacle
        worst = max(worst, float(np.abs(r.J - J_fd).max()))
    print(f"\n{body['name']}/{obstacle['name']}: max |J - J_fd| {worst:.2e}")


def test_obstacle_dJdq_of_a_point_against_a_sphere_is_the_thesis_model_and_conservative(
    model: RobotModel,
) -> None:
    """J̇q̇ = u_cᵀ J̇_p q̇; the exact second derivative adds -‖(I - u uᵀ) ṗ‖² / ρ ≤ 0."""
    con = _obstacle(model, [POINT], [SPHERE])
    rng = np.random.default_rng(6)
    center = np.array(SPHERE["center"])
    worst = 0.0
    for _ in range(N_STATES):
        q, dq = random_state(model, rng)
        r = rows_at(con, model, q, dq)
        snap = model.update(q, dq)
        p, v = snap.frame("tcp").p.copy(), snap.frame("tcp").v[:3].copy()
        rho = float(np.linalg.norm(center - p))
        u = (center - p) / rho
        v_perp = v - u * (u @ v)
        curvature = -float(v_perp @ v_perp) / rho
        exact = fd_dJdq(con, model, q, dq)[0]
        assert r.dJdq[0] + curvature == pytest.approx(exact, abs=2e-5 * (1 + abs(exact)))
        assert r.dJdq[0] >= exact - 1e-6  # never under-estimates the approach acceleration
        worst = max(worst, abs(r.dJdq[0] + curvature - exact))
    print(f"\npoint/sphere: max |J̇q̇ + curvature - fd| {worst:.2e}")
