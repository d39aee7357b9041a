"""The benchmark suite: every solver against the numpy-OSC floor and TSID, scaling, geometry, bus.

Usage::

    .venv/bin/python tools/bench_suite.py --quick    # a subset, under a minute (0.8 s of motion a case)
    .venv/bin/python tools/bench_suite.py            # the full set, about 7 min
    .venv/bin/python tools/bench_suite.py --cpu 1 --out out/bench_suite_quiet   # a quiet machine

Prints markdown tables and writes ``suite.json``, ``suite.md``, ``scaling_dof.png`` and
``scaling_rows.png`` into ``--out`` (default ``out/bench_suite``). Not a test.

Per-cycle compute
    Every case is a closed loop at 1 kHz: the solver's total torque drives pinocchio's ABA
    (semi-implicit Euler; the integration is not timed), so the rows saturate as in a run. Timed
    per cycle: ``RobotModel.update`` + ``Solver.solve`` (tasks and constraints included); the first
    ``--warm`` cycles are dropped. A baseline (``np.dot`` of two 7×7 matrices into a buffer) is
    timed before every cycle and reported as ``×base`` = p50 / baseline p50 of the same run: the
    ratio moves much less with the machine's load than the µs do. The same span is also timed in
    the thread's CPU time (``time.thread_time_ns``, ``CPU p50``): on a loaded machine the wall time
    of a cycle includes the time the process was preempted, the CPU time does not; the ratios to
    the floor and to TSID are given on both (the tables show the CPU-time ratios).

Tasks (highest priority first)
    1 task: tcp position (OSC, K = 400 1/s², critically damped) tracking a circle of r = 0.12 m
    at 1 rad/s in the x-z plane that starts at the tcp; 2 tasks: + a joint posture (OSC,
    K = 25 1/s², holds the start posture); 3 tasks: tcp position, tcp orientation (hold, 3 rows,
    K = 400), joint posture.

Constraint rows (joint limits first)
    7: the joint limits (SJS rows: position with 5° margin, hardware velocity, 300°/s²
    acceleration); 9: + two Cartesian walls on the tcp close to the circle (a floor 0.08 m below
    the start, cutting the circle's bottom, and a side wall 0.04 m beside it: the case of
    issue 3); 14 and 30: + 5 and 21 more one-row slabs ``c₀ - d ≤ nᵀ p ≤ c₀ + d`` on points of
    the elbow and of links 3, 5, 6 and 7 (x, y and z, d from 0.15 m to 0.35 m around the start:
    a cell's fence, mostly inactive but computed every cycle). FIRAS takes the joint rows as its
    potential fields (position limits, ρ₀ = 10°, η = 3) and the Cartesian rows through its
    hierarchy's SJS loop. The QP solvers (weighted, strict, GHC, DCTS) also bound the torque by
    the robot's hardware limits; the projector solvers have no torque rows.

DOF scaling
    Synthetic serial chains of 7, 14 and 28 joints (``tools/synthetic_chain.py``; URDF and robot
    YAML written to a temporary folder), 2 tasks, the chain's joint limits + the two tcp walls
    (n + 2 rows); the floor and TSID on the same chains.

Floor and peer
    ``tools/peers/osc_floor.py``: one OSC task and a dynamically consistent null-space posture in
    numpy with pinocchio's terms (the floor of the projector solvers; the
    classic ``Nᵀ M q̈₀`` posture, checked here against RNEA; its tcp acceleration equals the
    augmented projector's, the null-space motion differs). ``tools/peers/tsid_runner.py``: TSID
    (own venv, ``tools/peers/setup_tsid.sh``) on the equivalent of the 2-task, 7-row case:
    end-effector position task + posture + joint position/velocity/acceleration bounds + torque
    bounds, the same circle, gains and limits, closed loop through its own pinocchio's ABA.

Geometry and bus
    ``tools/bench_geometry.py`` run as it is (its broad-phase line); the bus round trip of the
    project's Zenoh layer beside a raw-UDP ping-pong (``tools/bench_cell.py``'s floors, 450 B,
    paced at 1 kHz, driver and controller ends on two CPUs).

The machine's load (``uptime``) is printed and stored at the start and the end. On a shared
machine compare medians and ratios; p99 and max of a loaded machine are scheduling.
"""

from __future__ import annotations

import argparse
import gc
import importlib.util
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TOOLS = ROOT / "tools"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(TOOLS))

from peers.osc_floor import OscFloor  # noqa: E402
from synthetic_chain import start_posture, write_chain  # noqa: E402

from service.config.robot import load_robot_config  # noqa: E402
from service.constraints.base import Constraint  # noqa: E402
from service.constraints.joint_limits import DEFAULT_JOINT_ACCELERATION  # noqa: E402
from service.errors import PhriError  # noqa: E402
from service.model.robot_model import RobotModel  # noqa: E402
from service.solvers.base import Solver  # noqa: E402
from service.tasks.base import Task  # noqa: E402

IIWA = ROOT / "configs" / "robots" / "iiwa14" / "robot.yaml"
Q0_IIWA = np.array([0.3, 0.6, -0.2, -1.3, 0.2, 0.9, 0.1])
DT = 1e-3
RADIUS, OMEGA = 0.12, 1.0
K_TASK, K_POSTURE = 400.0, 25.0
MARGIN = math.radians(5.0)
PUSH = np.array([4.0, 4.0, 2.0, 2.0, 0.3, 0.1, 0.03])  # scale of a person's push [Nm] (--push)
SOLVERS = ("successive", "augmented", "firas", "qp_weighted", "qp_strict", "ghc", "dcts")
LABELS = {
    "successive": "successive + SJS",
    "augmented": "augmented + SJS",
    "firas": "FIRAS (augmented)",
    "qp_weighted": "weighted QP (MD)",
    "qp_strict": "strict QP (MD)",
    "ghc": "GHC (MD)",
    "dcts": "DCTS",
}
FAR_FRAMES = ("elbow", "iiwa_link_3", "iiwa_link_5", "iiwa_link_6", "iiwa_link_7")
clock = time.perf_counter_ns
cpu_clock = time.thread_time_ns


# ----------------------------------------------------------------------------- helpers


def load_now() -> dict[str, Any]:
    """The machine's load: ``uptime`` and the load averages."""
    try:
        up = subprocess.run(["uptime"], capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        up = ""
    la = os.getloadavg()
    return {"uptime": up, "loadavg": list(la), "cpus": os.cpu_count(), "time": time.strftime("%F %T")}


def git_state() -> str:
    """The tree measured: HEAD's short hash, and whether service/ has uncommitted changes."""
    try:
        head = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "service"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + (" (service/ modified)" if dirty else "")


def stats(x: np.ndarray) -> dict[str, float]:
    if x.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    return {"p50": float(np.median(x)), "p99": float(np.percentile(x, 99)), "max": float(x.max())}


def push_scale(n: int) -> np.ndarray:
    """`PUSH` spread over ``n`` joints (base to tip)."""
    return np.asarray(np.interp(np.linspace(0.0, 1.0, n), np.linspace(0.0, 1.0, PUSH.size), PUSH))


def task_configs(n_tasks: int) -> list[dict[str, Any]]:
    """The task stack of 1, 2 or 3 tasks (see the module docstring)."""
    circle = {"kind": "circle", "radius": RADIUS, "plane": "xz", "angular_speed": OMEGA}
    tcp = {
        "kind": "cartesian_position",
        "name": "tcp",
        "frame": "tcp",
        "stiffness": K_TASK,
        "reference": circle,
    }
    posture = {"kind": "joint_posture", "name": "posture", "stiffness": K_POSTURE}
    orient = {"kind": "orientation", "name": "orientation", "frame": "tcp", "stiffness": K_TASK}
    if n_tasks == 1:
        return [tcp]
    if n_tasks == 2:
        return [tcp, posture]
    if n_tasks == 3:
        return [tcp, orient, posture]
    raise SystemExit(f"tasks: expected 1, 2 or 3, got {n_tasks}")


def wall_configs(model: RobotModel, q0: np.ndarray, count: int) -> list[dict[str, Any]]:
    """``count`` one-row Cartesian constraints: the tcp floor and side wall, then far slabs."""
    snap = model.update(q0, np.zeros(model.nv))
    p0 = np.array(snap.frame("tcp").p)
    near: list[dict[str, Any]] = [
        {
            "kind": "cartesian_wall",
            "name": "floor",
            "frame": "tcp",
            "axis": "z",
            "min": float(p0[2]) - 0.08,
            "acceleration_max": 2.0,
            "velocity_max": 1.0,
        },
        {
            "kind": "cartesian_wall",
            "name": "side",
            "frame": "tcp",
            "axis": "y",
            "max": float(p0[1]) + 0.04,
            "acceleration_max": 2.0,
            "velocity_max": 1.0,
        },
    ]
    out = near[:count]
    k = 0
    while len(out) < count:
        frame = FAR_FRAMES[k % len(FAR_FRAMES)]
        axis = "xyz"[(k // len(FAR_FRAMES)) % 3]
        point = [0.0, 0.0, 0.05] if k < 3 * len(FAR_FRAMES) else [0.0, 0.06, 0.1]
        if not model.model.existFrame(model.resolve_frame(frame)):
            raise SystemExit(f"far walls: frame {frame!r} not in the model (only the iiwa has them)")
        model.track_frame(frame)
        fs = model.update(q0, np.zeros(model.nv)).frame(frame)
        c0 = float((np.asarray(fs.R) @ np.array(point) + np.asarray(fs.p))["xyz".index(axis)])
        d = 0.15 + 0.2 * (len(out) - 2) / 21.0
        out.append(
            {
                "kind": "cartesian_wall",
                "name": f"fence{len(out)}",
                "frame": frame,
                "point": point,
                "axis": axis,
                "min": c0 - d,
                "max": c0 + d,
                "acceleration_max": 2.0,
                "velocity_max": 1.0,
            }
        )
        k += 1
    return out


def solver_config(kind: str, model: RobotModel) -> dict[str, Any]:
    tau = [float(t) for t in model.tau_max]
    if kind in ("successive", "augmented"):
        return {"kind": kind}
    if kind == "firas":
        return {
            "kind": "firas",
            "position_min": (np.asarray(model.q_min) + MARGIN).tolist(),
            "position_max": (np.asarray(model.q_max) - MARGIN).tolist(),
            "critical_distance": math.radians(10.0),
            "eta": 3.0,
        }
    return {"kind": kind, "torque_max": tau}


def build_case(
    robot: Path, q0: np.ndarray, n_tasks: int, n_walls: int, kind: str
) -> tuple[RobotModel, list[Task], list[Constraint], Solver]:
    """A fresh model, tasks, constraints and solver of one case (built from their configs)."""
    from pydantic import TypeAdapter

    from service.constraints.factory import ConstraintConfig, build_constraint
    from service.solvers.factory import SolverConfig, build_solver
    from service.tasks.factory import TaskConfig, build_task

    model = RobotModel(load_robot_config(robot))
    walls = wall_configs(model, q0, n_walls)
    cons_cfg: list[dict[str, Any]] = [{"kind": "joint_limits", "position_margin": MARGIN}, *walls]
    tasks = [
        build_task(c, model) for c in TypeAdapter(list[TaskConfig]).validate_python(task_configs(n_tasks))
    ]
    cons = [build_constraint(c, model) for c in TypeAdapter(list[ConstraintConfig]).validate_python(cons_cfg)]
    cfg = TypeAdapter(SolverConfig).validate_python(solver_config(kind, model))
    solver_cons = [c for c in cons if c.name != "joint_limits"] if kind == "firas" else cons
    return model, tasks, cons, build_solver(cfg, model.nv, tasks, solver_cons)


def closed_loop(
    model: RobotModel, solver: Solver, tasks: list[Task], q0: np.ndarray, cycles: int, warm: int, push: bool
) -> dict[str, Any]:
    """Closed loop through ABA; per cycle the baseline and model update + solve are timed [µs]."""
    n = model.nv
    q, dq = q0.copy(), np.zeros(n)
    snap = model.update(q, dq, 0.0)
    for task in tasks:
        task.reset(snap, 0.0)
    rng = np.random.default_rng(0)
    scale = push_scale(n)
    tau_ext = np.zeros(n)
    A, B = np.random.default_rng(1).random((7, 7)), np.zeros((7, 7))
    total, upd, base, cpu = np.zeros(cycles), np.zeros(cycles), np.zeros(cycles), np.zeros(cycles)
    active = np.zeros(cycles)
    scaled = stops = failures = 0
    release = getattr(solver, "release_stop", None)
    first_error = ""
    gc.collect()
    for k in range(warm + cycles):
        if push and k % 1000 == 0:
            tau_ext = rng.normal(0.0, 1.0, n) * scale
        if k % 1000 == 300:
            tau_ext = np.zeros(n)
        t = k * DT
        b0 = clock()
        np.dot(A, A, out=B)
        c0 = cpu_clock()
        t0 = clock()
        snap = model.update(q, dq, t)
        t1 = clock()
        try:
            res = solver.solve(snap, t, DT, tau_ext)
            tau = res.tau
            ok = True
        except PhriError as exc:  # as the controller's fallback: brake with τ = g - D M q̇
            if not first_error:
                first_error = f"cycle {k}: {type(exc).__name__}: {exc}"
            tau = np.asarray(snap.g) - np.asarray(snap.M) @ (10.0 * dq)
            ok = False
        t2 = clock()
        c2 = cpu_clock()
        if k >= warm:
            i = k - warm
            base[i], upd[i], total[i] = (t0 - b0) * 1e-3, (t1 - t0) * 1e-3, (t2 - t0) * 1e-3
            cpu[i] = (c2 - c0) * 1e-3
            if ok:
                active[i] = float(res.diag.active.sum())
                scaled += int(bool((res.diag.scaling < 1.0 - 1e-6).any()))
                stops += int(res.diag.stopped)
            else:
                failures += 1
        if ok and res.diag.stopped and release is not None:
            release()
        ddq = model.forward_dynamics(q, dq, tau + tau_ext)
        q = q + DT * dq + 0.5 * DT**2 * ddq
        dq = dq + DT * ddq
    s = stats(total)
    b50 = float(np.median(base))
    return {
        **s,
        "base_p50": b50,
        "x_base": s["p50"] / b50,
        "update": stats(upd),
        "cpu": stats(cpu),
        "active_rows_mean": float(active.mean()),
        "active_cycles": float((active > 0).mean()),
        "scaled_cycles": scaled / cycles,
        "stops": stops,
        "failures": failures,
        "first_error": first_error,
        "cycles": cycles,
    }


def circle_ref(p0: np.ndarray, t: float, xd: np.ndarray, dxd: np.ndarray, ddxd: np.ndarray) -> None:
    """The tasks' circle (x-z plane, starting at ``p0``) at time ``t``, into the buffers."""
    c, s = math.cos(OMEGA * t), math.sin(OMEGA * t)
    xd[0], xd[1], xd[2] = p0[0] - RADIUS + RADIUS * c, p0[1], p0[2] + RADIUS * s
    dxd[0], dxd[2] = -RADIUS * OMEGA * s, RADIUS * OMEGA * c
    ddxd[0], ddxd[2] = -RADIUS * OMEGA**2 * c, -RADIUS * OMEGA**2 * s


def floor_loop(robot: Path, q0: np.ndarray, cycles: int, warm: int) -> dict[str, Any]:
    """The numpy-OSC floor in the same closed loop (reference, model terms and OSC timed)."""
    model = RobotModel(load_robot_config(robot))
    n = model.nv
    floor = OscFloor(
        model.model, model.resolve_frame("tcp"), stiffness=K_TASK, posture_stiffness=K_POSTURE, posture=q0
    )
    p0 = np.array(model.update(q0, np.zeros(n)).frame("tcp").p)
    xd, dxd, ddxd = np.zeros(3), np.zeros(3), np.zeros(3)
    q, dq = q0.copy(), np.zeros(n)
    A, B = np.random.default_rng(1).random((7, 7)), np.zeros((7, 7))
    total, base, cpu = np.zeros(cycles), np.zeros(cycles), np.zeros(cycles)
    gc.collect()
    for k in range(warm + cycles):
        b0 = clock()
        np.dot(A, A, out=B)
        c0 = cpu_clock()
        t0 = clock()
        circle_ref(p0, k * DT, xd, dxd, ddxd)
        tau = floor.step(q, dq, xd, dxd, ddxd)
        t1 = clock()
        c1 = cpu_clock()
        if k >= warm:
            base[k - warm], total[k - warm] = (t0 - b0) * 1e-3, (t1 - t0) * 1e-3
            cpu[k - warm] = (c1 - c0) * 1e-3
        ddq = model.forward_dynamics(q, dq, tau)
        q = q + DT * dq + 0.5 * DT**2 * ddq
        dq = dq + DT * ddq
    s = stats(total)
    b50 = float(np.median(base))
    return {**s, "base_p50": b50, "x_base": s["p50"] / b50, "cpu": stats(cpu), "cycles": cycles}


def floor_check(robot: Path, q0: np.ndarray, samples: int = 20) -> dict[str, float]:
    """The floor against independent computations on random states (hold references).

    ``tau_vs_rnea``: largest |τ_floor - RNEA(q, q̇, J̄ a + N q̈₀)| [Nm], with ``J̄ = M⁻¹Jᵀ(JM⁻¹Jᵀ)⁻¹``,
    ``N = I - J̄ J`` and ``q̈₀`` the posture's acceleration (numpy inverses, pinocchio's RNEA);
    ``task_vs_augmented``: largest difference [m/s²] of the tcp acceleration ``J q̈ + J̇ q̇`` the
    floor and the augmented projector (same two tasks, no constraints) produce. The two differ in
    the null space: Algorithm 1 realises the posture by its augmented projected Jacobian, the
    floor by the classic ``Nᵀ M q̈₀``.
    """
    from pydantic import TypeAdapter

    from service.solvers.augmented import AugmentedProjectorSolver
    from service.tasks.factory import TaskConfig, build_task

    model = RobotModel(load_robot_config(robot))
    n = model.nv
    cfgs = task_configs(2)
    cfgs[0] = {k: v for k, v in cfgs[0].items() if k != "reference"}  # hold the start position
    tasks = [build_task(c, model) for c in TypeAdapter(list[TaskConfig]).validate_python(cfgs)]
    solver = AugmentedProjectorSolver(n, tasks, [])
    floor = OscFloor(
        model.model, model.resolve_frame("tcp"), stiffness=K_TASK, posture_stiffness=K_POSTURE, posture=q0
    )
    snap = model.update(q0, np.zeros(n), 0.0)
    p0 = np.array(snap.frame("tcp").p)
    for t in tasks:
        t.reset(snap, 0.0)
    rng = np.random.default_rng(3)
    worst_tau = worst_acc = 0.0
    zero = np.zeros(3)
    kd, kqd = 2.0 * math.sqrt(K_TASK), 2.0 * math.sqrt(K_POSTURE)
    for _ in range(samples):
        q = q0 + rng.uniform(-0.2, 0.2, n)
        dq = rng.uniform(-0.5, 0.5, n)
        s = model.update(q, dq, 0.0)
        fs = s.frame("tcp")
        J, dJdq = np.array(fs.J[:3]), np.array(fs.dJdq[:3])
        M, h = np.array(s.M), np.array(s.nu) + np.array(s.g)
        tau_p = solver.solve(s, 0.0, DT, np.zeros(n)).tau.copy()
        tau_f = floor.step(q, dq, p0, zero, zero).copy()
        Minv = np.linalg.inv(M)
        Jbar = Minv @ J.T @ np.linalg.inv(J @ Minv @ J.T)
        a = K_TASK * (p0 - np.array(fs.p)) - kd * (J @ dq) - dJdq
        ddq0 = K_POSTURE * (q0 - q) - kqd * dq
        ddq = Jbar @ a + (np.eye(n) - Jbar @ J) @ ddq0
        worst_tau = max(worst_tau, float(np.abs(tau_f - model.inverse_dynamics(q, dq, ddq)).max()))
        acc_p = J @ np.linalg.solve(M, tau_p - h)
        acc_f = J @ np.linalg.solve(M, tau_f - h)
        worst_acc = max(worst_acc, float(np.abs(acc_p - acc_f).max()))
    return {"tau_vs_rnea_Nm": worst_tau, "task_vs_augmented_m_s2": worst_acc}


def tsid_python(arg: str | None) -> Path | None:
    for cand in ([arg] if arg else []) + ["/tmp/tsid-venv/bin/python", str(ROOT / ".venv-tsid/bin/python")]:
        if cand and Path(cand).is_file():
            return Path(cand)
    return None


def tsid_loop(py: Path | None, robot: Path, q0: np.ndarray, cycles: int, warm: int) -> dict[str, Any]:
    """TSID on the 2-task, joint-row problem of ``robot`` (subprocess in TSID's venv)."""
    if py is None:
        return {"error": "no TSID venv (run: bash tools/peers/setup_tsid.sh)"}
    rc = load_robot_config(robot)
    model = RobotModel(rc)
    cfg = {
        "urdf": str(rc.urdf),
        "frame": model.resolve_frame("tcp"),
        "q0": q0.tolist(),
        "dt": DT,
        "stiffness": K_TASK,
        "posture_stiffness": K_POSTURE,
        "posture_weight": 1e-3,
        "q_min": (np.asarray(model.q_min) + MARGIN).tolist(),
        "q_max": (np.asarray(model.q_max) - MARGIN).tolist(),
        "v_max": np.asarray(model.dq_max).tolist(),
        "a_max": [DEFAULT_JOINT_ACCELERATION] * model.nv,
        "tau_max": np.asarray(model.tau_max).tolist(),
        "radius": RADIUS,
        "omega": OMEGA,
        "push": False,
        "push_scale": push_scale(model.nv).tolist(),
        "warm": warm,
        "cycles": cycles,
    }
    env = dict(os.environ)
    prefix = next(py.parent.parent.glob("lib/python3*/site-packages/cmeel.prefix/lib"), None)
    if prefix is not None:
        env["LD_LIBRARY_PATH"] = f"{prefix}:{env.get('LD_LIBRARY_PATH', '')}".rstrip(":")
    cmd = [str(py), str(TOOLS / "peers" / "tsid_runner.py"), json.dumps(cfg)]
    try:
        cp = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    except (OSError, subprocess.SubprocessError) as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}
    lines = [ln for ln in cp.stdout.splitlines() if ln.startswith("{")]
    if cp.returncode != 0 or not lines:
        return {
            "error": f"exit {cp.returncode}: {cp.stderr.strip().splitlines()[-1:]}"
            if cp.stderr
            else f"exit {cp.returncode}"
        }
    out: dict[str, Any] = json.loads(lines[-1])
    out.update(out.pop("total"))
    return out


def geometry(cycles: int) -> dict[str, Any]:
    """Run ``tools/bench_geometry.py`` and keep its numbers."""
    cmd = [sys.executable, str(TOOLS / "bench_geometry.py"), "--cycles", str(cycles)]
    try:
        cp = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    except (OSError, subprocess.SubprocessError) as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}
    rows = []
    for line in cp.stdout.splitlines():  # lines with "key=value" tokens and p50=/p99=/max= in µs
        fields = dict(f.split("=", 1) for f in line.split() if "=" in f)
        if "p50" not in fields:
            continue
        label = " ".join(f"{k}={fields[k]}" for k in ("narrow", "broad", "broad_phase") if k in fields)

        def num(key: str, fields: dict[str, str] = fields) -> float:
            try:
                return float(fields.get(key, "nan").rstrip(",;"))
            except ValueError:
                return math.nan

        rows.append(
            {
                "label": label,
                "pairs": num("pairs"),
                "p50": num("p50"),
                "p99": num("p99"),
                "max": num("max"),
                "line": line.strip(),
            }
        )
    if not rows:
        return {"error": f"exit {cp.returncode}: {cp.stderr.strip()[-300:]}"}
    return {"runs": rows}


def bus(seconds: float) -> dict[str, Any]:
    """Zenoh round trip of the project's bus layer beside raw UDP (``tools/bench_cell.py``)."""
    spec = importlib.util.spec_from_file_location("bench_cell", TOOLS / "bench_cell.py")
    if spec is None or spec.loader is None:
        return {"error": "tools/bench_cell.py not importable"}
    bc = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(bc)
        drv, ctl, spin, rt = bc.placement_cpus("split")
        out: dict[str, Any] = {"placement": "split", "payload_bytes": bc.PAYLOAD, "seconds": seconds}
        with tempfile.TemporaryDirectory(prefix="bench_suite_bus_") as tmp:
            for kind in ("udp", "zenoh"):
                out[kind] = bc.run_floor(kind, drv, ctl, spin, rt, seconds, Path(tmp))
        out["x_udp"] = out["zenoh"]["p50"] / out["udp"]["p50"]
        return out
    except Exception as exc:  # report any failure of the child processes
        return {"error": f"{type(exc).__name__}: {exc}"}


def paired_rounds(py: Path | None, rounds: int, cycles: int, warm: int, push: bool) -> dict[str, Any]:
    """The two ratio checks measured side by side, round after round (the load drifts slowly).

    Each round runs the floor, augmented + SJS (2 tasks, 9 rows), TSID and DCTS (2 tasks, 7 rows)
    one after the other on the iiwa; per round the p50 ratios augmented / floor and DCTS / TSID
    (wall and CPU time); the result is the median over the rounds and their range.
    """
    per: dict[str, list[float]] = {
        k: [] for k in ("aug_floor", "aug_floor_cpu", "dcts_tsid", "dcts_tsid_cpu")
    }
    for _ in range(rounds):
        fl = floor_loop(IIWA, Q0_IIWA, cycles, warm)
        model, tasks, _, solver = build_case(IIWA, Q0_IIWA, 2, 2, "augmented")
        aug = closed_loop(model, solver, tasks, Q0_IIWA, cycles, warm, push)
        tr = tsid_loop(py, IIWA, Q0_IIWA, cycles, warm)
        model, tasks, _, solver = build_case(IIWA, Q0_IIWA, 2, 0, "dcts")
        dc = closed_loop(model, solver, tasks, Q0_IIWA, cycles, warm, push)
        per["aug_floor"].append(aug["p50"] / fl["p50"])
        per["aug_floor_cpu"].append(aug["cpu"]["p50"] / fl["cpu"]["p50"])
        if "p50" in tr:
            per["dcts_tsid"].append(dc["p50"] / tr["p50"])
            per["dcts_tsid_cpu"].append(dc["cpu"]["p50"] / tr["cpu"]["p50"])
    out: dict[str, Any] = {"rounds": rounds, "cycles": cycles, "per_round": per}
    for k, v in per.items():
        out[k] = float(np.median(v)) if v else math.nan
        out[k + "_range"] = [float(min(v)), float(max(v))] if v else []
    return out


# ----------------------------------------------------------------------------- report


def fmt(x: float, digits: int = 0) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


class Markdown:
    """Collects the printed report (also written to ``suite.md``)."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def __call__(self, text: str = "") -> None:
        print(text, flush=True)
        self.lines.append(text)


def _value(r: dict[str, Any], key: str) -> float:
    """``key`` of a run: ``p50``/``p99`` (wall) or ``cpu_p50``/``cpu_p99`` (thread CPU time) [µs]."""
    if key.startswith("cpu_"):
        return float(r["cpu"][key[4:]]) if "cpu" in r else math.nan
    return float(r.get(key, math.nan))


def plot(res: dict[str, Any], out: Path) -> list[str]:
    """The scaling plots: cost vs DOF (CPU-time and wall p50) and vs constraint rows (CPU-time p50)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    files = []
    colors = dict(zip(SOLVERS, plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False))
    load = f"load average {res['load_start']['loadavg'][0]:.1f} on {res['load_start']['cpus']} CPUs"
    titles = {"cpu_p50": "CPU-time p50", "p50": "wall-time p50", "cpu_p99": "CPU-time p99", "p99": "wall p99"}
    dof = res.get("dof", {})
    if dof:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
        ns = sorted({r["nv"] for r in dof["runs"]})
        for ax, key in zip(axes, ("cpu_p50", "p50"), strict=True):
            for kind in SOLVERS:
                pts = [(r["nv"], _value(r, key)) for r in dof["runs"] if r["solver"] == kind]
                if pts:
                    ax.plot(*zip(*pts, strict=True), "o-", color=colors[kind], label=LABELS[kind])
            for name, style in (("floor", "k--"), ("tsid", "k:")):
                pts = [(r["nv"], _value(r, key)) for r in dof.get(name, []) if "p50" in r]
                if pts:
                    ax.plot(
                        *zip(*pts, strict=True),
                        style,
                        marker="s",
                        label="numpy-OSC floor" if name == "floor" else "TSID 1.7.1",
                    )
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xticks(ns, [str(n) for n in ns])
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_xlabel("joints n (synthetic serial chain)")
            ax.set_ylabel(f"{titles[key]}, model update + solve [µs]")
            ax.set_title(f"cost vs DOF ({titles[key]}; 2 tasks, n + 2 rows)", fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
        axes[0].legend(fontsize=7, loc="upper left")
        fig.suptitle(load, fontsize=8)
        fig.tight_layout()
        path = out / "scaling_dof.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(str(path))
    grid = res.get("grid", [])
    if grid:
        tasks = sorted({r["tasks"] for r in grid})
        width = 4.2 * len(tasks) + 2.8
        fig, axes = plt.subplots(1, len(tasks), figsize=(width, 4.4), squeeze=False)
        for ax, nt in zip(axes[0], tasks, strict=True):
            for kind in SOLVERS:
                pts = sorted(
                    (r["rows"], _value(r, "cpu_p50"))
                    for r in grid
                    if r["solver"] == kind and r["tasks"] == nt
                )
                if pts:
                    ax.plot(*zip(*pts, strict=True), "o-", color=colors[kind], label=LABELS[kind])
            if "p50" in res.get("floor", {}):
                ax.axhline(
                    _value(res["floor"], "cpu_p50"),
                    color="k",
                    ls="--",
                    label="numpy-OSC floor (2 tasks, no rows)",
                )
            if "p50" in res.get("tsid", {}):
                ax.plot(
                    [7], [_value(res["tsid"], "cpu_p50")], "ks", label="TSID (2 tasks, 7 joint rows + torque)"
                )
            rows = sorted({r["rows"] for r in grid})
            ax.set_xscale("log")
            ax.set_xticks(rows, [str(r) for r in rows])
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_yscale("log")
            ax.set_xlabel("constraint rows (7 joint + Cartesian)")
            ax.set_ylabel("CPU-time p50 per cycle, model update + solve [µs]", fontsize=8)
            ax.set_title(f"iiwa 14, {nt} task{'s' if nt > 1 else ''}")
            ax.grid(True, which="both", alpha=0.3)
        handles, labels = axes[0][-1].get_legend_handles_labels()
        fig.legend(handles, labels, loc="center right", fontsize=7)
        fig.suptitle(load, fontsize=8)
        fig.tight_layout(rect=(0.0, 0.0, 1.0 - 2.7 / width, 1.0))
        path = out / "scaling_rows.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(str(path))
    return files


# ----------------------------------------------------------------------------- main


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--quick", action="store_true", help="a subset: 2 tasks, 7/9/30 rows, 7/14 DOF, short runs"
    )
    ap.add_argument(
        "--cycles", type=int, default=None, help="timed cycles per case (default 3000, quick 600)"
    )
    ap.add_argument("--warm", type=int, default=None, help="untimed first cycles (default 300, quick 200)")
    ap.add_argument("--solvers", default=",".join(SOLVERS), help="comma-separated solver kinds")
    ap.add_argument("--cpu", type=int, default=None, help="pin this process to a CPU")
    ap.add_argument("--push", action="store_true", help="a person pushes for 0.3 s every second (not TSID)")
    ap.add_argument(
        "--skip", default="", help="comma-separated parts to skip: grid,dof,tsid,pairs,geometry,bus"
    )
    ap.add_argument("--tsid-python", default=None, help="python of TSID's venv (default /tmp/tsid-venv)")
    ap.add_argument(
        "--bus-seconds", type=float, default=None, help="seconds per bus floor (default 10, quick 3)"
    )
    ap.add_argument(
        "--rounds", type=int, default=None, help="paired rounds of the ratio checks (default 5, quick 3)"
    )
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_suite")
    ap.add_argument(
        "--plot-only", type=Path, default=None, help="redraw the plots of a suite.json into --out"
    )
    args = ap.parse_args()
    if args.plot_only is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        print("\n".join(plot(json.loads(args.plot_only.read_text()), args.out)))
        return 0
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    quick = args.quick
    cycles = args.cycles or (600 if quick else 3000)
    warm = args.warm if args.warm is not None else (200 if quick else 300)
    solvers = [s for s in args.solvers.split(",") if s]
    unknown = set(solvers) - set(SOLVERS)
    if unknown:
        raise SystemExit(f"--solvers: unknown {sorted(unknown)}; expected some of {list(SOLVERS)}")
    skip = {s for s in args.skip.split(",") if s}
    rounds = args.rounds or (3 if quick else 5)
    task_set = (2,) if quick else (1, 2, 3)
    row_set = (7, 9, 30) if quick else (7, 9, 14, 30)
    dof_set = (7, 14) if quick else (7, 14, 28)
    args.out.mkdir(parents=True, exist_ok=True)
    py_tsid = tsid_python(args.tsid_python)
    md = Markdown()
    res: dict[str, Any] = {
        "load_start": load_now(),
        "config": {
            "quick": quick,
            "cycles": cycles,
            "warm": warm,
            "cpu": args.cpu,
            "push": args.push,
            "solvers": solvers,
            "rounds": rounds,
            "tasks": task_set,
            "rows": row_set,
            "dof": dof_set,
            "python": sys.version.split()[0],
            "git": git_state(),
            "argv": sys.argv[1:],
        },
    }
    md(f"# Benchmark suite ({'quick' if quick else 'full'})")
    md()
    md(
        f"load at start: `{res['load_start']['uptime']}` ({res['load_start']['cpus']} CPUs); cpu pinned: "
        f"{args.cpu}; {cycles} timed cycles per case after {warm}; push: {args.push}; "
        f"tree {res['config']['git']}"
    )
    md()

    # floors and peer on the iiwa
    md("## Floor and peer (iiwa 14, 2 tasks: tcp circle + posture)")
    md()
    check = floor_check(IIWA, Q0_IIWA)
    res["floor_check"] = check
    res["floor"] = floor_loop(IIWA, Q0_IIWA, cycles, warm)
    res["tsid"] = {"error": "skipped"} if "tsid" in skip else tsid_loop(py_tsid, IIWA, Q0_IIWA, cycles, warm)
    f, ts = res["floor"], res["tsid"]
    md("| peer | p50 [µs] | p99 [µs] | max [µs] | CPU p50 [µs] | CPU p99 [µs] | note |")
    md("|---|---|---|---|---|---|---|")
    md(
        f"| numpy-OSC floor (pinocchio terms + numpy, no rows) | {fmt(f['p50'], 1)} | {fmt(f['p99'], 1)} "
        f"| {fmt(f['max'])} | {fmt(f['cpu']['p50'], 1)} | {fmt(f['cpu']['p99'], 1)} "
        f"| ×base {fmt(f['x_base'], 1)}; τ = RNEA(J̄ a + N q̈₀) within {check['tau_vs_rnea_Nm']:.1e} Nm; "
        f"tcp acceleration = augmented projector's within {check['task_vs_augmented_m_s2']:.1e} m/s² |"
    )
    if "error" in ts:
        md(f"| TSID | – | – | – | – | – | not run: {ts['error']} |")
    else:
        md(
            f"| TSID {ts['tsid']} (pinocchio {ts['pinocchio']}, eiquadprog) | {fmt(ts['p50'], 1)} "
            f"| {fmt(ts['p99'], 1)} | {fmt(ts['max'])} | {fmt(ts['cpu']['p50'], 1)} "
            f"| {fmt(ts['cpu']['p99'], 1)} | {ts['n_var']} variables, {ts['n_in']} inequalities; "
            f"problem data p50 {fmt(ts['data']['p50'], 1)}, solve p50 {fmt(ts['solve']['p50'], 1)}; "
            f"failed cycles {ts['failures']}; tracking error p50 {1e3 * ts['tracking_error_p50_m']:.2f} mm |"
        )
    md()
    f_cpu = f["cpu"]["p50"]
    ts_cpu = ts["cpu"]["p50"] if "cpu" in ts else math.nan

    def ratios(r: dict[str, Any], fl: dict[str, Any], tr: dict[str, Any]) -> None:
        """Wall and CPU-time p50 ratios of a run to the floor and to TSID of the same robot."""
        r["x_floor"] = r["p50"] / fl["p50"]
        r["x_floor_cpu"] = r["cpu"]["p50"] / fl["cpu"]["p50"]
        r["x_tsid"] = r["p50"] / tr["p50"] if "p50" in tr else math.nan
        r["x_tsid_cpu"] = r["cpu"]["p50"] / tr["cpu"]["p50"] if "cpu" in tr else math.nan

    # the grid
    grid: list[dict[str, Any]] = []
    if "grid" not in skip:
        md("## Per-cycle compute on the iiwa 14 (closed loop, model update + solve)")
        md()
        md(
            f"Ratios: ×base = wall p50 / interleaved baseline p50; ×floor and ×TSID on the CPU-time p50 "
            f"(floor {fmt(f_cpu, 1)} µs, TSID {fmt(ts_cpu, 1)} µs), wall-time ratios in the JSON."
        )
        md()
        md(
            "| solver | tasks | rows | p50 [µs] | p99 [µs] | max [µs] | CPU p50 [µs] | CPU p99 [µs] | ×base "
            "| ×floor | ×TSID | model p50 [µs] "
            "| active rows (mean) | cycles with active rows | cycles with s < 1 | stops | failed |"
        )
        md("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for nt in task_set:
            for rows in row_set:
                for kind in solvers:
                    model, tasks, _, solver = build_case(IIWA, Q0_IIWA, nt, rows - 7, kind)
                    r = closed_loop(model, solver, tasks, Q0_IIWA, cycles, warm, args.push)
                    r.update(solver=kind, tasks=nt, rows=rows, task_rows=sum(t.dim for t in tasks))
                    ratios(r, f, ts)
                    grid.append(r)
                    md(
                        f"| {LABELS[kind]} | {nt} | {rows} | {fmt(r['p50'])} | {fmt(r['p99'])} "
                        f"| {fmt(r['max'])} | {fmt(r['cpu']['p50'])} | {fmt(r['cpu']['p99'])} "
                        f"| {fmt(r['x_base'])} | {fmt(r['x_floor_cpu'], 1)} | {fmt(r['x_tsid_cpu'], 1)} "
                        f"| {fmt(r['update']['p50'], 1)} | {fmt(r['active_rows_mean'], 2)} "
                        f"| {100 * r['active_cycles']:.0f} % | {100 * r['scaled_cycles']:.0f} % "
                        f"| {r['stops']} | {r['failures']} |"
                    )
        md()
        failed = [r for r in grid if r["failures"]]
        if failed:
            md(
                "Failed cycles (the solver raised; the loop braked with τ = g - 10 M q̇, "
                "the controller's fallback):"
            )
            md()
            for r in failed:
                md(
                    f"- {LABELS[r['solver']]}, {r['tasks']} tasks, {r['rows']} rows: {r['failures']}; "
                    f"first at {r['first_error']}"
                )
            md()
    res["grid"] = grid

    # DOF scaling
    if "dof" not in skip:
        md("## DOF scaling (synthetic chains, 2 tasks, joint limits + 2 tcp walls)")
        md()
        dof: dict[str, Any] = {"runs": [], "floor": [], "tsid": []}
        with tempfile.TemporaryDirectory(prefix="bench_suite_chain_") as tmp:
            for n in dof_set:
                robot = write_chain(n, Path(tmp))
                q0 = start_posture(n)
                fl = floor_loop(robot, q0, cycles, warm)
                fl["nv"] = n
                dof["floor"].append(fl)
                tr: dict[str, Any] = (
                    {"error": "skipped"} if "tsid" in skip else tsid_loop(py_tsid, robot, q0, cycles, warm)
                )
                tr["nv"] = n
                dof["tsid"].append(tr)
                for kind in solvers:
                    model, tasks, _, solver = build_case(robot, q0, 2, 2, kind)
                    r = closed_loop(model, solver, tasks, q0, cycles, warm, args.push)
                    r.update(solver=kind, nv=n, rows=n + 2)
                    ratios(r, fl, tr)
                    dof["runs"].append(r)
        md("Per n: wall p50 / p99, CPU-time p50 [µs] (CPU p50 ×floor); growth of the CPU p50.")
        md()
        md(
            "| solver | "
            + " | ".join(f"n = {n}" for n in dof_set)
            + f" | growth n = {dof_set[0]} → {dof_set[-1]} |"
        )
        md("|---|" + "---|" * (len(dof_set) + 1))

        def growth(vals: list[float]) -> str:
            if len(vals) < 2 or not all(math.isfinite(v) for v in vals):
                return "–"
            slope = math.log(vals[-1] / vals[0]) / math.log(dof_set[-1] / dof_set[0])
            return f"×{vals[-1] / vals[0]:.1f} (~n^{slope:.2f})"

        def cell(r: dict[str, Any], with_floor: bool = True) -> str:
            if "p50" not in r:
                return "–"
            text = f"{fmt(r['p50'])} / {fmt(r['p99'])}, CPU {fmt(r['cpu']['p50'], 1)}"
            return text + (f" (×{fmt(r['x_floor_cpu'], 1)})" if with_floor else "")

        for kind in solvers:
            rs = [r for r in dof["runs"] if r["solver"] == kind]
            md(
                f"| {LABELS[kind]} | "
                + " | ".join(cell(r) for r in rs)
                + f" | {growth([r['cpu']['p50'] for r in rs])} |"
            )
        for name, label in (("floor", "numpy-OSC floor"), ("tsid", "TSID")):
            rs = dof[name]
            md(
                f"| {label} | "
                + " | ".join(cell(r, False) for r in rs)
                + f" | {growth([r['cpu']['p50'] if 'cpu' in r else math.nan for r in rs])} |"
            )
        md()
        res["dof"] = dof

    # geometry and bus
    if "geometry" not in skip:
        g = geometry(500 if quick else 4000)
        res["geometry"] = g
        md("## Geometry cycle (tools/bench_geometry.py: two iiwa 14 and a table, FCL)")
        md()
        if "error" in g:
            md(f"not run: {g['error']}")
        else:
            md("| variant | pairs | p50 [µs] | p99 [µs] | max [µs] |")
            md("|---|---|---|---|---|")
            for row in g["runs"]:
                md(
                    f"| {row['label']} | {fmt(row['pairs'])} | {fmt(row['p50'])} | {fmt(row['p99'])} "
                    f"| {fmt(row['max'])} |"
                )
        md()
    if "bus" not in skip:
        b = bus(args.bus_seconds or (3.0 if quick else 10.0))
        res["bus"] = b
        md("## Bus round trip (450 B, paced at 1 kHz, two processes on two CPUs)")
        md()
        if "error" in b:
            md(f"not run: {b['error']}")
        else:
            md("| link | p50 [µs] | p99 [µs] | max [µs] |")
            md("|---|---|---|---|")
            for kind, label in (("udp", "raw UDP"), ("zenoh", "Zenoh, the project's bus layer")):
                md(
                    f"| {label} | {fmt(b[kind]['p50'], 1)} | {fmt(b[kind]['p99'], 1)} "
                    f"| {fmt(b[kind]['max'])} |"
                )
            md(f"\nZenoh / UDP p50: ×{b['x_udp']:.1f}")
        md()

    # must-show checks
    md("## Checks (issue 9)")
    md()
    checks: list[dict[str, Any]] = []

    def pick(kind: str, nt: int, rows: int) -> dict[str, Any] | None:
        return next((r for r in grid if r["solver"] == kind and r["tasks"] == nt and r["rows"] == rows), None)

    pr: dict[str, Any] = {}
    if "pairs" not in skip:
        pr = paired_rounds(
            None if "tsid" in skip else py_tsid, rounds, max(cycles // 2, 300), warm, args.push
        )
        res["paired"] = pr
        md(
            f"The two ratios are the medians of {rounds} paired rounds ({pr['cycles']} cycles each: floor, "
            "augmented, TSID, DCTS one after the other; range in brackets)."
        )
        md()

        def rng(key: str) -> str:
            lo_hi = pr.get(key + "_range") or [math.nan, math.nan]
            return f" [{lo_hi[0]:.2f}-{lo_hi[1]:.2f}]"

        checks.append(
            {
                "check": "augmented + SJS (2 tasks, 7 joint + 2 Cartesian rows) / numpy-OSC floor, p50",
                "wall": pr["aug_floor"],
                "cpu": pr["aug_floor_cpu"],
                "target": 2.0,
                "op": "≤",
                "note": rng("aug_floor") + " /" + rng("aug_floor_cpu"),
            }
        )
        if math.isfinite(pr["dcts_tsid"]):
            checks.append(
                {
                    "check": "DCTS / TSID, equivalent problem (2 tasks, 7 joint rows, torque bounds), p50",
                    "wall": pr["dcts_tsid"],
                    "cpu": pr["dcts_tsid_cpu"],
                    "target": 10.0,
                    "op": "≤",
                    "note": rng("dcts_tsid") + " /" + rng("dcts_tsid_cpu"),
                }
            )
    for kind in solvers:
        r9 = pick(kind, 2, 9)
        if r9 is not None:
            checks.append(
                {
                    "check": f"{LABELS[kind]} p99 [µs], 7 DOF, 2 tasks, 9 rows",
                    "wall": r9["p99"],
                    "cpu": r9["cpu"]["p99"],
                    "target": 300.0,
                    "op": "<",
                    "note": "",
                }
            )
    md("| check | wall time | CPU time | target | met (wall / CPU) |")
    md("|---|---|---|---|---|")
    for c in checks:
        met = [
            bool(c[k] <= c["target"]) if c["op"] == "≤" else bool(c[k] < c["target"]) for k in ("wall", "cpu")
        ]
        c["met_wall"], c["met_cpu"] = met
        md(
            f"| {c['check']} | {c['wall']:.2f} | {c['cpu']:.2f} | {c['op']} {c['target']:g} "
            f"| {'yes' if met[0] else 'no'} / {'yes' if met[1] else 'no'}{c['note']} |"
        )
    res["checks"] = checks
    res["load_end"] = load_now()
    md()
    md(f"load at end: `{res['load_end']['uptime']}`")
    res["plots"] = plot(res, args.out)
    (args.out / "suite.json").write_text(json.dumps(res, indent=1, default=float))
    (args.out / "suite.md").write_text("\n".join(md.lines) + "\n")
    print(f"\nwrote {args.out / 'suite.json'}, {args.out / 'suite.md'}, " + ", ".join(res["plots"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
