"""TSID on the benchmark's problem, closed loop at 1 kHz; prints its timings as one JSON line.

Runs in TSID's own virtual environment (``tools/peers/setup_tsid.sh``), started by
``tools/bench_suite.py`` as a subprocess with one JSON argument; it imports nothing of the
project (the project's pinocchio is another major version). The problem is the one DCTS solves
in the suite: an end-effector position task tracking a circle (``TaskSE3Equality`` with the
translation mask, weight 1), a joint posture (``TaskJointPosture``, weight ``posture_weight``,
both in the cost), joint position/velocity/acceleration bounds (``TaskJointPosVelAccBounds``,
a hard constraint) and torque bounds (``TaskActuationBounds``, a hard constraint), solved by
``SolverHQuadProgFast`` (eiquadprog) in ``InverseDynamicsFormulationAccForce``.

Timed per cycle (``total``): setting the reference sample, ``computeProblemData`` (TSID's model
update and the tasks), ``solve`` and ``getActuatorForces``; ``data`` and ``solve`` are the two
parts; ``cpu`` is the thread's CPU time of the same span (``time.thread_time_ns``, not
stretched by preemption on a loaded machine). The state is integrated with pinocchio's ABA
(semi-implicit Euler, not timed), with the same periodic push as the suite when ``push`` is set.

    <tsid-venv>/bin/python tools/peers/tsid_runner.py '{"urdf": "...", "q0": [...], ...}'
"""

from __future__ import annotations

import json
import math
import sys
import time
from typing import Any

import numpy as np
import pinocchio as pin
import tsid  # type: ignore[import-not-found,unused-ignore]


def run(cfg: dict[str, Any]) -> dict[str, Any]:
    """Run the closed loop of ``cfg`` and return its timings [µs] and a few outcomes."""
    robot = tsid.RobotWrapper(cfg["urdf"], [], False)
    model = robot.model()
    n = int(model.nv)
    dt = float(cfg["dt"])
    q = np.array(cfg["q0"], dtype=float)
    dq = np.zeros(n)
    form = tsid.InverseDynamicsFormulationAccForce("tsid", robot, False)
    form.computeProblemData(0.0, q, dq)
    data = form.data()
    kp, kq = float(cfg["stiffness"]), float(cfg["posture_stiffness"])
    ee = tsid.TaskSE3Equality("ee", robot, cfg["frame"])
    ee.setKp(kp * np.ones(6))
    ee.setKd(2.0 * math.sqrt(kp) * np.ones(6))
    ee.setMask(np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]))
    ee.useLocalFrame(False)
    form.addMotionTask(ee, 1.0, 1, 0.0)
    posture = tsid.TaskJointPosture("posture", robot)
    posture.setKp(kq * np.ones(n))
    posture.setKd(2.0 * math.sqrt(kq) * np.ones(n))
    form.addMotionTask(posture, float(cfg["posture_weight"]), 1, 0.0)
    bounds = tsid.TaskJointPosVelAccBounds("bounds", robot, dt, False)
    bounds.setPositionBounds(np.array(cfg["q_min"]), np.array(cfg["q_max"]))
    bounds.setVelocityBounds(np.array(cfg["v_max"]))
    bounds.setAccelerationBounds(np.array(cfg["a_max"]))
    form.addMotionTask(bounds, 1.0, 0, 0.0)
    act = tsid.TaskActuationBounds("torque", robot)
    tau_max = np.array(cfg["tau_max"])
    act.setBounds(-tau_max, tau_max)
    form.addActuationTask(act, 1.0, 0, 0.0)
    qp = tsid.SolverHQuadProgFast("qp")
    qp.resize(form.nVar, form.nEq, form.nIn)

    fid = model.getFrameId(cfg["frame"])
    H0 = robot.framePosition(data, fid)
    p0 = np.array(H0.translation)
    r, w = float(cfg["radius"]), float(cfg["omega"])
    centre = p0 - np.array([r, 0.0, 0.0])  # the circle in the x-z plane starts at p0
    sample = tsid.TrajectorySample(12, 6)
    pos = np.zeros(12)
    pos[3:] = np.asarray(H0.rotation).reshape(-1, order="F")
    vel, acc = np.zeros(6), np.zeros(6)
    ps = tsid.TrajectorySample(n)
    ps.value(q.copy())
    ps.derivative(np.zeros(n))
    ps.second_derivative(np.zeros(n))
    posture.setReference(ps)

    scratch = model.createData()
    push_scale = np.array(cfg["push_scale"], dtype=float)
    rng = np.random.default_rng(int(cfg.get("seed", 0)))
    tau_ext = np.zeros(n)
    warm, cycles = int(cfg["warm"]), int(cfg["cycles"])
    tot, t_data, t_solve, t_cpu = np.zeros(cycles), np.zeros(cycles), np.zeros(cycles), np.zeros(cycles)
    failures = 0
    err = np.zeros(cycles)
    clock, cpu = time.perf_counter_ns, time.thread_time_ns
    for k in range(warm + cycles):
        t = k * dt
        if cfg["push"] and k % 1000 == 0:
            tau_ext = rng.normal(0.0, 1.0, n) * push_scale
        if k % 1000 == 300:
            tau_ext = np.zeros(n)
        c, s = math.cos(w * t), math.sin(w * t)
        c0 = cpu()
        t0 = clock()
        # The reference keeps the frame's orientation of the last update (TSID's SE3 error is a
        # log6, whose translation part is the position error only without a rotation error); the
        # mask leaves the orientation free.
        if k:
            pos[3:] = ee.position[3:]
        pos[0], pos[1], pos[2] = centre[0] + r * c, centre[1], centre[2] + r * s
        vel[0], vel[2] = -r * w * s, r * w * c
        acc[0], acc[2] = -r * w * w * c, -r * w * w * s
        sample.value(pos)
        sample.derivative(vel)
        sample.second_derivative(acc)
        ee.setReference(sample)
        hqp = form.computeProblemData(t, q, dq)
        t1 = clock()
        sol = qp.solve(hqp)
        tau = form.getActuatorForces(sol)
        t2 = clock()
        c2 = cpu()
        if sol.status != 0:
            failures += 1
            tau = pin.rnea(model, scratch, q, dq, -10.0 * dq)
        ddq = pin.aba(model, scratch, q, dq, tau + tau_ext)
        q = q + dt * dq + 0.5 * dt * dt * ddq
        dq = dq + dt * ddq
        if k >= warm:
            i = k - warm
            tot[i], t_data[i], t_solve[i] = (t2 - t0) * 1e-3, (t1 - t0) * 1e-3, (t2 - t1) * 1e-3
            t_cpu[i] = (c2 - c0) * 1e-3
            err[i] = float(np.linalg.norm(ee.position_error[:3]))

    def st(x: np.ndarray) -> dict[str, float]:
        return {"p50": float(np.median(x)), "p99": float(np.percentile(x, 99)), "max": float(x.max())}

    return {
        "tsid": getattr(tsid, "__version__", "1.7.1"),
        "pinocchio": pin.__version__,
        "nv": n,
        "n_var": int(form.nVar),
        "n_eq": int(form.nEq),
        "n_in": int(form.nIn),
        "total": st(tot),
        "cpu": st(t_cpu),
        "data": st(t_data),
        "solve": st(t_solve),
        "failures": failures,
        "tracking_error_p50_m": float(np.median(err)),
        "tracking_error_max_m": float(err.max()),
    }


def main() -> None:
    print(json.dumps(run(json.loads(sys.argv[1]))))


if __name__ == "__main__":
    main()
