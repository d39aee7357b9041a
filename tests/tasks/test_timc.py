"""TIMC task (thesis ch. 5.1): mode logic, S(r), waypoint switching, path length, energy bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from task_helpers import random_state

from service.errors import ConfigError
from service.model.robot_model import RobotModel
from service.model.snapshot import FrameState
from service.tasks.factory import build_task
from service.tasks.timc import (
    TimcMode,
    TimcTask,
    TimcTaskConfig,
    mode_of,
    scaled_spring,
    transition_speed,
)
from service.tasks.timc_path import TimcPath

R_I, R_E, S_INT, S_TR = 0.02, 0.03, 0.048, 0.08


class _Snap:
    """Minimal snapshot with one frame (point mass kinematics: J = I on the position rows)."""

    def __init__(self, p: np.ndarray, v: np.ndarray, R: np.ndarray | None = None) -> None:
        J = np.zeros((6, 6))
        J[:, :] = np.eye(6)
        self.fs = FrameState("tcp", np.eye(3) if R is None else R, p, J, np.zeros(6),
                             np.concatenate([v, np.zeros(3)]))

    def frame(self, name: str) -> FrameState:
        return self.fs


def _task(points: np.ndarray, **kw: object) -> TimcTask:
    cfg = TimcTaskConfig.model_validate(
        {"kind": "timc", "path": {"kind": "points", "points": points.tolist()}, **kw}
    )
    return TimcTask(6, TimcPath(points), cfg)


def test_transition_speed_continuous_and_smooth_at_radii() -> None:
    assert transition_speed(R_I, R_I, R_E, S_INT, S_TR) == pytest.approx(S_TR, abs=1e-15)
    assert transition_speed(R_E, R_I, R_E, S_INT, S_TR) == pytest.approx(S_INT, abs=1e-15)
    h = 1e-7
    for r0 in (R_I, R_E):
        lo = transition_speed(r0 - h, R_I, R_E, S_INT, S_TR)
        hi = transition_speed(r0 + h, R_I, R_E, S_INT, S_TR)
        assert abs(hi - lo) < 1e-9  # continuous, and the slope vanishes (C¹)
        assert abs(hi - lo) / (2 * h) < 1e-3
    # monotone between the radii, midpoint is the mean speed
    rs = np.linspace(R_I, R_E, 101)
    s = np.array([transition_speed(r, R_I, R_E, S_INT, S_TR) for r in rs])
    assert np.all(np.diff(s) <= 1e-15)
    assert s[50] == pytest.approx(0.5 * (S_INT + S_TR))
    # the printed eq. 5.9 ("s_int + s_tr") would give s_tr + (s_int + s_tr) = 0.208 at r_e
    assert transition_speed(0.5, R_I, R_E, S_INT, S_TR) == S_INT
    assert transition_speed(0.0, R_I, R_E, S_INT, S_TR) == S_TR


def test_mode_logic() -> None:
    assert mode_of(0.0, R_I, R_E) is TimcMode.TRAJECTORY
    assert mode_of(R_I, R_I, R_E) is TimcMode.TRAJECTORY
    assert mode_of(0.025, R_I, R_E) is TimcMode.TRANSITION
    assert mode_of(R_E, R_I, R_E) is TimcMode.INTERACTION
    assert mode_of(1.0, R_I, R_E) is TimcMode.INTERACTION
    with pytest.raises(ValueError, match="r_i must be < r_e"):
        TimcTaskConfig.model_validate({"kind": "timc", "path": {"kind": "points", "points": [[0, 0, 0]]},
                                       "r_i": 0.03, "r_e": 0.02})


def test_scaled_spring_energy_bound() -> None:
    K, D = 400.0, 40.0
    for s_max in (S_INT, S_TR):
        for d in np.geomspace(1e-4, 10.0, 60):
            e = np.array([d, 0.0, 0.0])
            v, ep = scaled_spring(e, K, D, s_max)
            force = v * K * d
            assert force <= D * s_max * (1 + 1e-12)  # bounded spring force
            # E_p = ½ min(K d², D s_max d): quadratic until d = s_max D/K (eq. 5.7), then linear
            assert ep == pytest.approx(0.5 * min(K * d * d, D * s_max * d), rel=1e-12)
            assert ep <= 0.5 * K * d * d + 1e-15
    # 0.5 m pull at s_int: 0.48 J against 50 J for the fixed spring
    _, ep = scaled_spring(np.array([0.5, 0, 0]), K, D, S_INT)
    assert ep == pytest.approx(0.48)


def test_waypoint_switching_and_path_length_term() -> None:
    pts = np.array([[0.0, 0, 0], [0.005, 0, 0], [0.010, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0]])
    task = _task(pts)
    snap = _Snap(np.array([-0.05, 0.0, 0.0]), np.zeros(3))
    task.reset(snap, 0.0)  # type: ignore[arg-type]
    task.compute(snap, 0.0)  # type: ignore[arg-type]
    assert task.index == 0 and task.mode is TimcMode.INTERACTION
    length = 0.01 + 0.09 + 0.1
    assert task.path_length == pytest.approx(0.05 + length)
    assert task.s_max == S_INT
    # desired velocity saturates at s_int towards the active waypoint: ẍ = vK e_l - Dẋ, ẋ = 0
    assert np.linalg.norm(task._terms.ddx[:3]) == pytest.approx(40.0 * S_INT)
    assert task._terms.ddx[0] > 0
    # within r_d of waypoints 0, 1 and 2 at once: all three are passed, the 4th becomes active
    snap = _Snap(np.array([0.004, 0.0, 0.0]), np.zeros(3))
    task.compute(snap, 0.1)  # type: ignore[arg-type]
    assert task.index == 3 and task.switches == 3
    r = 0.096
    assert task.distance == pytest.approx(r)
    assert task.path_length == pytest.approx(r + 0.1)
    # row-wise consistency of the reported terms: ẍ = K e + D ė
    t = task._terms
    np.testing.assert_allclose(t.ddx, t.stiffness * t.error + t.damping * t.derror, atol=1e-12)
    # a waypoint is never skipped: near the last one but far from the 4th, the 4th stays active
    snap = _Snap(np.array([0.1, 0.095, 0.0]), np.zeros(3))
    task.compute(snap, 0.2)  # type: ignore[arg-type]
    assert task.index == 3 and not task.finished
    # last waypoint: the remaining length is 0 and the task finishes inside r_d
    task.compute(_Snap(np.array([0.1, 0.005, 0.0]), np.zeros(3)), 0.3)  # type: ignore[arg-type]
    assert task.index == 4 and task.path_length == pytest.approx(0.095)
    task.compute(snap, 0.4)  # type: ignore[arg-type]
    state = (task.index, task.finished, task.mode, task.path_length)
    assert state[:3] == (4, True, TimcMode.DONE)
    assert state[3] == pytest.approx(0.005)


def test_modes_follow_distance_to_active_waypoint() -> None:
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    task = _task(pts)
    for r, mode, s in ((0.015, TimcMode.TRAJECTORY, S_TR), (0.025, TimcMode.TRANSITION, 0.064),
                       (0.2, TimcMode.INTERACTION, S_INT)):
        snap = _Snap(np.array([0.0, -r, 0.0]), np.zeros(3))
        task.reset(snap, 0.0)  # type: ignore[arg-type]
        task.compute(snap, 0.0)  # type: ignore[arg-type]
        assert task.mode is mode and task.index == 0
        assert task.s_max == pytest.approx(s)
        # saturated: the commanded acceleration at rest is D·s_max (the equilibrium speed is s_max)
        assert np.linalg.norm(task._terms.ddx[:3]) == pytest.approx(40.0 * s)


def _integrate(task: TimcTask, x0: np.ndarray, T: float, dt: float = 1e-3,
               pull: tuple[float, float, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Unit-mass point under the task law (what OSC realises), semi-implicit Euler."""
    x, v = x0.copy(), np.zeros(3)
    snap = _Snap(x, v)
    task.reset(snap, 0.0)  # type: ignore[arg-type]
    out: dict[str, list[float]] = {"speed": [], "mode": [], "smax": [], "ep": [], "r": [], "idx": []}
    xs = []
    for k in range(int(T / dt)):
        t = k * dt
        snap = _Snap(x.copy(), v.copy())
        terms = task.compute(snap, t)  # type: ignore[arg-type]
        a = terms.ddx[:3].copy()
        if pull is not None and pull[0] <= t < pull[1]:
            a += pull[2]
        v += dt * a
        x += dt * v
        xs.append(x.copy())
        out["speed"].append(float(np.linalg.norm(v)))
        out["mode"].append(int(task.mode))
        out["smax"].append(task.s_max)
        out["ep"].append(task.potential_energy)
        out["r"].append(task.distance)
        out["idx"].append(task.index)
    res = {k: np.array(v_) for k, v_ in out.items()}
    res["x"] = np.array(xs)
    return res


def test_point_mass_follows_path_at_mode_speeds() -> None:
    s = np.linspace(0.0, 0.3, 101)
    pts = np.column_stack([s, 0.02 * np.sin(20 * s), np.zeros_like(s)])
    task = _task(pts)
    res = _integrate(task, np.array([-0.08, 0.0, 0.0]), 6.0)
    assert task.finished
    # every waypoint passed within r_d
    d = np.linalg.norm(res["x"][:, None, :] - pts[None], axis=2).min(axis=0)
    assert d.max() < 0.012
    # speed saturates at s_int in interaction, at s_tr in trajectory mode (after settling)
    inter = (res["mode"] == 1) & (np.arange(len(res["mode"])) > 300)
    traj = res["mode"] == 3
    assert np.all(np.abs(res["speed"][inter] - S_INT) < 2e-3)
    assert np.median(res["speed"][traj]) == pytest.approx(S_TR, abs=3e-3)
    assert res["speed"].max() < S_TR * 1.05
    # potential E_p = ½ D s_max l decreases as the path is consumed
    assert res["ep"][500] > res["ep"][3000] > res["ep"][-1]


def test_pull_energy_bounded_and_resumes() -> None:
    pts = np.column_stack([np.linspace(0, 0.3, 61), np.zeros(61), np.zeros(61)])
    pull = (1.0, 2.0, np.array([0.0, 10.0, 0.0]))  # [m/s²] for 1 s: pulled ~0.2 m off the path
    timc = _integrate(_task(pts), np.zeros(3), 12.0, pull=pull)
    off = np.abs(timc["x"][:, 1]).max()
    assert off > 0.1
    assert np.any(timc["mode"][1000:2500] == 1)
    assert timc["idx"][-1] == 60 and timc["mode"][-1] == 0  # resumed and completed
    # spring energy ½ D s_max l: grows at most ½ D s_int per metre pulled (and the mode switch
    # from s_tr to s_int even lowers it here)
    ep_gain = timc["ep"][1000:2500].max() - timc["ep"][1000]
    assert ep_gain <= 0.5 * 40.0 * S_INT * off + 1e-3
    base = _integrate(_task(pts, law="time_indexed"), np.zeros(3), 12.0, pull=pull)
    base_off = np.abs(base["x"][:, 1]).max()
    base_gain = base["ep"][1000:2500].max() - base["ep"][1000]
    # the fixed spring is pulled 4x less far but gains more energy
    assert base_off < 0.25 * off
    assert base_gain > 0.1 and base_gain > 3 * max(ep_gain, 0.0)


def _hand_pull(task: TimcTask, d: float, T: float, dt: float = 1e-3) -> dict[str, np.ndarray]:
    """A hand moves the unit-mass point from rest at 0.1 m/s sideways (+y) to distance ``d``
    from t = 1 s, then lets go; the task law drives it otherwise."""
    x, v = np.zeros(3), np.zeros(3)
    task.reset(_Snap(x, v), 0.0)  # type: ignore[arg-type]
    t1 = 1.0 + d / 0.1
    ep, mode, y = [], [], []
    for k in range(int(T / dt)):
        t = k * dt
        a = task.compute(_Snap(x.copy(), v.copy()), t).ddx[:3].copy()  # type: ignore[arg-type]
        if 1.0 <= t < t1:
            v[:] = (0.0, 0.1, 0.0)
        else:
            v += dt * a
        x += dt * v
        ep.append(task.potential_energy)
        mode.append(int(task.mode))
        y.append(x[1])
    return {"ep": np.array(ep), "mode": np.array(mode), "y": np.array(y)}


def test_pull_energy_does_not_grow_with_pull_distance() -> None:
    """Pulled 0.05, 0.1 and 0.2 m off the path: the scaled spring's energy gain stays below the
    linear bound ½ D s_int d (eq. 5.8); the fixed, time-indexed spring gains more than ½ K d²."""
    pts = np.column_stack([np.linspace(0, 0.3, 61), np.zeros(61), np.zeros(61)])
    gains, base_gains = [], []
    for d in (0.05, 0.1, 0.2):
        t1 = 1.0 + d / 0.1
        win = slice(1000, int((t1 + 0.2) / 1e-3))
        timc = _hand_pull(_task(pts), d, t1 + 7.0)
        base = _hand_pull(_task(pts, law="time_indexed"), d, t1 + 0.2)
        gains.append(float(timc["ep"][win].max() - timc["ep"][1000]))
        base_gains.append(float(base["ep"][win].max() - base["ep"][1000]))
        assert abs(timc["y"][int(t1 / 1e-3) - 1] - d) < 2e-3
        assert np.any(timc["mode"][win] == TimcMode.INTERACTION)  # pulled out of the zone
        assert timc["mode"][-1] == TimcMode.DONE  # resumed and completed
        assert gains[-1] <= 0.5 * 40.0 * S_INT * d + 1e-3  # linear bound of eq. 5.8
        assert base_gains[-1] >= 0.5 * 400.0 * d * d  # at least the fixed spring's ½ K d²
    print("pull distance [m]: 0.05 0.1 0.2 | TIMC E_p gain [J/kg]:", np.round(gains, 4),
          "| time-indexed fixed K:", np.round(base_gains, 3))
    # the baseline grows (quadratically) with the distance, the TIMC gain stays small
    assert base_gains[0] < base_gains[1] < base_gains[2] and base_gains[2] > 3.0 * base_gains[1]
    assert max(gains) < 0.1 * base_gains[0]


def test_held_duration_does_not_matter() -> None:
    pts = np.column_stack([np.linspace(0, 0.2, 41), np.zeros(41), np.zeros(41)])
    finals = []
    for hold in (1.0, 5.0):
        task = _task(pts)
        # the hold cancels the task's acceleration exactly (a stiff hand): x stays still
        x, v = np.zeros(3), np.zeros(3)
        task.reset(_Snap(x, v), 0.0)  # type: ignore[arg-type]
        t_done = None
        ep_max = 0.0
        for k in range(int((hold + 8.0) / 1e-3)):
            t = k * 1e-3
            a = task.compute(_Snap(x.copy(), v.copy()), t).ddx[:3].copy()  # type: ignore[arg-type]
            if 0.5 <= t < 0.5 + hold:
                a = -v / 1e-3
            v += 1e-3 * a
            x += 1e-3 * v
            ep_max = max(ep_max, task.potential_energy)
            if task.finished and t_done is None:
                t_done = t - hold
        finals.append((t_done, ep_max))
    assert finals[0][0] is not None and finals[1][0] is not None
    assert finals[0][0] == pytest.approx(finals[1][0], abs=2e-3)
    assert finals[0][1] == pytest.approx(finals[1][1], rel=1e-9)


def test_on_robot_rows_match_frame_kinematics(model: RobotModel) -> None:
    cfg = TimcTaskConfig.model_validate({
        "kind": "timc", "path": {"kind": "points", "points": [[0.5, 0.1, 0.4], [0.6, 0.1, 0.4]],
                                 "normals": [[0, 0, 1], [0, 0, 1]]},
        "orientation": {"axes": "tool_axis"},
    })
    task = build_task(cfg, model)
    assert task.dim == 5
    rng = np.random.default_rng(4)
    for _ in range(5):
        q, dq = random_state(model, rng)
        snap = model.update(q, dq, 0.0)
        terms = task.compute(snap, 0.0)
        fs = snap.frame("tcp")
        np.testing.assert_allclose(terms.J[:3], fs.J[:3])
        B = fs.R[:, :2]
        np.testing.assert_allclose(terms.J[3:], B.T @ fs.J[3:], atol=1e-12)
        # ė rows = -(B^T ω); J̇q̇ rows: finite difference of B(q)^T J_ang(q) q̇ along q̇
        np.testing.assert_allclose(terms.derror[3:], -(B.T @ fs.v[3:]), atol=1e-12)
        h = 1e-6
        s2 = model.update(q + h * dq, dq, 0.0)
        f2 = s2.frame("tcp")
        w2 = f2.R[:, :2].T @ f2.J[3:] @ dq
        s1 = model.update(q - h * dq, dq, 0.0)
        f1 = s1.frame("tcp")
        w1 = f1.R[:, :2].T @ f1.J[3:] @ dq
        snap = model.update(q, dq, 0.0)
        terms = task.compute(snap, 0.0)
        np.testing.assert_allclose(terms.dJdq[3:], (w2 - w1) / (2 * h), atol=1e-5)
        # the orientation error is perpendicular to the tool axis and points towards -n
        z = snap.frame("tcp").R[:, 2]
        ang = math.acos(np.clip(z @ np.array([0, 0, -1.0]), -1, 1))
        assert np.linalg.norm(terms.error[3:]) == pytest.approx(ang, abs=1e-9)


def test_orientation_needs_normals() -> None:
    cfg = TimcTaskConfig.model_validate({
        "kind": "timc", "path": {"kind": "points", "points": [[0.5, 0.1, 0.4]]},
        "orientation": {"axes": "full"},
    })
    with pytest.raises(ConfigError, match="normals"):
        cfg.build(None)  # type: ignore[arg-type]


def test_smoothed_tool_axes() -> None:
    s = np.linspace(0.0, 0.2, 201)  # 1 mm spacing
    pts = np.column_stack([s, np.zeros_like(s), np.zeros_like(s)])
    # normals turning linearly with arc length: a symmetric window keeps the interior ones
    th = 2.0 * s
    nrm = np.column_stack([np.sin(th), np.zeros_like(s), np.cos(th)])
    path = TimcPath(pts, nrm)
    sm = path.smoothed_tool_axes(0.0101)  # 4σ between waypoints: a symmetric window
    assert sm is not None
    interior = slice(45, -45)  # farther than 4σ from the ends
    np.testing.assert_allclose(sm[interior], -nrm[interior], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(sm, axis=1), 1.0)
    np.testing.assert_array_equal(path.smoothed_tool_axes(0.0), path.tool_axes)
    # noisy normals (±30° jitter from one waypoint to the next): the filtered axes turn little
    rng = np.random.default_rng(0)
    noisy = np.column_stack([rng.uniform(-0.6, 0.6, 201), rng.uniform(-0.6, 0.6, 201), np.ones(201)])
    npath = TimcPath(pts, noisy)
    a = npath.smoothed_tool_axes(0.01)
    assert a is not None and npath.tool_axes is not None

    def turn(x: np.ndarray) -> float:
        return float(np.degrees(np.arccos(np.clip(np.sum(x[1:] * x[:-1], axis=1), -1, 1))).max())

    print(f"max axis change per waypoint: raw {turn(npath.tool_axes):.1f} deg, "
          f"smoothed {turn(a):.2f} deg")
    assert turn(npath.tool_axes) > 30.0 and turn(a) < 2.0
    # against the mean normal direction, the filtered axes are close to -z
    assert np.degrees(np.arccos(np.clip(-a[:, 2], -1, 1))).max() < 12.0
    with pytest.raises(ConfigError, match="sigma"):
        path.smoothed_tool_axes(-0.1)
    assert TimcPath(pts).smoothed_tool_axes(0.01) is None
    # the task takes the filtered axes as its targets
    cfg = TimcTaskConfig.model_validate({
        "kind": "timc", "path": {"kind": "points", "points": pts.tolist(), "normals": noisy.tolist()},
        "orientation": {"axes": "tool_axis", "smoothing": 0.01},
    })
    task = TimcTask(7, cfg.path.build(), cfg)
    assert task.target_axes is not None
    np.testing.assert_allclose(task.target_axes, a, atol=1e-12)
