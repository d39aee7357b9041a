"""What the monitor draws for rotational planes, obstacle bodies, waypoint references and TIMC tasks.

Messages are fed to the monitor directly (no bus) and the written ``.rrd`` is read back.
"""

import math

import numpy as np
import pinocchio as pin
import pytest
import yaml
from cell_helpers import state_bytes
from test_monitor_scene import CONFIGS, Q0, _cell, _run, read_components

from service.config.robot import load_robot_config
from service.model.robot_model import RobotModel
from service.monitor.monitor import MODE_COLORS, MonitorNode
from service.nodes.diag import COUNTERS, DiagEncoder
from service.references.waypoints import PolygonReferenceConfig

ROBOT = CONFIGS / "configs" / "robots" / "iiwa14" / "robot.yaml"
PATH = [[0.5, 0.0, 0.4], [0.55, 0.05, 0.4], [0.6, 0.1, 0.38]]
POLYGON = {"kind": "polygon", "radius": 0.1, "sides": 6, "plane": "yz", "tolerance": 0.001}


def _scenario(folder):
    sc = {
        "name": "monitor_more", "description": "planes, bodies, references, TIMC", "robot": str(ROBOT),
        "duration": 1.0, "initial": {"q": {"deg": [0, 30, 0, -80, 0, 60, 0]}},
        "sim": {"control_period": 0.001, "physics_dt": 0.0005},
        "controller": {
            "solver": {"kind": "dcts", "torque_max": 150.0},
            "tasks": [
                {"kind": "cartesian_position", "name": "hexagon", "frame": "tcp", "stiffness": 100.0,
                 "damping": 20.0, "reference": POLYGON},
                {"kind": "timc", "name": "scan", "frame": "tcp", "path": {"kind": "points", "points": PATH},
                 "r_i": 0.02, "r_e": 0.03},
                {"kind": "joint_damping", "name": "damping", "damping": 5.0},
            ],
            "constraints": [
                {"kind": "rotational_plane", "name": "level", "frame": "tcp", "axis": "x",
                 "normal": [0.0, 0.0, 1.0], "max": {"deg": 20}, "min": {"deg": -10},
                 "velocity_max": {"deg": 30}, "acceleration_max": {"deg": 30}},
                {"kind": "obstacle", "name": "keepout", "safe_distance": 0.02, "braking": 2.0,
                 "geometry": {
                     "bodies": [
                         {"kind": "sphere", "name": "hand", "frame": "tcp", "center": [0.0, 0.0, 0.03],
                          "radius": 0.05},
                         {"kind": "capsule", "name": "forearm", "frame": "elbow", "a": [0.0, 0.0, 0.0],
                          "b": [0.0, 0.1, 0.2], "radius": 0.06},
                     ],
                     "obstacles": [{"kind": "sphere", "name": "head", "center": [0.4, 0.4, 0.6],
                                    "radius": 0.1}],
                 }},
            ],
        },
    }
    path = folder / "scenario.yaml"
    path.write_text(yaml.safe_dump(sc, sort_keys=False), encoding="utf-8")
    return path


def _q(seq):
    return Q0 + 0.2 * np.sin(0.01 * seq) * np.ones(7)


def test_planes_bodies_references_timc_and_torque_limits(tmp_path):
    cell = _cell(tmp_path, _scenario(tmp_path))
    node = MonitorNode(cell, output="rrd", rrd=tmp_path / "m.rrd")
    rs = node.robots["iiwa"]
    model = RobotModel(load_robot_config(ROBOT))
    data = model.model.createData()
    tcp_id = model.model.getFrameId(model.resolve_frame("tcp"))
    elbow_id = model.model.getFrameId(model.resolve_frame("elbow"))

    # the hexagon's points relative to the position at reset (an independent reference object)
    ref = PolygonReferenceConfig.model_validate(POLYGON).build(3, None)
    x0 = np.array([0.55, 0.02, 0.45])
    ref.reset(0.0, x0)
    placed = ref.points.copy()

    enc = DiagEncoder(1, 7, 3, rs.constraint_rows[-1][1] + rs.constraint_rows[-1][2])
    rng = np.random.default_rng(7)
    feed, sent = [], []
    for seq in range(0, 300):
        q = _q(seq)
        feed.append(("state", "cell/iiwa/fri/state", state_bytes(seq, q)))
        if seq % 10:
            continue
        k = seq // 10
        enc.q[:] = q
        enc.dq[:] = rng.normal(scale=0.3, size=7)
        enc.tau[:] = rng.normal(scale=5.0, size=7)
        enc.scaling[:] = [1.0 - 0.01 * k, 1.0, 1.0]
        w_hex = min(k // 5, len(placed) - 1)
        w_timc = min(k // 10, len(PATH) - 1)
        mode = (1, 2, 3)[k % 3]
        enc.waypoint[:] = [w_hex, w_timc, -1]
        enc.mode[:] = [-1, mode, -1]
        enc.target[:] = [placed[w_hex], PATH[w_timc], np.zeros(3)]
        flags = 0 if seq < 20 else 1  # the first two before the session: not commanding
        feed.append(("diag", "cell/iiwa/control/diag", bytes(enc.encode(
            seq=seq, stamp_ns=0, session_state=4, quality=3, flags=flags, iterations=1,
            counters=(0,) * len(COUNTERS), times=(seq * 1e-3, 1.0, 1.0, 1.0, 1.0, 0.1)))))
        if flags:
            sent.append((seq * 1e-3, q.copy(), enc.tau.copy(), w_hex, w_timc, mode, enc.scaling.copy()))
    _run(node, feed)
    comp = read_components(tmp_path / "m.rrd")

    def at_time(entity, column):
        return {round(t * 1e6): v for t, v in comp[entity][column] if v is not None and t is not None}

    # rotational plane: plate through the TCP with normal z; the limit cones at 90° - max and
    # 90° - min from the normal; the limited axis is the TCP's x axis
    strips = at_time("/world/iiwa/planes/level/limits", "LineStrips3D:strips")
    centres = at_time("/world/iiwa/planes/level", "Boxes3D:centers")
    arrows = at_time("/world/iiwa/planes/level/axis", "Arrows3D:vectors")
    assert len(strips) >= 5 and set(strips) == set(centres) == set(arrows)
    for t_us, lines in strips.items():
        q = _q(round(t_us / 1000))
        pin.framesForwardKinematics(model.model, data, q)
        pose = data.oMf[tcp_id]
        np.testing.assert_allclose(centres[t_us][0], pose.translation, atol=1e-6)
        axis = np.array(arrows[t_us][0])
        np.testing.assert_allclose(axis / np.linalg.norm(axis), pose.rotation[:, 0], atol=1e-6)
        n_gen = (len(lines) - 2) // 2  # two cones: generators and one rim each
        rims = (np.array(lines[n_gen]), np.array(lines[-1]))
        for rim, bound in zip(rims, (20.0, -10.0), strict=True):
            for p in rim:
                d = p - pose.translation
                # the signed angle of every rim direction to the plane z = const is the bound
                assert math.degrees(math.asin(d[2] / np.linalg.norm(d))) == pytest.approx(bound, abs=1e-3)
    quat = next(iter(at_time("/world/iiwa/planes/level", "Boxes3D:quaternions").values()))[0]
    R = pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix()
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, 1.0], atol=1e-6)

    # obstacle bodies follow their frames: the sphere 3 cm along the TCP's z, the capsule's ends
    spheres = at_time("/world/iiwa/bodies/keepout/hand", "Ellipsoids3D:centers")
    starts = at_time("/world/iiwa/bodies/keepout/forearm", "Capsules3D:translations")
    lengths = at_time("/world/iiwa/bodies/keepout/forearm", "Capsules3D:lengths")
    assert len(spheres) >= 5 and set(spheres) == set(starts)
    for t_us, c in spheres.items():
        pin.framesForwardKinematics(model.model, data, _q(round(t_us / 1000)))
        tcp, elbow = data.oMf[tcp_id], data.oMf[elbow_id]
        np.testing.assert_allclose(c[0], tcp.translation + tcp.rotation @ [0.0, 0.0, 0.03], atol=1e-6)
        np.testing.assert_allclose(starts[t_us][0], elbow.translation, atol=1e-6)
        assert lengths[t_us][0] == pytest.approx(math.hypot(0.1, 0.2), abs=1e-6)
    hand = next(iter(at_time("/world/iiwa/bodies/keepout/hand", "Ellipsoids3D:half_sizes").values()))
    np.testing.assert_allclose(hand[0], [0.05] * 3, atol=1e-6)

    # the relative hexagon is placed from the first commanding target; its target point moves
    np.testing.assert_allclose(comp["/world/iiwa/references/hexagon/waypoints"]["Points3D:positions"][-1][1],
                               placed, atol=1e-6)
    targets = at_time("/world/iiwa/references/hexagon/target", "Points3D:positions")
    by_time = {round(t * 1e6): s for t, *s in ((x[0], *x[1:]) for x in sent)}
    assert targets and set(targets) <= set(by_time)
    for t_us, p in targets.items():
        np.testing.assert_allclose(p[0], placed[by_time[t_us][2]], atol=1e-6)

    # TIMC: the active waypoint at the path's point, coloured and labelled by its mode
    active = comp["/world/iiwa/timc/scan/active"]
    pos = at_time("/world/iiwa/timc/scan/active", "Points3D:positions")
    cols = at_time("/world/iiwa/timc/scan/active", "Points3D:colors")
    labels = at_time("/world/iiwa/timc/scan/active", "Points3D:labels")
    assert len(active["Points3D:positions"]) >= 5 and set(pos) <= set(by_time)
    for t_us, p in pos.items():
        _qs, _tau, _wh, w_timc, mode, _s = by_time[t_us]
        np.testing.assert_allclose(p[0], PATH[w_timc], atol=1e-6)
        rgb = MODE_COLORS[mode]
        assert cols[t_us][0] == (rgb[0] << 24) | (rgb[1] << 16) | (rgb[2] << 8) | 0xFF
        assert labels[t_us][0] == f"w{w_timc} {('interaction', 'transition', 'trajectory')[mode - 1]}"

    # series: waypoints, modes, scaling only while commanding and as sent
    def series(entity):
        return {round(t * 1e6): v for t, v in comp[entity]["Scalars:scalars"]}

    modes, wps, scal = series("/iiwa/timc_mode/scan"), series("/iiwa/waypoints/hexagon"), series(
        "/iiwa/solver/scaling")
    assert set(modes) == set(wps) == set(scal) == set(by_time)
    for t_us, (_qs, _tau, w_hex, _wt, mode, s) in by_time.items():
        assert modes[t_us] == [float(mode)] and wps[t_us] == [float(w_hex)]
        np.testing.assert_array_equal(scal[t_us], s)

    # total torque = overlay + g(q) (RNEA at rest), against the solver's ±150 Nm; hardware ±τ_max
    total = series("/iiwa/joints/tau_total")
    assert set(total) == set(by_time)
    for t_us, (q, tau, *_rest) in by_time.items():
        g = pin.rnea(model.model, data, q, np.zeros(7), np.zeros(7))
        np.testing.assert_allclose(total[t_us], tau + g, atol=1e-9)
    tau_max = load_robot_config(ROBOT).limits.torque_max

    def first(entity):
        return comp[entity]["Scalars:scalars"][0][1]

    for i in range(7):
        assert first(f"/iiwa/joints/tau_total_max/{i}") == [150.0]
        assert first(f"/iiwa/joints/tau_total_min/{i}") == [-150.0]
        assert first(f"/iiwa/joints/tau_max/{i}") == [tau_max[i]]
        assert first(f"/iiwa/joints/tau_min/{i}") == [-tau_max[i]]


def test_no_torque_rows_no_solver_limit_lines(tmp_path):
    scenario = _scenario(tmp_path)
    data = yaml.safe_load(scenario.read_text())
    data["controller"]["solver"] = {"kind": "augmented"}
    scenario.write_text(yaml.safe_dump(data))
    node = MonitorNode(_cell(tmp_path, scenario), output="rrd", rrd=tmp_path / "m.rrd")
    rs = node.robots["iiwa"]
    assert rs.tau_total_bounds is None
    assert "joints/tau_total_max" not in rs.limits and "joints/tau_max" in rs.limits
