"""The monitor process writes an .rrd that holds what the cell published."""

import signal

import numpy as np
import pyarrow as pa
import rerun.chunk as rc
from cell_helpers import client, endpoints, processes, wait_for, write_cell

from service.bus.presence import query_status


def read_rrd(rrd):
    """Scalar series as entity -> (robot times [s], rows), and the set of every entity."""
    series: dict[str, tuple[list, list]] = {}
    entities = set()
    for chunk in rc.RrdReader(rrd).stream():
        entities.add(chunk.entity_path)
        rb = chunk.to_record_batch()
        if "robot_time" not in rb.schema.names or "Scalars:scalars" not in rb.schema.names:
            continue
        t = rb.column("robot_time")
        secs = t.cast(pa.int64()).to_numpy() * 1e-9 if pa.types.is_duration(t.type) else t.to_numpy()
        ts, vs = series.setdefault(chunk.entity_path, ([], []))
        ts.extend(secs.tolist())
        vs.extend(rb.column("Scalars:scalars").to_pylist())
    return series, entities


def test_monitor_writes_rrd_with_states_diagnostics_and_scene(tmp_path):
    cell = write_cell(tmp_path, mode="lockstep", monitor=True)
    eps = endpoints(cell)
    rrd = tmp_path / "cell.rrd"
    record = tmp_path / "series.npz"
    cycles = 1500  # a lockstep run long beyond the controller's link to the monitor coming up
    with processes() as start:
        mon = start("monitor", ["monitor", str(cell)], tmp_path)
        args = ["driver", str(cell), "--cycles", str(cycles), "--record", str(record)]
        drv = start("driver", args, tmp_path)  # lockstep: it waits for the controller

        def monitor_sees_driver():
            st = query_status(s, "cell/monitor/status", timeout=0.5).get("cell/monitor/status")
            return st is not None and st["peers"] >= 2  # this client and the driver

        with client(eps["monitor"]) as s:
            assert wait_for(monitor_sees_driver, timeout=60), mon.log()
        ctl = start("controller", ["controller", str(cell)], tmp_path)
        assert drv.wait(timeout=120) == 0, drv.log()
        ctl.stop()
        mon.signal(signal.SIGTERM)
        assert mon.wait(timeout=30) == 0, mon.log()
    series, entities = read_rrd(rrd)
    for e in ("joints/q", "joints/dq", "joints/tau", "joints/tau_ext", "fri/quality", "fri/session_state",
              "timing/compute_us", "timing/reply_us", "solver/active_rows", "solver/scaling", "tasks/error",
              "energy/kinetic", "energy/acceleration", "constraints/active/joint_limits", "joints/q_min/0",
              "joints/q_max/6"):
        assert f"/iiwa/{e}" in series, (e, sorted(series))
    for e in ("capsules", "skeleton", "tcp_trail"):
        assert f"/world/iiwa/{e}" in entities, (e, sorted(entities))

    # the logged joint positions are the driver's measurements at the same robot times (every 10th)
    rec = np.load(record)
    by_time = {round(t, 6): k for k, t in enumerate(rec["robot_time"])}
    t_log, q_log = series["/iiwa/joints/q"]
    hits = [by_time[round(t, 6)] for t in t_log if round(t, 6) in by_time]
    assert len(hits) >= 0.8 * cycles / 10
    for t, q in zip(t_log, q_log, strict=True):
        k = by_time.get(round(t, 6))
        if k is not None:
            np.testing.assert_array_equal(np.array(q), rec["measured/q"][k])
    # the controller's velocity estimate moved while the posture task pulled the arm
    dq = np.array(series["/iiwa/joints/dq"][1])
    assert np.abs(dq).max() > 0.05
    # the acceleration energy ½ τᵀ M⁻¹ τ is positive while the posture task pulls
    assert max(v[0] for v in series["/iiwa/energy/acceleration"][1]) > 0.0
    # limits are drawn at the hardware values
    assert series["/iiwa/joints/q_max/6"][1][0] == [np.radians(175.0)]
    assert all(v == [4.0] for v in series["/iiwa/fri/session_state"][1][-5:])
