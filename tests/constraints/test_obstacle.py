"""Obstacle avoidance rows (eq. 4.14-4.19) and the analytic critical-point source."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest
from constraint_helpers import DT, random_state, rows_at
from pydantic import TypeAdapter

from service.constraints.analytic_obstacles import _segment_box_nearest, box_signed_distance
from service.constraints.critical_point import CriticalPoint, CriticalPointSource
from service.constraints.factory import ConstraintConfig, build_constraint
from service.constraints.obstacle import ObstacleConstraint
from service.constraints.shaping import make_limits
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray, ModelSnapshot

ADAPTER: TypeAdapter[ConstraintConfig] = TypeAdapter(ConstraintConfig)


def obstacle(
    model: RobotModel, bodies: list[dict[str, Any]], obstacles: list[dict[str, Any]], **kw: Any
) -> ObstacleConstraint:
    cfg: dict[str, Any] = {
        "kind": "obstacle", "safe_distance": 0.05, "approach_velocity_max": 0.5, "braking": 2.0,
        "geometry": {"bodies": bodies, "obstacles": obstacles},
    }
    cfg.update(kw)
    con = build_constraint(ADAPTER.validate_python(cfg), model)
    assert isinstance(con, ObstacleConstraint)
    return con


TCP = {"kind": "sphere", "name": "tcp", "frame": "tcp"}


def test_point_sphere_distance_and_critical_points_are_analytic(model: RobotModel) -> None:
    center = np.array([0.4, 0.3, 0.6])
    ball = {"kind": "sphere", "name": "ball", "center": center.tolist(), "radius": 0.1}
    con = obstacle(model, [TCP], [ball])
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, dq = random_state(model, rng)
        r = rows_at(con, model, q, dq)
        snap = model.update(q, dq)
        p = snap.frame("tcp").p
        d = np.linalg.norm(center - p) - 0.1
        assert r.c[0] == pytest.approx(-d, abs=1e-12)
        u = (center - p) / np.linalg.norm(center - p)
        np.testing.assert_allclose(con.direction[0], u, atol=1e-12)
        np.testing.assert_allclose(r.J[0], u @ snap.frame("tcp").J[:3], atol=1e-12)  # eq. 4.15
        assert r.lo[0] == -math.inf  # the robot may always move away


def test_sphere_body_subtracts_both_radii_and_penetration_keeps_the_direction(model: RobotModel) -> None:
    q = np.zeros(7)
    snap = model.update(q, q)
    p = snap.frame("tcp").p.copy()
    for gap in (0.3, 0.02, -0.05):  # apart, close, penetrating
        center = p + np.array([0.0, 0.0, 0.1 + 0.05 + gap])
        con = obstacle(model, [{**TCP, "radius": 0.05}],
                       [{"kind": "sphere", "name": "b", "center": center.tolist(), "radius": 0.1}])
        r = rows_at(con, model, q, q)
        assert r.c[0] == pytest.approx(-gap, abs=1e-12)
        np.testing.assert_allclose(con.direction[0], [0.0, 0.0, 1.0], atol=1e-12)


def test_box_distances(model: RobotModel) -> None:
    q = np.zeros(7)
    p = model.update(q, q).frame("tcp").p.copy()  # (0, 0, 1.306)
    # a slab under the tcp: distance to its top face
    slab = {"kind": "box", "name": "slab", "center": [0.0, 0.0, p[2] - 0.3], "size": [1.0, 1.0, 0.2]}
    con = obstacle(model, [TCP], [slab])
    r = rows_at(con, model, q, q)
    assert r.c[0] == pytest.approx(-(0.3 - 0.1), abs=1e-12)
    np.testing.assert_allclose(con.direction[0], [0.0, 0.0, -1.0], atol=1e-12)
    # the tcp inside a box: negative distance to the nearest face
    inside = {"kind": "box", "name": "in", "center": (p + np.array([0.0, 0.07, 0.0])).tolist(),
              "size": [0.4, 0.2, 0.4]}
    con = obstacle(model, [TCP], [inside])
    r = rows_at(con, model, q, q)
    assert r.c[0] == pytest.approx(0.03, abs=1e-12)  # d = -0.03: 3 cm inside (face at y = -0.03)
    np.testing.assert_allclose(con.direction[0], [0.0, 1.0, 0.0], atol=1e-12)  # into the box
    # a rotated box at a corner: analytic point-box distance in box coordinates
    rot = {"kind": "box", "name": "rot", "center": [0.3, 0.2, 1.0], "size": [0.2, 0.3, 0.1],
           "rpy": {"deg": [0, 0, 40]}}
    con = obstacle(model, [TCP], [rot])
    r = rows_at(con, model, q, q)
    c, yaw = np.array([0.3, 0.2, 1.0]), math.radians(40)
    R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    pl = R.T @ (p - c)
    assert r.c[0] == pytest.approx(-box_signed_distance(pl[0], pl[1], pl[2], 0.1, 0.15, 0.05), abs=1e-12)


def test_segment_box_nearest_matches_dense_sampling() -> None:
    rng = np.random.default_rng(1)
    h = np.array([0.2, 0.1, 0.3])
    kinds = set()
    for _ in range(60):
        a, b = rng.uniform(-0.6, 0.6, 3), rng.uniform(-0.6, 0.6, 3)
        s = _segment_box_nearest(a, b, h)
        def sd(x: FloatArray) -> float:
            return box_signed_distance(x[0], x[1], x[2], h[0], h[1], h[2])

        best = sd(s)
        ts = np.linspace(0, 1, 2001)
        vals = [sd(a + t * (b - a)) for t in ts]
        k = int(np.argmin(vals))
        fine = np.linspace(ts[max(k - 1, 0)], ts[min(k + 1, 2000)], 2001)  # refine around the best sample
        dense = min(min(vals), *(sd(a + t * (b - a)) for t in fine))
        assert best <= dense + 1e-12
        assert best >= dense - 1e-6 * (1 + np.linalg.norm(b - a))
        kinds.add(best < 0.0)
    assert kinds == {True, False}  # both apart and penetrating segments were checked


def test_capsule_parallel_to_a_face(model: RobotModel) -> None:
    q = np.zeros(7)
    model.track_frame("iiwa_link_4")
    snap = model.update(q, q)
    f = snap.frame("iiwa_link_4")
    cap = {"kind": "capsule", "name": "arm", "frame": "iiwa_link_4", "a": [0, 0, 0], "b": [0, 0, 0.2],
           "radius": 0.05}
    a_w, b_w = f.p + f.R @ [0, 0, 0], f.p + f.R @ [0, 0, 0.2]
    # a wall at +x, parallel to the (vertical) segment
    x = max(a_w[0], b_w[0]) + 0.25
    wall = {"kind": "box", "name": "wall", "center": [x + 0.05, 0.0, 0.9], "size": [0.1, 2.0, 2.0]}
    con = obstacle(model, [cap], [wall])
    r = rows_at(con, model, q, q)
    assert r.c[0] == pytest.approx(-(0.25 - 0.05), abs=1e-9)


def test_moving_obstacle_velocity_enters_dc(model: RobotModel) -> None:
    """ċ = J_c q̇ - u_cᵀ ẋ_o (eq. 4.19), checked by differences in time of the true distance."""
    v_obs = np.array([-0.3, 0.2, 0.1])
    ball = {"kind": "sphere", "name": "ball", "center": [0.5, 0.2, 0.7], "radius": 0.1,
            "velocity": v_obs.tolist()}
    con = obstacle(model, [TCP], [ball])
    rng = np.random.default_rng(2)
    for _ in range(4):
        q, dq = random_state(model, rng)
        t, h = 0.4, 1e-6
        r = rows_at(con, model, q, dq, t)
        u = con.direction[0].copy()
        c_plus = rows_at(con, model, q + h * dq, dq, t + h).c
        fd = (c_plus - rows_at(con, model, q - h * dq, dq, t - h).c) / (2 * h)
        assert r.dc[0] == pytest.approx(fd[0], abs=1e-7)
        assert r.dc[0] == pytest.approx(r.J[0] @ dq - u @ v_obs, abs=1e-12)
        assert abs(u @ v_obs) > 1e-3  # the obstacle velocity matters here


def test_far_pairs_are_inactive_and_close_pairs_brake(model: RobotModel) -> None:
    q = np.zeros(7)
    p = model.update(q, q).frame("tcp").p.copy()
    x = np.array([1.0, 0.0, 0.0])
    far = {"kind": "sphere", "name": "far", "center": (p + 2.0 * x).tolist(), "radius": 0.1}
    near = {"kind": "sphere", "name": "near", "center": (p + 0.2 * x).tolist(), "radius": 0.1}
    inside = {"kind": "sphere", "name": "inside", "center": (p + 0.13 * x).tolist(), "radius": 0.1}
    con = obstacle(model, [TCP], [far, near, inside])
    assert con.dim == 3 and con.pairs == ("tcp/far", "tcp/near", "tcp/inside")
    dq = np.zeros(7)
    r = rows_at(con, model, q, dq)
    assert r.lo.tolist() == [-math.inf] * 3
    assert r.hi[0] == math.inf  # beyond the activation distance
    assert math.isfinite(r.hi[1]) and r.hi[1] > 0.0  # 5 cm of margin, at rest
    assert -2.0 <= r.hi[2] < 0.0  # 3 cm, closer than d_s = 5 cm: bounded return
    assert r.c[2] == pytest.approx(-0.03, abs=1e-12)


class _Fixed(CriticalPointSource):
    def __init__(self, points: Sequence[CriticalPoint | None]) -> None:
        self.points = list(points)

    @property
    def pairs(self) -> tuple[str, ...]:
        return tuple(f"p{i}" for i in range(len(self.points)))

    @property
    def frames(self) -> tuple[str, ...]:
        return ("tcp",)

    def critical_points(self, snap: ModelSnapshot) -> list[CriticalPoint | None]:
        return self.points


def test_missing_and_stale_critical_points(model: RobotModel) -> None:
    q, dq = np.zeros(7), np.full(7, 0.2)
    snap = model.update(q, dq, t=1.0)
    p = snap.frame("tcp").p.copy()
    v_o = np.array([0.0, 0.0, -0.4])
    fresh = CriticalPoint("tcp", p, p + np.array([0.0, 0.0, 0.3]), v_o, 0.3, 1.0)
    stale = fresh._replace(timestamp=0.9)
    src = _Fixed([fresh, stale, None])
    con = ObstacleConstraint(7, src, make_limits(3, c_max=-0.05, v_max=0.5, a_min=-2.0, activation=1.0))
    r = con.compute(snap, DT)
    v_p = np.linalg.norm(snap.frame("tcp").v[:3])
    assert r.c[0] == pytest.approx(-0.3)
    assert r.c[1] == pytest.approx(-(0.3 - (0.4 + v_p) * 0.1))  # shrunk by the possible closing
    assert con.stale.tolist() == [False, True, False]
    assert con.missing.tolist() == [False, False, True]
    assert r.c[2] == -math.inf and r.ddc_min[2] == -math.inf and r.ddc_max[2] == math.inf
    assert (r.J[2] == 0).all()
    np.testing.assert_allclose(r.dc[0], r.J[0] @ dq - v_o[2])


def test_non_finite_critical_point_stops(model: RobotModel) -> None:
    from service.errors import SafetyStop

    q = np.zeros(7)
    snap = model.update(q, q)
    bad = CriticalPoint("tcp", np.zeros(3), np.array([0.0, 0.0, math.nan]), np.zeros(3), 0.3, 0.0)
    con = ObstacleConstraint(7, _Fixed([bad]), make_limits(1, c_max=-0.05, a_min=-1.0))
    with pytest.raises(SafetyStop, match="non-finite"):
        con.compute(snap, DT)


def _bus_rows(model: RobotModel, rng: np.random.Generator, frames: list[str], t_data: float) -> np.ndarray:
    """A critical-point table (bus layout) at the model's current snapshot: robot points near the
    row frames, obstacle points 2-30 cm away; one row missing, one touching (robot point = obstacle
    point), one penetrating (negative distance), one older than the others."""
    snap = model.snapshot
    m = len(frames)
    rows = np.zeros((m, 12))
    for i, f in enumerate(frames):
        p_r = snap.frame(f).p + rng.normal(0.0, 0.05, 3)
        d = rng.uniform(0.02, 0.3)
        p_o = p_r + d * rng.normal(size=3) / np.linalg.norm(rng.normal(size=3) + 1e-9)
        rows[i] = [1.0, np.linalg.norm(p_o - p_r), t_data, *p_r, *p_o, *rng.normal(0.0, 0.3, 3)]
    rows[1, 0] = 0.0  # missing
    rows[2, 6:9] = rows[2, 3:6]  # touching
    rows[2, 1] = 0.0
    rows[3, 1] = -rows[3, 1]  # penetrating
    rows[4, 2] = t_data - 0.004  # older than the others
    return rows


def _batched_and_per_row(model: RobotModel) -> tuple[list[str], list[tuple[ObstacleConstraint, Any]]]:
    """24 bus rows on robot 1's link frames; two constraints on them, batched and per row."""
    from service.constraints.bus_source import BusCriticalPointSource

    frames = ["iiwa_link_3", "iiwa_link_4", "iiwa_link_5", "iiwa_link_6", "iiwa_link_7", "tcp"] * 4
    for f in frames:
        model.track_frame(f)
    pairs = [f"p{i}" for i in range(len(frames))]
    limits = make_limits(len(frames), c_max=-0.04, v_max=0.4, a_min=-2.0, activation=0.5)
    cons: list[tuple[ObstacleConstraint, Any]] = []
    for batched in (True, False):
        src = BusCriticalPointSource(pairs, frames)
        con = ObstacleConstraint(7, src, limits, max_age=0.005, brake_after=0.1)
        con.batched = batched
        cons.append((con, src))
    return frames, cons


def test_batched_hold_and_stop_equal_the_per_row_path(
    model: RobotModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Old data: the held rows evaluated at once equal `_hold_row` row by row, including a row
    that gets its first point while the data is old, and the stop that follows."""
    rng = np.random.default_rng(11)
    frames, cons = _batched_and_per_row(model)

    def refuse(*_: Any) -> None:
        raise AssertionError("the batched constraint took the per-row hold")

    monkeypatch.setattr(cons[0][0], "_hold_row", refuse)
    rows = np.zeros((len(frames), 12))
    t = 0.5
    # (time, feed a new table with its state time, expect hold, expect stop)
    plan: list[tuple[float, float | None, bool, bool]] = [(0.5 + k * DT, 0.5 + k * DT, False, False)
                                                          for k in range(3)]
    t_last = plan[-1][0]
    plan += [(t_last + 0.006 + j * DT, None, True, False) for j in range(4)]
    plan += [(t_last + 0.012, t_last, True, False)]  # row 5 appears, in an old table
    plan += [(t_last + 0.2, None, True, True)]
    for k, (t, t_feed, hold, stop) in enumerate(plan):
        q, dq = random_state(model, rng)
        if t_feed is not None:
            model.update(q, dq, t)
            rows = _bus_rows(model, rng, frames, t_feed)
            rows[5, 0] = 0.0 if t_feed == t else 1.0  # missing while fresh, then there
        got = []
        for con, src in cons:
            if t_feed is not None:
                src.feed(rows, seq=k, t_state=t_feed)
            r = rows_at(con, model, q, dq, t)
            assert con.conservative == hold and con.stopping == stop, (k, con.batched)
            got.append((r, con.direction.copy(), con.stale.copy(), con.missing.copy()))
        (a, ua, sa, ma), (b, ub, sb, mb) = got
        for name, x, y in zip(a._fields, a, b, strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12, err_msg=f"{name}, cycle {k}")
        np.testing.assert_allclose(ua, ub, rtol=1e-12, atol=1e-15)
        assert (sa == sb).all() and (ma == mb).all(), k
        if hold and not stop:
            assert sa[~ma].all() and not ma[5] if t_feed is not None else ma[5] and ma[1], k
            # held: on or past the limit, approach speed J q̇ without the obstacle's velocity
            # (row 5, new in the old table, has no direction to hold: the fresh formula, clamped)
            m = len(frames)
            held = ~ma[:m]
            held[5] = False
            assert (a.c[:m][~ma] >= -0.04 - 1e-12).all(), k
            np.testing.assert_allclose(a.dc[:m][held], (a.J[:m] @ dq)[held], atol=1e-12)


def test_batched_bus_rows_equal_the_per_row_path_and_finite_differences(model: RobotModel) -> None:
    rng = np.random.default_rng(7)
    frames, cons = _batched_and_per_row(model)
    for k in range(20):
        q, dq = random_state(model, rng)
        t = 0.5 + k * DT
        model.update(q, dq, t)
        rows = _bus_rows(model, rng, frames, t)
        if k == 19:  # nothing in range
            rows[:, 0] = 0.0
        got = []
        for con, src in cons:
            src.feed(rows, seq=k, t_state=t)
            rows_now = rows_at(con, model, q, dq, t)
            got.append((rows_now, con.direction.copy(), con.stale.copy(), con.missing.copy()))
        (a, ua, sa, ma), (b, ub, sb, mb) = got
        for name, x, y in zip(a._fields, a, b, strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(ua, ub, rtol=1e-12, atol=1e-15)
        assert (sa == sb).all() and (ma == mb).all()
        assert ma.all() if k == 19 else (ma[1] and sa[4] and not ma[0])
    # the batched rows' J and J̇ q̇ against finite differences of the robot points along the
    # direction (points fixed on their frames, the direction and the obstacle points held)
    con, src = cons[0]
    q, dq = random_state(model, rng)
    snap = model.update(q, dq, 1.0)
    rows = _bus_rows(model, rng, frames, 1.0)
    src.feed(rows, seq=99, t_state=1.0)
    r = rows_at(con, model, q, dq, 1.0)
    local = [(f, snap.frame(f).R.T @ (rows[i, 3:6] - snap.frame(f).p)) for i, f in enumerate(frames)]
    u = con.direction.copy()

    def approach(qq: np.ndarray) -> np.ndarray:
        s = model.update(qq, np.zeros(7), 1.0)
        return np.array([u[i] @ (s.frame(f).R @ x + s.frame(f).p) for i, (f, x) in enumerate(local)])

    h = 1e-6
    J_fd = np.column_stack([(approach(q + h * e) - approach(q - h * e)) / (2 * h) for e in np.eye(7)])
    ok = ~con.missing
    ok[2] = False  # the touching row's point lies on the obstacle: checked by the per-row test above
    np.testing.assert_allclose(r.J[:len(frames)][ok], J_fd[ok], atol=1e-7)

    def point_speed(qq: np.ndarray) -> np.ndarray:  # u · ṗ of every point at (qq, q̇)
        s = model.update(qq, dq, 1.0)
        out = []
        for i, (f, x) in enumerate(local):
            fr = s.frame(f)
            out.append(u[i] @ (fr.v[:3] + np.cross(fr.v[3:], fr.R @ x)))
        return np.array(out)

    drift_fd = (point_speed(q + h * dq) - point_speed(q - h * dq)) / (2 * h)
    np.testing.assert_allclose(r.dJdq[:len(frames)][ok], drift_fd[ok], atol=1e-6)
