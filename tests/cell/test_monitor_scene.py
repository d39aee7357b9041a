import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pyarrow as pa
import pytest
import rerun.chunk as rc
import yaml
from cell_helpers import state_bytes
from pydantic import TypeAdapter

from service.config.cell import load_cell
from service.config.robot import load_robot_config
from service.constraints.factory import ConstraintConfig
from service.model.robot_model import RobotModel
from service.monitor.monitor import MonitorNode
from service.monitor.scene import RobotScene, cone_lines, plate_pose, read_capsules, walls_of
from service.nodes.diag import COUNTERS, DiagEncoder

ROBOT = Path(__file__).resolve().parents[2] / "configs" / "robots" / "iiwa14" / "robot.yaml"


def test_capsules_follow_the_links_and_the_skeleton_ends_at_the_tcp():
    cfg = load_robot_config(ROBOT)
    caps = read_capsules(cfg.urdf)
    assert len(caps) >= 8 and all(c.radius > 0 and c.length >= 0 for c in caps)
    model = RobotModel(cfg)
    scene = RobotScene(model)
    q = np.random.default_rng(1).uniform(-1, 1, 7)
    pts, tcp = scene.update(q)
    snap = model.update(q, np.zeros(7))
    np.testing.assert_allclose(tcp, snap.frames[model.resolve_frame("tcp")].p, atol=1e-12)
    np.testing.assert_allclose(pts[0], 0.0)
    # each capsule: start + (length/2) axis is the link pose times the collision origin
    data = model.model.createData()
    pin.framesForwardKinematics(model.model, data, q)
    for cap, start, quat in zip(scene.capsules, scene.translations, scene.quaternions, strict=True):
        pose = data.oMf[model.model.getFrameId(cap.link)] * cap.origin
        axis = pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix()[:, 2]
        np.testing.assert_allclose(start + 0.5 * cap.length * axis, pose.translation, atol=1e-12)


def test_walls_from_constraint_configs():
    adapter: TypeAdapter = TypeAdapter(ConstraintConfig)
    motion = {"acceleration_max": 5.0, "velocity_max": 0.5}
    wall = adapter.validate_python({"kind": "cartesian_wall", "name": "table", "frame": "tcp", "axis": "z",
                                    "min": 0.2, **motion})
    tilted = adapter.validate_python({"kind": "cartesian_wall", "name": "side", "frame": "tcp",
                                      "normal": [1.0, 1.0, 0.0], "max": 0.5, **motion})
    limits = adapter.validate_python({"kind": "joint_limits"})
    walls = walls_of([wall, tilted, limits])
    assert [w.name for w in walls] == ["table_min", "side_max"]
    for w in walls:
        centre, quat = plate_pose(w.normal, w.offset)
        R = pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix()
        np.testing.assert_allclose(R[:, 2], w.normal, atol=1e-12)
        np.testing.assert_allclose(centre @ w.normal, w.offset, atol=1e-12)


# ---------------------------------------------------------------------- content of the 3D cell view

CONFIGS = ROBOT.parents[3]
Q0 = np.radians([0.0, 30.0, 0.0, -80.0, 0.0, 60.0, 0.0])


def read_components(rrd):
    """entity -> component column -> list of (robot time [s] or None, value), in file order."""
    out: dict[str, dict[str, list]] = {}
    for chunk in rc.RrdReader(rrd).stream():
        rb = chunk.to_record_batch()
        names = rb.schema.names
        times = [None] * rb.num_rows
        if "robot_time" in names:
            t = rb.column("robot_time")
            times = (t.cast(pa.int64()).to_numpy() * 1e-9).tolist()
        ent = out.setdefault(chunk.entity_path, {})
        for n in names:
            if ":" not in n or n.startswith("RecordingInfo"):
                continue
            ent.setdefault(n, []).extend(zip(times, rb.column(n).to_pylist(), strict=True))
    return out


def _last(comp, entity, column):
    rows = [v for _t, v in comp[entity][column] if v is not None]
    return rows[-1]


def _scenario(folder):
    sc = {
        "name": "monitor_content",
        "description": "every shape the monitor draws",
        "robot": str(CONFIGS / "configs" / "robots" / "iiwa14" / "robot.yaml"),
        "duration": 1.0,
        "initial": {"q": {"deg": [0, 30, 0, -80, 0, 60, 0]}},
        "sim": {"control_period": 0.001, "physics_dt": 0.0005},
        "controller": {
            "solver": {"kind": "augmented"},
            "tasks": [
                {"kind": "timc", "name": "scan", "frame": "tcp",
                 "path": {"kind": "points", "points": [[0.5, 0.0, 0.4], [0.55, 0.05, 0.4], [0.6, 0.1, 0.38]]},
                 "r_i": 0.02, "r_e": 0.03},
                {"kind": "joint_damping", "name": "damping", "damping": 5.0},
            ],
            "constraints": [
                {"kind": "joint_limits", "name": "joint_limits"},
                {"kind": "cartesian_wall", "name": "table", "frame": "tcp", "axis": "z", "min": 0.1,
                 "velocity_max": 0.5, "acceleration_max": 5.0},
                {"kind": "rotational_cone", "name": "tilt", "frame": "tcp", "axis": "z",
                 "reference": [0.0, 0.0, -1.0], "max": {"deg": 25}, "velocity_max": {"deg": 20},
                 "acceleration_max": {"deg": 20}},
                {"kind": "obstacle", "name": "things", "safe_distance": 0.02, "braking": 2.0,
                 "geometry": {
                     "bodies": [{"kind": "sphere", "name": "hand", "frame": "tcp", "radius": 0.05}],
                     "obstacles": [
                         {"kind": "sphere", "name": "head", "center": [0.4, 0.4, 0.6], "radius": 0.12},
                         {"kind": "box", "name": "cart", "center": [0.6, -0.4, 0.2], "size": [0.2, 0.3, 0.4],
                          "rpy": [0.0, 0.0, 0.3], "velocity": [0.0, 0.1, 0.0]},
                     ]}},
            ],
        },
    }
    path = folder / "scenario.yaml"
    path.write_text(yaml.safe_dump(sc, sort_keys=False), encoding="utf-8")
    return path


def _cell(folder, scenario, extra=None):
    cell = {"name": "cell", "timing": {"mode": "lockstep"},
            "robots": [{"name": "iiwa", "scenario": str(scenario), "driver": {"listen": ["tcp/127.0.0.1:1"]},
                        "controller": {"listen": ["tcp/127.0.0.1:2"]}}],
            "monitor": {"output": "rrd", "rrd": str(folder / "m.rrd"), "rate_hz": 100}, **(extra or {})}
    path = folder / "cell.yaml"
    path.write_text(yaml.safe_dump(cell, sort_keys=False), encoding="utf-8")
    return load_cell(path)


def _run(node, feed):
    """Open the monitor's output, feed ``(topic, key, payload)`` messages, flush and close."""
    node._open_output()
    for topic, key, payload in feed:
        node.handle(topic, key, payload)
    node.send_batches()
    node.stream.flush()
    node.stream.disconnect()


def test_cell_view_has_walls_cones_obstacles_paths_and_per_constraint_series(tmp_path):
    scenario = _scenario(tmp_path)
    cell = _cell(tmp_path, scenario)
    node = MonitorNode(cell, output="rrd", rrd=tmp_path / "m.rrd")
    rs = node.robots["iiwa"]
    rows = {name: (first, dim) for name, first, dim in rs.constraint_rows}
    assert list(rows) == ["joint_limits", "table", "tilt", "things"]
    n_rows = sum(d for _f, d in rows.values())
    enc = DiagEncoder(1, 7, 2, n_rows)
    rng = np.random.default_rng(4)
    feed, sent = [], []
    for seq in range(0, 200):
        q = Q0 + 0.2 * np.sin(0.01 * seq) * np.ones(7)
        feed.append(("state", "cell/iiwa/fri/state", state_bytes(seq, q)))
        if seq % 10 == 0:
            enc.q[:] = q
            enc.tau[:] = rng.normal(scale=5.0, size=7)
            enc.active[:] = 0
            enc.active[rows["tilt"][0]] = 1
            enc.active[rows["joint_limits"][0] + 2:rows["joint_limits"][0] + 4] = 1
            feed.append(("diag", "cell/iiwa/control/diag", bytes(enc.encode(
                seq=seq, stamp_ns=0, session_state=4, quality=3, flags=1, iterations=1,
                counters=(0,) * len(COUNTERS), times=(seq * 1e-3, 1.0, 1.0, 1.0, 1.0, 0.1)))))
            sent.append((seq * 1e-3, q.copy(), enc.tau.copy()))
    _run(node, feed)
    comp = read_components(tmp_path / "m.rrd")

    # wall: a plate at z = 0.1 in the robot's base frame, which is the identity without a scene
    centre = _last(comp, "/world/iiwa/walls/table_min", "Boxes3D:centers")
    np.testing.assert_allclose(centre[0], [0.0, 0.0, 0.1], atol=1e-6)
    np.testing.assert_allclose(_last(comp, "/world/iiwa", "Transform3D:translation")[0], 0.0)

    # cone: apex at the TCP, every rim point at 25° from the reference axis, TCP z axis drawn
    model = RobotModel(load_robot_config(ROBOT))
    strips = comp["/world/iiwa/cones/tilt"]["LineStrips3D:strips"]
    t_last, last = strips[-1]
    seq_last = round(t_last * 1000)
    q_last = Q0 + 0.2 * np.sin(0.01 * seq_last) * np.ones(7)
    snap = model.update(q_last, np.zeros(7))
    tcp = snap.frames[model.resolve_frame("tcp")]
    rim = np.array(last[-1])
    for p in rim:
        d = p - tcp.p
        assert math.degrees(math.acos(d @ np.array([0.0, 0.0, -1.0]) / np.linalg.norm(d))) == \
            pytest.approx(25.0, abs=1e-3)
    np.testing.assert_allclose(np.array(last[0])[0], tcp.p, atol=1e-6)
    axis = np.array(_last(comp, "/world/iiwa/cones/tilt/axis", "Arrows3D:vectors")[0])
    np.testing.assert_allclose(axis / np.linalg.norm(axis), tcp.R[:, 2], atol=1e-6)

    # obstacles: the fixed sphere once, the box moving at 0.1 m/s along y
    np.testing.assert_allclose(_last(comp, "/world/iiwa/obstacles/head", "Ellipsoids3D:centers")[0],
                               [0.4, 0.4, 0.6], atol=1e-6)
    np.testing.assert_allclose(_last(comp, "/world/iiwa/obstacles/head", "Ellipsoids3D:half_sizes")[0],
                               [0.12] * 3, atol=1e-6)
    boxes = comp["/world/iiwa/obstacles/cart"]["Boxes3D:centers"]
    t_box, c_box = boxes[-1]
    np.testing.assert_allclose(c_box[0], [0.6, -0.4 + 0.1 * t_box, 0.2], atol=1e-6)
    assert t_box > 0.1
    np.testing.assert_allclose(_last(comp, "/world/iiwa/obstacles/cart", "Boxes3D:half_sizes")[0],
                               [0.1, 0.15, 0.2], atol=1e-6)
    quat = _last(comp, "/world/iiwa/obstacles/cart", "Boxes3D:quaternions")[0]
    np.testing.assert_allclose(quat, [0.0, 0.0, math.sin(0.15), math.cos(0.15)], atol=1e-6)

    # TIMC path and its waypoints as configured
    pts = [[0.5, 0.0, 0.4], [0.55, 0.05, 0.4], [0.6, 0.1, 0.38]]
    np.testing.assert_allclose(_last(comp, "/world/iiwa/timc/scan/path", "LineStrips3D:strips")[0], pts,
                               atol=1e-6)
    np.testing.assert_allclose(_last(comp, "/world/iiwa/timc/scan/waypoints", "Points3D:positions"), pts,
                               atol=1e-6)
    np.testing.assert_allclose(_last(comp, "/world/iiwa/timc/scan/r_e", "Ellipsoids3D:half_sizes")[0],
                               [0.03] * 3, atol=1e-6)

    # active rows per constraint, and the acceleration energy ½ τᵀ M⁻¹ τ of the sent torques
    def series(entity):
        return [(t, v) for t, v in comp[entity]["Scalars:scalars"]]

    assert all(v == [1.0] for _t, v in series("/iiwa/constraints/active/tilt"))
    assert all(v == [2.0] for _t, v in series("/iiwa/constraints/active/joint_limits"))
    assert all(v == [0.0] for _t, v in series("/iiwa/constraints/active/things"))
    energy = dict((round(t, 6), v[0]) for t, v in series("/iiwa/energy/acceleration"))
    assert len(energy) == len(sent)
    for t, q, tau in sent:
        M = model.update(q, np.zeros(7)).M
        assert energy[round(t, 6)] == pytest.approx(0.5 * tau @ np.linalg.solve(M, tau), rel=1e-9)


def test_two_robot_cell_draws_both_arms_at_their_bases_and_the_published_critical_points(tmp_path):
    from geometry.messages import CriticalPointsEncoder
    from geometry.node import load_scene

    cell = load_cell(CONFIGS / "configs" / "cells" / "two_iiwa.yaml")
    cell = cell.model_copy(update={"monitor": cell.monitor.model_copy(update={"rrd": tmp_path / "m.rrd"})})
    node = MonitorNode(cell, output="rrd", rrd=tmp_path / "m.rrd")
    scene = load_scene(cell)
    models = {n: RobotModel(load_robot_config(ROBOT)) for n in ("r1", "r2")}
    for n, m in models.items():
        for f in scene.frames(n):
            m.track_frame(f)
    m_rows = len(scene.pair_names("r1"))
    enc = CriticalPointsEncoder(1, m_rows)
    q1 = np.radians([0, 20, 0, -90, 0, 90, 0])
    feed, published = [], {}
    for k, seq in enumerate(range(0, 400, 50)):
        # r1 reaches towards r2 (+y), r2 towards r1
        qa = q1 + np.radians([60.0 * k / 7, 30.0 * k / 7, 0, 0, 0, 0, 0])
        qb = q1 + np.radians([-60.0 * k / 7, 30.0 * k / 7, 0, 0, 0, 0, 0])
        snaps = {"r1": models["r1"].update(qa, np.zeros(7), seq * 1e-3),
                 "r2": models["r2"].update(qb, np.zeros(7), seq * 1e-3)}
        scene.update(snaps)
        cps = scene.critical_points("r1")
        feed.append(("state", "two/r1/fri/state", state_bytes(seq, qa)))
        feed.append(("state", "two/r2/fri/state", state_bytes(seq, qb, robot_id=2)))
        feed.append(("critical_points", "two/r1/geometry/critical_points", enc.encode(
            cps, seq=seq, stamp_ns=0, cycle=k, t_state=seq * 1e-3, time_shift=0.0, compute_us=10.0, near=1,
            rejected=0)))
        published[round(seq * 1e-3, 6)] = [cp for cp in cps if cp is not None]
    _run(node, feed)
    comp = read_components(tmp_path / "m.rrd")

    # r2's base 0.7 m along y, r1's at the origin; both arms' capsules are drawn
    np.testing.assert_allclose(_last(comp, "/world/r2", "Transform3D:translation")[0], [0.0, 0.7, 0.0],
                               atol=1e-6)
    np.testing.assert_allclose(_last(comp, "/world/r1", "Transform3D:translation")[0], 0.0, atol=1e-9)
    for r in ("r1", "r2"):
        assert len(comp[f"/world/{r}/capsules"]["Capsules3D:lengths"]) >= 8

    # arrows: robot point -> obstacle point of every valid row, lengths = the published distances
    arrows = comp["/world/r1/critical_points"]
    assert len(arrows["Arrows3D:origins"]) == len(published)
    some = 0
    for (t, origins), (_t, vectors) in zip(arrows["Arrows3D:origins"], arrows["Arrows3D:vectors"],
                                           strict=True):
        cps = published[round(t, 6)]
        assert len(origins) == len(cps)
        some += len(cps)
        for o, v, cp in zip(origins, vectors, cps, strict=True):
            np.testing.assert_allclose(o, cp.robot_point, atol=1e-6)
            np.testing.assert_allclose(np.array(o) + np.array(v), cp.obstacle_point, atol=1e-6)
            assert np.linalg.norm(v) == pytest.approx(abs(cp.distance), abs=1e-6)
    assert some > 0
    dmin = {round(t, 6): v[0] for t, v in comp["/r1/geometry/distance_min"]["Scalars:scalars"]}
    for t, cps in published.items():
        if cps:
            assert dmin[t] == pytest.approx(min(cp.distance for cp in cps), abs=1e-12)


def test_cone_wireframe_angle_and_length():
    apex = np.array([0.1, -0.2, 0.3])
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    strips = cone_lines(apex, axis, math.radians(40.0), 0.2, n=12)
    assert len(strips) == 13
    for p in strips[-1]:
        d = p - apex
        assert np.linalg.norm(d) == pytest.approx(0.2)
        assert math.degrees(math.acos(d @ axis / np.linalg.norm(d))) == pytest.approx(40.0)
    for s in strips[:-1]:
        np.testing.assert_allclose(s[0], apex)


def test_malformed_messages_are_counted_and_skipped(tmp_path):
    node = MonitorNode(_cell(tmp_path, _scenario(tmp_path)), output="rrd", rrd=tmp_path / "m.rrd")
    good = state_bytes(0, Q0)
    _run(node, [("state", "cell/iiwa/fri/state", good[:-3]),
                ("diag", "cell/iiwa/control/diag", good),
                ("critical_points", "cell/iiwa/geometry/critical_points", b"PHRI"),
                ("state", "cell/other/fri/state", good),
                ("state", "cell/iiwa/fri/state", good)])
    assert node.stats.accepted == 1
    assert dict(node.stats.rejected) == {"bad_length": 1, "bad_type": 1, "truncated": 1}
    assert node.robots["iiwa"].states == 1
