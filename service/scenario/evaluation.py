"""Ground-truth evaluation of a run: limits, torques, tracking, energies.

The evaluator owns its own robot model and its own copies of the task and constraint stacks,
fed with the simulator's true state; it never shares objects with the controller.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from service.config.robot import RobotConfig
from service.config.scenario import ControllerConfig
from service.constraints.factory import build_constraint
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray
from service.scenario.recording import Recording
from service.tasks.factory import build_task


class TruthEvaluator:
    """Evaluates tasks and constraints on true states and records what the report needs.

    Args:
        controller: The controller configuration whose stacks are evaluated.
        robot: Robot configuration.
        dt: Control period [s].
    """

    def __init__(self, controller: ControllerConfig, robot: RobotConfig, dt: float) -> None:
        self.model = RobotModel(robot)
        self.tasks = [build_task(t, self.model) for t in controller.tasks]
        self.constraints = [build_constraint(c, self.model) for c in controller.constraints]
        self.dt = dt
        self._reset_done = False

    def record(self, rec: Recording, row: int, t: float, q: FloatArray, dq: FloatArray,
               tau_overlay: FloatArray) -> None:
        """Evaluate at true state ``(q, q̇)`` and controller time ``t`` [s] into ``rec``.

        Args:
            rec: The recording.
            row: Row index.
            t: Controller time [s].
            q: True joint positions [rad].
            dq: True joint velocities [rad/s].
            tau_overlay: Overlay torque sent this cycle (``τ - g``) [Nm].
        """
        snap = self.model.update(q, dq, t)
        if not self._reset_done:
            for task in self.tasks:
                task.reset(snap, t)
            self._reset_done = True
        rec.put(row, "kinetic_energy", snap.kinetic_energy())
        rec.put(row, "acceleration_energy", 0.5 * float(tau_overlay @ snap.M_inv @ tau_overlay))
        for i, task in enumerate(self.tasks):
            terms = task.compute(snap, t)
            rec.put(row, f"task/{task.name}/error", terms.error)
            if i == 0:
                J = terms.J
                Jm = snap.M_inv @ J.T
                Lam = np.linalg.pinv(J @ Jm, rcond=1e-8)
                dq_null = dq - Jm @ (Lam @ (J @ dq))
                rec.put(row, "nullspace_kinetic_energy", 0.5 * float(dq_null @ snap.M @ dq_null))
        for con in self.constraints:
            rows = con.compute(snap, self.dt)
            rec.put(row, f"constraint/{con.name}/c", rows.c)
            rec.put(row, f"constraint/{con.name}/dc", rows.dc)

    def constraint_limits(self) -> dict[str, dict[str, FloatArray]]:
        """Configured row limits per constraint name."""
        return {
            c.name: {
                "c_min": c.c_min, "c_max": c.c_max, "v_min": c.v_min, "v_max": c.v_max,
                "a_min": c.a_min, "a_max": c.a_max,
            }
            for c in self.constraints
        }


def _violation(x: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Per-sample, per-row amount by which ``x`` leaves ``[lo, hi]`` (0 inside)."""
    with np.errstate(invalid="ignore"):
        v = np.maximum(x - hi, lo - x)
    return np.nan_to_num(np.maximum(v, 0.0), nan=0.0, posinf=0.0)


def _relative_excess(x: FloatArray, lo: FloatArray, hi: FloatArray) -> float:
    """Largest excess over ``hi`` (relative to ``|hi|``) or under ``lo`` (relative to ``|lo|``)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        up = np.nan_to_num(np.maximum(x - hi, 0.0) / np.abs(hi), nan=0.0, posinf=0.0)
        down = np.nan_to_num(np.maximum(lo - x, 0.0) / np.abs(lo), nan=0.0, posinf=0.0)
    return float(max(up.max(initial=0.0), down.max(initial=0.0)))


def limit_metrics(
    x: FloatArray, dx: FloatArray, ddx: FloatArray | None, lo: FloatArray, hi: FloatArray,
    v_max: FloatArray, a_max: FloatArray | None, *, v_min: FloatArray | None = None,
    a_min: FloatArray | None = None,
) -> dict[str, float]:
    """Maximum violations of position, velocity and acceleration limits.

    Args:
        x: Positions, shape (T, m).
        dx: Velocities, shape (T, m).
        ddx: Accelerations, shape (T, m), or None.
        lo: Lower position limits, shape (m,) (-inf where none).
        hi: Upper position limits, shape (m,) (+inf where none).
        v_max: Upper velocity limits, shape (m,) (inf where none).
        a_max: Upper acceleration limits, shape (m,), or None.
        v_min: Lower velocity limits (default ``-v_max``).
        a_min: Lower acceleration limits (default ``-a_max``).

    Returns:
        ``position_max_violation`` (units of x), ``position_max_violation_rel`` (fraction of the
        range hi - lo, or of |limit| for one-sided rows), ``velocity_max_violation_rel`` and
        ``acceleration_max_violation_rel`` (fractions of the limit); 0 when never exceeded.
    """
    pv = _violation(x, lo, hi)
    one_sided = np.abs(np.where(np.isfinite(hi), hi, lo))
    span = np.where(np.isfinite(hi - lo), hi - lo, np.maximum(one_sided, 1e-6))
    out = {
        "position_max_violation": float(pv.max(initial=0.0)),
        "position_max_violation_rel": float((pv / span).max(initial=0.0)),
    }
    out["velocity_max_violation_rel"] = _relative_excess(dx, -v_max if v_min is None else v_min, v_max)
    if ddx is not None and a_max is not None:
        a_lo = -a_max if a_min is None else a_min
        out["acceleration_max_violation_rel"] = _relative_excess(ddx, a_lo, a_max)
    else:
        out["acceleration_max_violation_rel"] = 0.0
    return out


def summarize(rec: Recording, robot: RobotConfig, evaluator: TruthEvaluator, dt: float) -> dict[str, Any]:
    """The report's metric sections computed from the recorded ground truth.

    Args:
        rec: The recording.
        robot: Robot configuration (hardware limits).
        evaluator: The evaluator that filled ``rec`` (configured constraint limits).
        dt: Time between recorded rows [s].
    """
    q, dq, ddq = rec["truth/q"], rec["truth/dq"], rec["truth/ddq"]
    lim = robot.limits
    hw = limit_metrics(
        q, dq, ddq, np.array(lim.position_min), np.array(lim.position_max), np.array(lim.velocity_max),
        None if lim.acceleration_max is None else np.array(lim.acceleration_max),
    )
    limits: dict[str, Any] = {"hardware": hw}
    for name, cl in evaluator.constraint_limits().items():
        c = rec[f"constraint/{name}/c"]
        dc = rec[f"constraint/{name}/dc"]
        ddc = np.gradient(dc, dt, axis=0) if len(dc) > 2 else None
        limits[name] = limit_metrics(
            c, dc, ddc, cl["c_min"], cl["c_max"], cl["v_max"], cl["a_max"],
            v_min=cl["v_min"], a_min=cl["a_min"],
        )
    tau = rec["truth/tau_motor"]
    rate = np.abs(np.diff(tau, axis=0)) / dt if len(tau) > 1 else np.zeros_like(tau)
    torque = {
        "max_abs_nm": np.abs(tau).max(axis=0).tolist(),
        "max_rate_nm_per_s": rate.max(axis=0).tolist(),
        "peak_ratio_to_limit": float((np.abs(tau) / np.array(lim.torque_max)).max()),
    }
    tracking = {}
    for task in evaluator.tasks:
        e = np.linalg.norm(rec[f"task/{task.name}/error"], axis=1)
        tracking[task.name] = {"rms": float(np.sqrt(np.mean(e**2))), "max": float(e.max())}
    energy = {
        "kinetic_max_j": float(rec["kinetic_energy"].max()),
        "acceleration_energy_mean": float(rec["acceleration_energy"].mean()),
        "nullspace_kinetic_max_j": float(rec["nullspace_kinetic_energy"].max()),
    }
    us = rec["compute_us"]
    timing = {
        "compute_us_p50": float(np.percentile(us, 50)),
        "compute_us_p99": float(np.percentile(us, 99)),
        "compute_us_max": float(us.max()),
    }
    return {"limits": limits, "torque": torque, "tracking": tracking, "energy": energy, "timing": timing}

