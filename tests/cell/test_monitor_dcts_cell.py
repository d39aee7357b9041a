"""A DCTS cell with a TIMC task across processes: what the monitor records is what the controller did.

Lockstep, so the in-process run of the same scenario is the reference for the scaling factors
(to 1e-9: with DCTS the two runs part at the 1e-11 level after some 300 cycles); the TIMC mode,
active waypoint, energies and torques are checked against independent computations from the
driver's measured joint positions.
"""

import signal
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml
from cell_helpers import client, endpoints, processes, wait_for, write_cell
from test_cell_monitor import read_rrd

from service.bus.presence import query_status
from service.config.robot import load_robot_config
from service.model.robot_model import RobotModel
from service.scenario.runner import run_scenario_file

ROOT = Path(__file__).resolve().parents[2]
ROBOT = ROOT / "configs" / "robots" / "iiwa14" / "robot.yaml"
Q0_DEG = [0, 30, 0, -80, 0, 60, 0]
R_I, R_E = 0.01, 0.02
CYCLES = 400


def _scenario(folder: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    """TIMC path starting 4 cm from the TCP; DCTS torque rows |τ| ≤ |g(q0)| + 8 Nm, so they bind."""
    model = RobotModel(load_robot_config(ROBOT))
    snap = model.update(np.radians(Q0_DEG), np.zeros(7))
    p = snap.frames[model.resolve_frame("tcp")].p
    pts = p + np.array([[0.04, 0.0, 0.0], [0.06, 0.02, 0.0], [0.08, 0.04, 0.0], [0.10, 0.06, -0.02]])
    tau_max = (np.abs(snap.g) + 8.0).round(1)
    sc = {
        "name": "monitor_dcts_timc", "description": "DCTS with binding torque rows, a TIMC path",
        "robot": str(ROBOT), "duration": CYCLES * 1e-3, "initial": {"q": {"deg": Q0_DEG}},
        "sim": {"control_period": 0.001, "physics_dt": 0.0005},
        "controller": {
            "solver": {"kind": "dcts", "torque_max": tau_max.tolist()},
            "tasks": [
                {"kind": "timc", "name": "scan", "frame": "tcp",
                 "path": {"kind": "points", "points": pts.tolist()}, "r_d": 0.005, "r_i": R_I, "r_e": R_E,
                 "s_int": 0.1, "s_tr": 0.2, "stiffness": 900.0, "damping": 60.0},
                {"kind": "joint_damping", "name": "damping", "damping": 5.0},
            ],
            "constraints": [{"kind": "joint_limits", "name": "joint_limits"}],
        },
    }
    path = folder / "scenario.yaml"
    folder.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(sc, sort_keys=False), encoding="utf-8")
    return path, pts, tau_max


def _at(series, entity):
    """entity -> {robot time [µs, int]: row}."""
    ts, vs = series[entity]
    return {round(t * 1e6): np.array(v, dtype=float) for t, v in zip(ts, vs, strict=True)}


def test_dcts_scaling_timc_mode_energies_and_torque_rows_reach_the_recording(tmp_path):
    scenario, pts, tau_max = _scenario(tmp_path)
    run = run_scenario_file(scenario, tmp_path / "inproc", progress=False, figures=False)
    inproc = np.load(run.series_path)
    cell = write_cell(tmp_path / "cell", scenario=scenario, mode="lockstep", monitor=True)
    eps = endpoints(cell)
    record = tmp_path / "driver.npz"
    with processes() as start:
        mon = start("monitor", ["monitor", str(cell)], tmp_path)
        ctl = start("controller", ["controller", str(cell)], tmp_path)
        with client(eps["monitor"]) as s:
            # the controller's diagnostics reach the monitor before the driver starts the run
            def sees_controller():
                st = query_status(s, "cell/monitor/status", timeout=0.5).get("cell/monitor/status")
                return st is not None and st["peers"] >= 2  # this client and the controller
            assert wait_for(sees_controller, timeout=60), mon.log() + ctl.log()
        args = ["driver", str(cell), "--cycles", str(CYCLES), "--record", str(record)]
        drv = start("driver", args, tmp_path)
        assert drv.wait(timeout=120) == 0, drv.log()
        ctl.stop()
        mon.signal(signal.SIGTERM)
        assert mon.wait(timeout=30) == 0, mon.log()
    series, entities = read_rrd(tmp_path / "cell" / "cell.rrd")
    rec = np.load(record)
    row = {round(t * 1e6): k for k, t in enumerate(rec["robot_time"])}

    # scaling factors: the in-process run's DCTS sᵢ at the same cycles; the torque rows bind
    scaling = _at(series, "/iiwa/solver/scaling")
    assert set(scaling) <= set(row)  # logged only while commanding (the recorded cycles)
    hits = [(s, inproc["solver/scaling"][row[t]]) for t, s in scaling.items()]
    assert len(hits) >= 0.9 * CYCLES / 10
    for got, ref in hits:
        np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)
    s_task = np.array([g[0] for g, _r in hits])
    print(f"DCTS s_scan: min {s_task.min():.3f}, below 1 in {np.mean(s_task < 0.999):.0%} of the diagnostics")
    assert s_task.min() < 0.9 and s_task.max() == pytest.approx(1.0)

    # the total torque respects the solver's rows, drawn as limit lines; the hardware limits too
    tau_total = _at(series, "/iiwa/joints/tau_total")
    assert np.max([np.abs(v) - tau_max for v in tau_total.values()]) <= 1e-6
    for i in range(7):
        assert series[f"/iiwa/joints/tau_total_max/{i}"][1][0] == [tau_max[i]]
        assert series[f"/iiwa/joints/tau_total_min/{i}"][1][0] == [-tau_max[i]]
        assert series[f"/iiwa/joints/tau_max/{i}"][1][0] == [load_robot_config(ROBOT).limits.torque_max[i]]

    # TIMC: the active waypoint never goes back; the mode is that of the distance from the TCP
    # (forward kinematics of the driver's measured q) to the active waypoint
    model = RobotModel(load_robot_config(ROBOT))
    data = model.model.createData()
    tcp = model.model.getFrameId(model.resolve_frame("tcp"))
    waypoint = _at(series, "/iiwa/waypoints/scan")
    mode = _at(series, "/iiwa/timc_mode/scan")
    assert set(waypoint) == set(mode) <= set(row) and len(mode) >= 0.9 * CYCLES / 10
    w_seq = [int(waypoint[t][0]) for t in sorted(waypoint)]
    assert w_seq == sorted(w_seq) and w_seq[-1] >= 1
    seen = set()
    for t, m in mode.items():
        q = rec["measured/q"][row[t]]
        pin.framesForwardKinematics(model.model, data, q)
        r = np.linalg.norm(pts[int(waypoint[t][0])] - data.oMf[tcp].translation)
        expected = 3 if r <= R_I else (1 if r >= R_E else 2)
        if abs(r - R_I) > 1e-9 and abs(r - R_E) > 1e-9:
            assert int(m[0]) == expected, (t, r, m)
        seen.add(int(m[0]))
    assert {1, 2} <= seen

    # kinetic and null-space kinetic energy: ½ q̇ᵀMq̇ and ½ q̇ᵀMq̇ - ½ (Jq̇)ᵀ Λ (Jq̇) of the
    # controller's velocity estimate at the measured q, J the TCP's linear Jacobian (TIMC rows)
    dq = _at(series, "/iiwa/joints/dq")
    kin = _at(series, "/iiwa/energy/kinetic")
    null = _at(series, "/iiwa/energy/nullspace_kinetic")
    checked = 0
    commanding = _at(series, "/iiwa/control/commanding")
    for t, e in null.items():
        if commanding[t][0] == 0.0:  # not commanding (before the session): both logged as 0
            assert e[0] == 0.0 and kin[t][0] == 0.0
            continue
        q = rec["measured/q"][row[t]]
        M = pin.crba(model.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        J = pin.computeFrameJacobian(model.model, data, q, tcp, pin.LOCAL_WORLD_ALIGNED)[:3]
        v = dq[t]
        lam = np.linalg.inv(J @ np.linalg.solve(M, J.T))
        e_kin = 0.5 * v @ M @ v
        assert kin[t][0] == pytest.approx(e_kin, rel=1e-9, abs=1e-12)
        assert e[0] == pytest.approx(e_kin - 0.5 * (J @ v) @ lam @ (J @ v), rel=1e-6, abs=1e-10)
        checked += 1
    assert checked >= 0.9 * CYCLES / 10
    assert max(v[0] for v in kin.values()) > 1e-3
    # the active waypoint is drawn where the path has it
    assert "/world/iiwa/timc/scan/active" in entities
