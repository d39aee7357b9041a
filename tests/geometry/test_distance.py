"""Distances and nearest points of the collision scene against independent analytic solutions."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from geometry_paths import IIWA_URDF
from geometry_reference import nearest_segment_points, point_segment, segment_box

from geometry.distance import CollisionScene, SceneConfig
from geometry.shapes import load_robot_shapes
from service.config.robot import RobotConfig
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray

TOL = 1e-6


def scene_of(robots: list[dict[str, Any]], obstacles: list[dict[str, Any]] | None = None,
             **kw: Any) -> CollisionScene:
    cfg = {"robots": robots, "obstacles": obstacles or [], **kw}
    return SceneConfig.model_validate(cfg).build()


def iiwa(name: str, **kw: Any) -> dict[str, Any]:
    return {"name": name, "urdf": str(IIWA_URDF), **kw}


def random_q(model: RobotModel, rng: np.random.Generator) -> FloatArray:
    return rng.uniform(0.9 * np.asarray(model.q_min), 0.9 * np.asarray(model.q_max))


def world_segments(model: RobotModel, q: FloatArray, R_b: FloatArray, p_b: FloatArray) -> dict[str, Any]:
    """Capsule segments in the cell frame from pinocchio's forward kinematics (not the snapshot)."""
    data = model.model.createData()
    pin.framesForwardKinematics(model.model, data, q)
    out = {}
    for c in load_robot_shapes(IIWA_URDF).capsules:
        M = data.oMf[model.model.getFrameId(c.link)]
        a = p_b + R_b @ (M.translation + M.rotation @ c.a)
        b = p_b + R_b @ (M.translation + M.rotation @ c.b)
        out[c.name] = (a, b, c.radius)
    return out


def check_capsules(x_r: FloatArray, x_o: FloatArray, d: float, a: Any, b: Any) -> None:
    """Distance and nearest points against the analytic capsule-capsule solution.

    Parallel segments have a continuum of nearest pairs: there the points must realise the
    distance (their axis points ``x_r - r_a n``, ``x_o + r_b n`` lie on the segments).
    """
    s, t = nearest_segment_points(a[0], a[1], b[0], b[1])
    gap = float(np.linalg.norm(t - s))
    n = (t - s) / gap
    assert d == pytest.approx(gap - a[2] - b[2], abs=TOL)
    da, db = a[1] - a[0], b[1] - b[0]
    parallel = np.linalg.norm(np.cross(da, db)) <= 1e-9 * np.linalg.norm(da) * np.linalg.norm(db)
    if parallel:
        m = (x_o - x_r) / np.linalg.norm(x_o - x_r) * (1.0 if d >= 0.0 else -1.0)
        assert np.linalg.norm(point_segment(x_r - a[2] * m, a[0], a[1]) - (x_r - a[2] * m)) < TOL
        assert np.linalg.norm(point_segment(x_o + b[2] * m, b[0], b[1]) - (x_o + b[2] * m)) < TOL
        return
    np.testing.assert_allclose(x_r, s + a[2] * n, atol=TOL)
    np.testing.assert_allclose(x_o, t - b[2] * n, atol=TOL)


@pytest.mark.parametrize("narrow", ["fcl", "batch"])
def test_robot_robot_and_self_pairs_match_segment_segment(iiwa_cfg: RobotConfig, narrow: str) -> None:
    R_b = pin.rpy.rpyToMatrix(0.0, 0.0, 0.4)
    scene = scene_of([iiwa("r1", self_collision=True, self_adjacent=2),
                      iiwa("r2", base_position=[0.1, 0.3, 0.05], base_rpy=[0.0, 0.0, 0.4], avoid=[])],
                     cutoff=math.inf, narrow_phase=narrow)
    m1 = RobotModel(iiwa_cfg, frames=scene.frames("r1"))
    m2 = RobotModel(iiwa_cfg, frames=scene.frames("r2"))
    rng = np.random.default_rng(1)
    names = scene.pair_names("r1")
    checked = penetrating = 0
    for _ in range(25):
        q1, q2 = random_q(m1, rng), random_q(m2, rng)
        scene.update({"r1": m1.update(q1, 0 * q1), "r2": m2.update(q2, 0 * q2)})
        seg1 = world_segments(m1, q1, np.eye(3), np.zeros(3))
        seg2 = world_segments(m2, q2, R_b, np.array([0.1, 0.3, 0.05]))
        for name, cp in zip(names, scene.critical_points("r1"), strict=True):
            assert cp is not None
            body, obstacle = name.split("/")
            robot, cap = obstacle.split(".")
            check_capsules(cp.robot_point, cp.obstacle_point, cp.distance, seg1[body],
                           (seg2 if robot == "r2" else seg1)[cap])
            checked += 1
            penetrating += cp.distance < 0.0
    assert checked == 25 * len(names) and penetrating > 3


@pytest.mark.parametrize("narrow", ["fcl", "batch"])
def test_capsule_sphere_and_capsule_obstacles(iiwa_cfg: RobotConfig, narrow: str) -> None:
    rng = np.random.default_rng(2)
    obstacles: list[dict[str, Any]] = [
        {"kind": "sphere", "name": f"s{k}", "center": rng.uniform(-0.6, 0.6, 3).tolist(), "radius": 0.1}
        for k in range(6)
    ] + [
        {"kind": "capsule", "name": f"c{k}", "a": rng.uniform(-0.6, 0.6, 3).tolist(),
         "b": rng.uniform(-0.6, 0.6, 3).tolist(), "radius": 0.05} for k in range(4)
    ]
    scene = scene_of([iiwa("r1")], obstacles, cutoff=math.inf, narrow_phase=narrow)
    model = RobotModel(iiwa_cfg, frames=scene.frames("r1"))
    by_name = {o["name"]: o for o in obstacles}
    penetrating = 0
    for _ in range(10):
        q = random_q(model, rng)
        scene.update({"r1": model.update(q, 0 * q)})
        seg = world_segments(model, q, np.eye(3), np.zeros(3))
        for name, cp in zip(scene.pair_names("r1"), scene.critical_points("r1"), strict=True):
            assert cp is not None
            body, obs = name.split("/")
            o = by_name[obs]
            if o["kind"] == "sphere":
                c = np.array(o["center"])
                a, b, r = seg[body]
                s = point_segment(c, a, b)
                gap = float(np.linalg.norm(c - s))
                n = (c - s) / gap
                assert cp.distance == pytest.approx(gap - r - o["radius"], abs=TOL)
                np.testing.assert_allclose(cp.robot_point, s + r * n, atol=TOL)
                np.testing.assert_allclose(cp.obstacle_point, c - o["radius"] * n, atol=TOL)
            else:
                check_capsules(cp.robot_point, cp.obstacle_point, cp.distance, seg[body],
                               (np.array(o["a"]), np.array(o["b"]), o["radius"]))
            penetrating += cp.distance < 0.0
    assert penetrating > 0


def test_capsule_box_matches_feature_enumeration(iiwa_cfg: RobotConfig) -> None:
    rng = np.random.default_rng(3)
    boxes = [{"kind": "box", "name": f"b{k}", "center": rng.uniform(-0.5, 0.5, 3).tolist(),
              "size": rng.uniform(0.1, 0.8, 3).tolist(), "rpy": rng.uniform(-3, 3, 3).tolist()}
             for k in range(6)]
    scene = scene_of([iiwa("r1")], boxes, cutoff=math.inf)
    model = RobotModel(iiwa_cfg, frames=scene.frames("r1"))
    by_name = {o["name"]: o for o in boxes}
    apart = inside = 0
    for _ in range(15):
        q = random_q(model, rng)
        scene.update({"r1": model.update(q, 0 * q)})
        seg = world_segments(model, q, np.eye(3), np.zeros(3))
        for name, cp in zip(scene.pair_names("r1"), scene.critical_points("r1"), strict=True):
            assert cp is not None
            body, obs = name.split("/")
            o = by_name[obs]
            R = pin.rpy.rpyToMatrix(*o["rpy"])
            c, h = np.array(o["center"]), 0.5 * np.array(o["size"])
            a, b, r = seg[body]
            ref = segment_box(((a - c) @ R)[None], ((b - c) @ R)[None], h[None])
            assert cp.distance == pytest.approx(float(ref.distance[0]) - r, abs=TOL)
            if ref.distance[0] > 1e-9:  # apart: the nearest points are unique
                apart += 1
                np.testing.assert_allclose(cp.obstacle_point, c + R @ ref.box_point[0], atol=TOL)
                u = R @ ref.direction[0]
                np.testing.assert_allclose(cp.robot_point, c + R @ ref.segment_point[0] + r * u, atol=TOL)
            else:
                inside += 1
                assert cp.distance < 0.0
    assert apart > 20 and inside > 5


def test_segment_box_reference_against_dense_sampling() -> None:
    rng = np.random.default_rng(4)
    n = 200
    a = rng.uniform(-1, 1, (n, 3))
    b = a + rng.normal(size=(n, 3)) * 0.4
    h = rng.uniform(0.05, 0.5, (n, 3))
    ref = segment_box(a, b, h)
    t = np.linspace(0.0, 1.0, 2001)
    for i in range(n):
        p = a[i] + t[:, None] * (b[i] - a[i])
        dd = np.abs(p) - h[i]
        sd = np.linalg.norm(np.maximum(dd, 0.0), axis=1) + np.minimum(dd.max(axis=1), 0.0)
        assert ref.distance[i] <= sd.min() + 1e-12
        assert ref.distance[i] >= sd.min() - 2e-3 * np.linalg.norm(b[i] - a[i])


def test_penetration_is_negative_and_points_cross(iiwa_cfg: RobotConfig) -> None:
    """A sphere sunk into link 7: distance = minus the depth; x_o - x_r points into the robot."""
    model = RobotModel(iiwa_cfg, frames=("iiwa_link_7",))
    q = np.zeros(7)
    p7 = model.update(q, q).frame("iiwa_link_7").p.copy()
    for depth in (0.01, 0.03):
        c = p7 + np.array([0.045 + 0.05 - depth, 0.0, 0.01])
        scene = scene_of([iiwa("r1", exclude=[])],
                         [{"kind": "sphere", "name": "head", "center": c.tolist(), "radius": 0.05}],
                         cutoff=math.inf)
        m = RobotModel(iiwa_cfg, frames=scene.frames("r1"))
        scene.update({"r1": m.update(q, q)})
        cp = scene.critical_points("r1")[scene.pair_names("r1").index("iiwa_link_7/head")]
        assert cp is not None
        assert cp.distance == pytest.approx(-depth, abs=1e-9)
        np.testing.assert_allclose((cp.obstacle_point - cp.robot_point) / depth, [-1.0, 0.0, 0.0], atol=1e-7)


def test_broad_phase_changes_nothing_and_far_pairs_are_none(iiwa_cfg: RobotConfig) -> None:
    table = {"kind": "box", "name": "table", "center": [0.3, 0.35, -0.05], "size": [1.5, 1.5, 0.1]}
    on = scene_of([iiwa("r1"), iiwa("r2", base_position=[0, 0.7, 0], avoid=[])], [table], cutoff=0.2)
    off = scene_of([iiwa("r1"), iiwa("r2", base_position=[0, 0.7, 0], avoid=[])], [table], cutoff=0.2,
                   broad_phase=False)
    m1 = RobotModel(iiwa_cfg, frames=on.frames("r1"))
    m2 = RobotModel(iiwa_cfg, frames=on.frames("r2"))
    rng = np.random.default_rng(5)
    culled = 0
    for _ in range(10):
        z = np.zeros(7)
        states = {"r1": m1.update(random_q(m1, rng), z), "r2": m2.update(random_q(m2, rng), z)}
        on.update(states)
        off.update(states)
        assert off.near_count == off.pair_count
        culled += on.pair_count - on.near_count
        for a, b in zip(on.critical_points("r1"), off.critical_points("r1"), strict=True):
            assert (a is None) == (b is None)
            if a is not None and b is not None:
                assert a.distance == b.distance and a.distance <= 0.2
                np.testing.assert_array_equal(a.robot_point, b.robot_point)
        d, _, _, valid = off.world_points("r1")
        assert np.all(valid == (d <= 0.2))
    assert culled > 10 * on.pair_count // 2


def test_self_collision_pairs_exclude_adjacent_links() -> None:
    shapes = load_robot_shapes(IIWA_URDF)
    for adjacent in (1, 2):
        scene = scene_of([iiwa("r1", self_collision=True, self_adjacent=adjacent)])
        pairs = scene.pair_names("r1")
        got = {tuple(p.replace("r1.", "").split("/")) for p in pairs}
        links = [c.link for c in shapes.capsules]
        want = {(links[i], links[j]) for i in range(len(links)) for j in range(i)
                if shapes.joints_between(links[i], links[j]) > adjacent}
        assert got == want
        k = [int(x[-1]) for x in links]
        assert all(abs(k[links.index(a)] - k[links.index(b)]) > adjacent for a, b in got)
    assert shapes.joints_between("iiwa_link_3", "iiwa_link_4") == 1
    assert shapes.joints_between("iiwa_link_2", "iiwa_link_5") == 3


def test_rows_of_both_robots_share_one_pair_and_exclude_works() -> None:
    both = scene_of([iiwa("r1"), iiwa("r2", base_position=[0, 0.7, 0])])
    assert both.pair_count == 64 and len(both.pair_names("r1")) == len(both.pair_names("r2")) == 64
    ex = scene_of([iiwa("r1", exclude=[("iiwa_link_0", "r2.iiwa_link_0")]), iiwa("r2", avoid=[])])
    assert "iiwa_link_0/r2.iiwa_link_0" not in ex.pair_names("r1") and len(ex.pair_names("r1")) == 63
    assert ex.pair_names("r2") == ()


def test_batch_narrow_phase_and_message_rows_agree_with_fcl(iiwa_cfg: RobotConfig) -> None:
    """Both narrow phases on the two-iiwa cell's scene with a table (broad phase on), and the
    vectorised message rows against the per-point encoding."""
    from geometry.messages import CriticalPointsEncoder

    table = {"kind": "box", "name": "table", "center": [0.3, 0.35, -0.05], "size": [1.5, 1.5, 0.1]}
    robots = [iiwa("r1", base_rpy=[0.0, 0.0, 0.3]), iiwa("r2", base_position=[0, 0.7, 0], avoid=[])]
    f, b = (scene_of(robots, [table], cutoff=0.3, narrow_phase=n) for n in ("fcl", "batch"))
    m1 = RobotModel(iiwa_cfg, frames=f.frames("r1"))
    m2 = RobotModel(iiwa_cfg, frames=f.frames("r2"))
    rng = np.random.default_rng(11)
    m = len(f.pair_names("r1"))
    ef, eb = CriticalPointsEncoder(1, m), CriticalPointsEncoder(1, m)
    compared = 0
    for k in range(30):
        q1, q2 = random_q(m1, rng), random_q(m2, rng)
        states = {"r1": m1.update(q1, rng.standard_normal(7), 0.01 * k),
                  "r2": m2.update(q2, rng.standard_normal(7), 0.01 * k)}
        f.update(states)
        b.update(states)
        for cf, cb in zip(f.critical_points("r1"), b.critical_points("r1"), strict=True):
            assert (cf is None) == (cb is None)
            if cf is not None and cb is not None:
                assert cb.distance == pytest.approx(cf.distance, abs=1e-9)
                np.testing.assert_allclose(cb.robot_point, cf.robot_point, atol=1e-8)
                np.testing.assert_allclose(cb.obstacle_point, cf.obstacle_point, atol=1e-8)
                np.testing.assert_allclose(cb.obstacle_velocity, cf.obstacle_velocity, atol=1e-8)
                compared += 1
        kw = {"seq": k, "stamp_ns": 5, "cycle": k, "t_state": 0.01 * k, "time_shift": 0.002,
              "compute_us": 1.0, "near": 3, "rejected": 0}
        per_point = ef.encode(b.critical_points("r1"), **kw)
        b.write_rows("r1", eb.rows)
        assert eb.finish(**kw) == per_point
    assert compared > 50
