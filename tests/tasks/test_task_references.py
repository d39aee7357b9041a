"""Reference kinematics, waypoint switching and speed-limited goal reaching."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError

from service.errors import ConfigError
from service.model.robot_model import RobotModel
from service.references import (
    CircleReference,
    ReferenceConfig,
    WaypointReference,
    build_reference,
    speed_scale,
)
from service.references.plane import plane_basis
from service.tasks.cartesian_position import CartesianPositionTask
from service.tasks.factory import TaskConfig, build_task

REF: TypeAdapter[ReferenceConfig] = TypeAdapter(ReferenceConfig)
TASK: TypeAdapter[TaskConfig] = TypeAdapter(TaskConfig)


def _circle(**kw: object) -> CircleReference:
    ref = build_reference(REF.validate_python({"kind": "circle", **kw}), 3)
    assert isinstance(ref, CircleReference)
    return ref


@pytest.mark.parametrize(
    "kw",
    [
        {"radius": 0.35, "plane": "yz", "angular_speed": 0.314, "centre": [0.5, 0.0, 0.6]},
        {"radius": 0.2, "normal": [1, 1, 2], "angular_speed": -2.51, "phase": {"deg": 30}},
        {"radius": 0.1, "plane": "zx", "angular_speed": 3.0, "ramp_time": 0.8, "start_delay": 0.2},
    ],
)
def test_circle_derivatives_equal_finite_differences(kw: dict[str, object]) -> None:
    ref = _circle(**kw)
    x0 = np.array([0.4, -0.1, 0.5])
    ref.reset(1.0, x0)
    if "centre" not in kw:
        np.testing.assert_allclose(ref.x, x0, atol=1e-15)  # starts where the robot is
    h = 1e-5
    worst_v = worst_a = 0.0
    # avoid the instants where the motion starts or the ramp ends (kinks of ẋ or ẍ by design)
    for t in 1.0123 + 0.0811 * np.arange(37):
        ref.update(t + h, x0)
        xp, vp = ref.x.copy(), ref.dx.copy()
        ref.update(t - h, x0)
        xm, vm = ref.x.copy(), ref.dx.copy()
        ref.update(t, x0)
        assert math.isclose(np.linalg.norm(ref.x - ref.centre), ref.radius, rel_tol=1e-12)
        assert abs(float(ref.dx @ np.cross(ref.u, ref.w))) < 1e-12  # stays in the plane
        worst_v = max(worst_v, float(np.abs((xp - xm) / (2 * h) - ref.dx).max()))
        worst_a = max(worst_a, float(np.abs((vp - vm) / (2 * h) - ref.ddx).max()))
    print(f"circle {kw}: |ẋ - FD| = {worst_v:.2e}, |ẍ - FD| = {worst_a:.2e}")
    assert worst_v < 1e-8
    assert worst_a < 1e-6
    # Steady state: speed r|ω|, centripetal acceleration r ω².
    ref.update(50.0, x0)
    omega = float(kw["angular_speed"])  # type: ignore[arg-type]
    assert math.isclose(np.linalg.norm(ref.dx), ref.radius * abs(omega), rel_tol=1e-12)
    assert math.isclose(np.linalg.norm(ref.ddx), ref.radius * omega**2, rel_tol=1e-12)


def test_plane_basis_and_config_errors() -> None:
    u, w = plane_basis("yz", None)
    np.testing.assert_array_equal(np.cross(u, w), [1.0, 0.0, 0.0])
    u, w = plane_basis(None, [0.0, 0.0, -2.0])
    np.testing.assert_allclose(np.cross(u, w), [0.0, 0.0, -1.0])
    assert abs(float(u @ w)) < 1e-15
    with pytest.raises(ValidationError, match="exactly one"):
        REF.validate_python({"kind": "circle", "radius": 0.1, "angular_speed": 1.0})
    with pytest.raises(ValidationError, match="greater than 0"):
        REF.validate_python({"kind": "circle", "radius": 0, "plane": "xy", "angular_speed": 1})
    with pytest.raises(ConfigError, match="3-dimensional"):
        build_reference(
            REF.validate_python(
                {"kind": "circle", "radius": 0.1, "plane": "xy", "angular_speed": 1.0}
            ),
            2,
        )


def test_waypoints_switch_only_within_tolerance() -> None:
    pts = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.1, 0.0], [0.0, 0.1, 0.05]]
    tol = 0.002
    cfg = REF.validate_python({"kind": "waypoints", "points": pts, "tolerance": tol})
    ref = build_reference(cfg, 3, [0, 1])  # the task controls x, y only: z is ignored
    assert isinstance(ref, WaypointReference)
    x = np.array([-0.05, 0.02, 0.3])
    ref.reset(0.0, x)
    visited = [ref.index]
    for _ in range(2000):
        prev_target = ref.x.copy()
        prev_index = ref.index
        # move 1 mm per step straight towards the target in x-y
        d = ref.x[:2] - x[:2]
        x[:2] += d * min(1.0, 0.001 / max(float(np.linalg.norm(d)), 1e-12))
        ref.update(0.0, x)
        if ref.index != prev_index:
            assert np.linalg.norm(x[:2] - prev_target[:2]) <= tol
            visited.append(ref.index)
    assert visited == [0, 1, 2, 3]
    assert ref.switches == 3
    np.testing.assert_array_equal(ref.x, pts[-1])  # stays at the last point
    np.testing.assert_array_equal(ref.dx, 0.0)
    # not switching while outside the tolerance
    ref.reset(0.0, np.array([0.0, 0.0, 0.0]))
    assert ref.index == 1
    ref.update(0.0, np.array([0.1 - 1.01 * tol, 0.0, 0.0]))
    assert ref.index == 1


def test_polygon_and_relative_paths() -> None:
    cfg = REF.validate_python(
        {
            "kind": "polygon",
            "radius": 0.3,
            "sides": 8,
            "plane": "yz",
            "centre": [0.55, -0.05, 0.22],
            "through_centre": True,
            "max_speed": 0.85,
        }
    )
    ref = build_reference(cfg, 3)
    assert isinstance(ref, WaypointReference)
    c = np.array([0.55, -0.05, 0.22])
    assert ref.points.shape == (17, 3)
    np.testing.assert_allclose(ref.points[0::2], np.tile(c, (9, 1)))
    np.testing.assert_allclose(np.linalg.norm(ref.points[1::2] - c, axis=1), 0.3)
    np.testing.assert_allclose(ref.points[1::2, 0], 0.55)
    assert ref.max_speed == 0.85
    rel = build_reference(
        REF.validate_python(
            {"kind": "waypoints", "points": [[0, 0, 0.1], [0.1, 0, 0.1]], "relative": True}
        ),
        3,
    )
    rel.reset(0.0, np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(rel.x, [1.0, 2.0, 3.1])


def test_speed_scale() -> None:
    assert speed_scale(np.array([0.3, 0.4]), 1.0) == 1.0
    assert math.isclose(speed_scale(np.array([3.0, 4.0]), 1.0), 0.2)
    assert speed_scale(np.array([3.0, 4.0]), math.inf) == 1.0


def _simulate(
    model: RobotModel, task: CartesianPositionTask, q: np.ndarray, T: float, dt: float = 1e-3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Single OSC task on a perfect model: q̈ = M⁻¹Jᵀ Λ (ẍ_cmd - J̇q̇), semi-implicit Euler."""
    dq = np.zeros(7)
    task.reset(model.update(q, dq), 0.0)
    speeds, commanded, errors = [], [], []
    for i in range(round(T / dt)):
        snap = model.update(q, dq, t=i * dt)
        terms = task.compute(snap, i * dt)
        J = terms.J
        Mi = snap.M_inv
        Lam = np.linalg.inv(J @ Mi @ J.T)
        ddq = Mi @ J.T @ Lam @ (terms.ddx - terms.dJdq)
        speeds.append(np.linalg.norm(snap.frame(task.frame).v[:3]))
        commanded.append(np.linalg.norm(task.speed_factor * task.K0 / terms.damping * terms.error))
        errors.append(np.linalg.norm(task.reference.x - snap.frame(task.frame).p))
        dq = dq + dt * ddq
        q = q + dt * dq
    return np.array(speeds), np.array(commanded), np.array(errors)


Q0 = np.radians([50.0, 80.0, -90.0, -97.0, 0.0, 100.0, 0.0])  # thesis ch. 4.6.1 start


def test_speed_limited_goal_respects_the_limit_and_converges(model: RobotModel) -> None:
    s_max = 0.2
    cfg = TASK.validate_python(
        {
            "kind": "cartesian_position",
            "stiffness": 100.0,
            "reference": {"kind": "goal", "offset": [0.0, -0.15, 0.25], "max_speed": s_max},
        }
    )
    task = build_task(cfg, model)
    assert isinstance(task, CartesianPositionTask)
    speeds, commanded, errors = _simulate(model, task, Q0.copy(), T=3.0)
    print(
        f"goal: max commanded speed {commanded.max():.6f}, max tcp speed {speeds.max():.6f} "
        f"(limit {s_max}), final error {errors[-1]:.2e} m"
    )
    assert commanded.max() <= s_max * (1 + 1e-12)
    assert speeds.max() <= s_max * 1.01
    assert speeds.max() > 0.95 * s_max  # the limit was active
    assert errors[-1] < 1e-3
    # without the limit the same goal is approached much faster than s_max
    free = build_task(
        TASK.validate_python(
            {
                "kind": "cartesian_position",
                "stiffness": 100.0,
                "reference": {"kind": "goal", "offset": [0.0, -0.15, 0.25]},
            }
        ),
        model,
    )
    assert isinstance(free, CartesianPositionTask)
    assert _simulate(model, free, Q0.copy(), T=0.5)[0].max() > 3 * s_max


def test_speed_along_path_keeps_the_speed(model: RobotModel) -> None:
    s_max = 0.15
    base = {
        "kind": "waypoints",
        "points": [[0.0, -0.1, 0.0], [0.0, -0.1, 0.1], [0.0, 0.0, 0.1]],
        "relative": True,
        "tolerance": 0.01,
        "max_speed": s_max,
    }
    results = {}
    for along in (False, True):
        task = build_task(
            TASK.validate_python(
                {
                    "kind": "cartesian_position",
                    "stiffness": 100.0,
                    "reference": {**base, "speed_along_path": along},
                }
            ),
            model,
        )
        assert isinstance(task, CartesianPositionTask)
        speeds, commanded, errors = _simulate(model, task, Q0.copy(), T=4.0)
        ref = task.reference
        assert isinstance(ref, WaypointReference)
        assert ref.index == 2
        assert commanded.max() <= s_max * (1 + 1e-12)
        assert errors[-1] < 2e-3
        results[along] = speeds
    # Speed at the switch instants (error ≈ tolerance): eq. 5.10-5.11 keeps it near s_max.
    def first_dip(speeds: np.ndarray) -> float:
        start = int(np.argmax(speeds > 0.9 * s_max))
        return float(speeds[start : start + 1500].min())

    dip_plain, dip_path = first_dip(results[False]), first_dip(results[True])
    print(f"path: min speed through waypoints {dip_plain:.3f} (goal by goal) vs {dip_path:.3f}")
    # Goal by goal the speed falls to about D⁻¹K·tolerance = 0.05 m/s before the switch; along the
    # path only the 90° turn (first-order velocity lag: ~s_max/√2) slows it.
    assert dip_plain < 0.5 * s_max
    assert dip_path > 0.65 * s_max


def test_iwis_speed_limited_goal(model: RobotModel) -> None:
    """IWIS: stiffness reported as v²K keeps ξ and bounds the equilibrium speed by s_max."""
    from service.tasks.impedance import double_diagonalization_damping

    s_max = 0.2
    task = build_task(
        TASK.validate_python(
            {
                "kind": "cartesian_position",
                "impedance": "iwis",
                "stiffness": 1500.0,
                "damping_ratio": 1.0,
                "reference": {"kind": "goal", "offset": [0.1, -0.15, 0.2], "max_speed": s_max},
            }
        ),
        model,
    )
    assert isinstance(task, CartesianPositionTask)
    q, dq, dt = Q0.copy(), np.zeros(7), 1e-3
    task.reset(model.update(q, dq), 0.0)
    speeds, errors, factors, equilibrium = [], [], [], []
    for i in range(3000):
        snap = model.update(q, dq, t=i * dt)
        terms = task.compute(snap, i * dt)
        J = terms.J
        Lam: np.ndarray = np.linalg.inv(J @ snap.M_inv @ J.T)
        D = double_diagonalization_damping(Lam, terms.stiffness, terms.damping)
        f = Lam @ (terms.ddx - terms.dJdq) + terms.stiffness * terms.error + D @ terms.derror
        ddq = snap.M_inv @ (J.T @ f)  # τ = Jᵀ f + ν + g on a perfect model
        speeds.append(np.linalg.norm(snap.frame("tcp").v[:3]))
        errors.append(np.linalg.norm(terms.error))
        factors.append(task.speed_factor)
        # the velocity at which the damper balances the (scaled) spring: D(σK)⁻¹ σK e
        equilibrium.append(np.linalg.norm(np.linalg.solve(D, terms.stiffness * terms.error)))
        dq = dq + dt * ddq
        q = q + dt * dq
    print(
        f"IWIS goal: max equilibrium speed {max(equilibrium):.6f}, max tcp speed "
        f"{max(speeds):.4f} (limit {s_max}), min v {min(factors):.3f}, "
        f"final error {errors[-1]:.2e} m"
    )
    assert max(equilibrium) <= s_max * (1 + 1e-9)
    assert max(speeds) <= s_max * 1.02  # Λ couples the axes: the lag may overshoot slightly
    assert min(factors) < 0.5
    assert errors[-1] < 1e-3


def test_orientation_speed_limit(model: RobotModel) -> None:
    s_max = 0.5  # rad/s
    task = build_task(
        TASK.validate_python(
            {
                "kind": "orientation",
                "stiffness": 400.0,
                "rpy": {"deg": [180.0, 0.0, 90.0]},
                "max_speed": s_max,
            }
        ),
        model,
    )
    q, dq, dt = Q0.copy(), np.zeros(7), 1e-3
    task.reset(model.update(q, dq), 0.0)
    omegas, errs = [], []
    for i in range(4000):
        snap = model.update(q, dq, t=i * dt)
        terms = task.compute(snap, i * dt)
        J = terms.J
        Lam = np.linalg.inv(J @ snap.M_inv @ J.T)
        ddq = snap.M_inv @ J.T @ Lam @ (terms.ddx - terms.dJdq)
        omegas.append(np.linalg.norm(snap.frame("tcp").v[3:]))
        errs.append(np.linalg.norm(terms.error))
        dq = dq + dt * ddq
        q = q + dt * dq
    print(
        f"orientation: initial error {errs[0]:.3f} rad, max |ω| {max(omegas):.4f} rad/s, "
        f"final error {errs[-1]:.2e} rad"
    )
    assert errs[0] > 1.0
    assert max(omegas) <= s_max * 1.01
    assert errs[-1] < 1e-3
