"""Thesis ch. 4.6 (constraints in different spaces): metrics and figures of ``configs/studies/ch4_*``.

Figure functions follow the study interface ``fn(study: StudyResult, out_dir: Path) -> list[Path]``:

- `elbow_roof_figures`: 4.6.1, the circle under the elbow roof (Fig. 4.3, 4.4, 4.5) and the main
  task's RMS error of the strict (augmented) and soft (successive) hierarchies;
- `y_limit_figures`: 4.6.1, the conflict between the circle and ``y_EE ≤ 0.2 m`` under pushes
  (Fig. 4.6), with the conflict and recovery measures below;
- `fast_circle_figures`: 4.6.1, the circle at 2.51 rad/s (Fig. 4.7);
- `cup_figures`: 4.6.2, grasping and placing a cup from random starts (Fig. 4.10, 4.11) and how
  every start ends;
- `summary`: the measured maxima of every run against the bounds of `BOUNDS`
  (``<study>_summary.json`` and ``.md``).

Every function also works on runs made without a study (`Ch4Run` from a `RunResult`), which is
how the tests use them.

**Bounds** (`bound_table`, from the report's ground-truth ``limits.<constraint>`` section): joint
positions leave ``[q_min, q_max]`` by at most 0.1 % of the range and joint velocities their limit
by at most 1 %; a Cartesian wall is crossed by at most 1 mm; a rotational limit (cone or plane) by
at most 0.5°. Velocity excess of Cartesian and rotational rows is reported but not bounded.

**Conflict** (`conflict_metrics`): samples where a wall row is within 1 mm of its limit while the
task error along the wall's axis exceeds 1 cm (the task is being sacrificed there), outside the
push windows (true external torque above 0.05 Nm, widened by ``settle`` seconds). Over these
samples: the largest task error along the wall axis (it grows) and across it (it must stay small),
and the peak motor torque and torque rate, also in windows of ±0.2 s around the instants the
conflict starts and ends (the singular transition of the projected task Jacobian).

**Recovery** (`recovery_metrics`): after a push got past a wall, the largest excess, the time
from that peak until the excess stays below 1 mm, the number of times the excess grows again by
more than 0.1 mm after its peak (0: a monotone return), and the peak torque rate of the return.

**Cup endings** (`cup_ending`): the final TCP position, whether every wall row ends within 1 mm
of its side and the task error below 5 mm (the TCP in the zone at the goal height), and the final
tilt (cone angle) against its limit.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from service.config.robot import RobotConfig
from service.config.scenario import ScenarioConfig, load_scenario
from service.constraints.cartesian_wall import CartesianWallConfig
from service.constraints.joint_limits import JointLimitsConfig
from service.constraints.rotational_cone import RotationalConeConfig
from service.constraints.rotational_plane import RotationalPlaneConfig
from service.errors import PhriError
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray
from service.scenario.recording import Recording
from service.scenario.runner import RunResult
from service.scenario.study import StudyEntry, StudyResult

BOUNDS = {
    "joint_position_rel": 1e-3,
    "joint_velocity_rel": 1e-2,
    "wall_m": 1e-3,
    "angle_rad": math.radians(0.5),
}
"""Must-show bounds on the ground truth (issue 3): joint position excess as a fraction of the range,
joint velocity excess as a fraction of the limit, wall crossing [m], rotational excess [rad]."""

PUSH_TORQUE = 0.05
"""A sample counts as pushed when some true external joint torque exceeds this [Nm]."""

CONFLICT_ERROR = 0.01
"""Task error along a saturated wall's axis above which the task counts as sacrificed [m]."""

AT_LIMIT = 1e-3
"""A wall row counts as at its limit within this distance [m]."""

ZONE_TOLERANCE = 5e-3
"""Largest final task error of a placed cup [m]."""


@dataclass
class Ch4Run:
    """One finished run with everything the metrics need.

    Attributes:
        label: Run label (legend, table row).
        seed: Its seed.
        cfg: The scenario as run (overrides applied).
        robot: Robot configuration.
        report: The run's report (``report.json``).
        rec: Its time series.
    """

    label: str
    seed: int
    cfg: ScenarioConfig
    robot: RobotConfig
    report: dict[str, Any]
    rec: Recording

    @classmethod
    def from_result(cls, label: str, cfg: ScenarioConfig, robot: RobotConfig, result: RunResult) -> Ch4Run:
        """Wrap a `run_scenario` result."""
        return cls(label, cfg.seed, cfg, robot, result.report, Recording.load(result.series_path))

    @classmethod
    def from_entry(cls, study: StudyResult, entry: StudyEntry) -> Ch4Run:
        """Reload the scenario (overrides, seed) of a study entry."""
        run = next(r for r in study.config.runs if r.label == entry.label)
        overrides = dict(run.overrides)
        if run.seeds is not None:
            overrides["seed"] = entry.seed
        cfg, robot = load_scenario(run.scenario, overrides)
        return cls(entry.label, entry.seed, cfg, robot, entry.report, entry.recording())

    @property
    def name(self) -> str:
        """``label`` or ``label_seed<k>`` when the scenario draws its start from the seed."""
        return self.label if self.cfg.initial.random is None else f"{self.label}_seed{self.seed}"

    @property
    def dt(self) -> float:
        """Time between recorded rows [s]."""
        return float(self.report["dt"]) * self.cfg.record_every

    def constraint(self, name: str) -> Any:
        """The configuration of constraint ``name``."""
        for c in self.cfg.controller.constraints:
            if c.name == name:
                return c
        raise PhriError(f"run {self.name!r}: no constraint named {name!r}")


def run_case(path: Path | str, out_dir: Path, *, label: str = "run", overrides: dict[str, Any] | None = None,
             figures: bool = False) -> Ch4Run:
    """Run one scenario in-process (``run_scenario``) and wrap it as a `Ch4Run`.

    Args:
        path: Scenario YAML.
        out_dir: Output folder of the run.
        label: Run label.
        overrides: Dotted keys set before validation (e.g. ``{"duration": 4.0}``).
        figures: Also write the runner's standard figures.
    """
    from service.scenario.runner import run_scenario

    cfg, robot = load_scenario(path, overrides)
    result = run_scenario(cfg, robot, out_dir, progress=False, figures=figures)
    return Ch4Run.from_result(label, cfg, robot, result)


def study_runs(study: StudyResult) -> list[Ch4Run]:
    """Every entry of a study as a `Ch4Run` (in study order)."""
    runs = [Ch4Run.from_entry(study, e) for e in study.entries]
    if not runs:
        raise PhriError(f"study {study.config.name!r}: no runs")
    return runs


# ---------------------------------------------------------------------------------------------
# Metrics


def bound_table(run: Ch4Run) -> dict[str, dict[str, Any]]:
    """Measured maxima of every constraint of ``run`` against `BOUNDS`.

    Returns:
        Per constraint name: ``kind``, the measured values (``position_rel`` and ``velocity_rel``
        for joints; ``crossing_mm`` and ``velocity_rel`` for walls; ``excess_deg`` and
        ``velocity_rel`` for rotational rows), ``bound`` (same units) and ``ok``.
    """
    out: dict[str, dict[str, Any]] = {}
    limits = run.report["limits"]
    for c in run.cfg.controller.constraints:
        m = limits[c.name]
        if isinstance(c, JointLimitsConfig):
            row = {
                "kind": "joint_limits",
                "position_rel": m["position_max_violation_rel"],
                "velocity_rel": m["velocity_max_violation_rel"],
                "bound_position_rel": BOUNDS["joint_position_rel"],
                "bound_velocity_rel": BOUNDS["joint_velocity_rel"],
            }
            row["ok"] = (row["position_rel"] <= BOUNDS["joint_position_rel"]
                         and row["velocity_rel"] <= BOUNDS["joint_velocity_rel"])
        elif isinstance(c, CartesianWallConfig):
            row = {
                "kind": "cartesian_wall",
                "crossing_mm": 1e3 * m["position_max_violation"],
                "velocity_rel": m["velocity_max_violation_rel"],
                "bound_mm": 1e3 * BOUNDS["wall_m"],
            }
            row["ok"] = m["position_max_violation"] <= BOUNDS["wall_m"]
        elif isinstance(c, RotationalConeConfig | RotationalPlaneConfig):
            row = {
                "kind": c.kind,
                "excess_deg": math.degrees(m["position_max_violation"]),
                "velocity_rel": m["velocity_max_violation_rel"],
                "bound_deg": math.degrees(BOUNDS["angle_rad"]),
            }
            row["ok"] = m["position_max_violation"] <= BOUNDS["angle_rad"]
        else:
            row = {"kind": c.kind, "position": m["position_max_violation"], "ok": True}
        out[c.name] = row
    return out


def solver_events(run: Ch4Run) -> dict[str, Any]:
    """Stops (constraint conflicts) and solver failures of ``run``: counts and the first of each."""
    stops = [e for e in run.report["events"] if "stop:" in str(e["detail"])]
    fails = [e for e in run.report["events"] if e["kind"] == "non_finite_torque"]
    return {
        "stops": len(stops),
        "first_stop": None if not stops else f"{stops[0]['t']:.3f} s: {stops[0]['detail']}",
        "solver_failures": int(run.report["controller"]["solver_failures"]),
        "first_failure": None if not fails else f"{fails[0]['t']:.3f} s: {fails[0]['detail']}",
    }


def frame_positions(run: Ch4Run, frames: Sequence[str], every: int = 1) -> dict[str, FloatArray]:
    """World positions of ``frames`` along the true joint trajectory, every ``every``-th row.

    Returns:
        Per frame an array of shape (T', 3) [m].
    """
    model = RobotModel(run.robot)
    for f in frames:
        model.track_frame(f)
    q = run.rec["truth/q"][::every]
    out = {f: np.zeros((len(q), 3)) for f in frames}
    zero = np.zeros(q.shape[1])
    for k, qk in enumerate(q):
        snap = model.update(qk, zero)
        for f in frames:
            out[f][k] = snap.frame(f).p
    return out


def task_error(run: Ch4Run, task: str) -> FloatArray:
    """The task's error ``x_d - x`` over time, shape (T, k)."""
    return run.rec[f"task/{task}/error"]


def rms(x: FloatArray) -> float:
    """RMS of the Euclidean norm of the rows of ``x``."""
    e = np.linalg.norm(x.reshape(len(x), -1), axis=1)
    return float(np.sqrt(np.mean(e**2))) if len(e) else 0.0


def push_mask(run: Ch4Run, settle: float = 0.0) -> NDArray[np.bool_]:
    """Samples during a push (true external torque above `PUSH_TORQUE`), widened by ``settle`` [s]."""
    pushed: NDArray[np.bool_] = np.abs(run.rec["truth/tau_ext"]).max(axis=1) > PUSH_TORQUE
    if settle > 0.0 and pushed.any():
        w = round(settle / run.dt)
        kernel = np.ones(2 * w + 1)
        widened: NDArray[np.bool_] = np.convolve(pushed.astype(float), kernel, mode="same") > 0.0
        return widened
    return pushed


def _wall_side(run: Ch4Run, wall: str) -> tuple[FloatArray, float, float]:
    """``(c, limit, sign)``: the wall's coordinate, the bound it is pushed against, +1 upper/-1 lower."""
    cfg = run.constraint(wall)
    if not isinstance(cfg, CartesianWallConfig):
        raise PhriError(f"run {run.name!r}: {wall!r} is not a cartesian_wall")
    c = run.rec[f"constraint/{wall}/c"][:, 0]
    if cfg.max is not None:
        return c, float(cfg.max), 1.0
    return c, float(cfg.min if cfg.min is not None else -math.inf), -1.0


def conflict_metrics(run: Ch4Run, *, wall: str, task: str, axis: int, settle: float = 1.0) -> dict[str, Any]:
    """How the task gives way to a wall (see module docstring).

    Args:
        run: The run.
        wall: Name of the cartesian_wall row in conflict with the task.
        task: Name of the Cartesian position task (all three coordinates).
        axis: Index of the wall's axis in the task error (0 = x, 1 = y, 2 = z).
        settle: Time after a push that is excluded as well [s].

    Returns:
        ``samples``, ``duration_s``, ``max_error_along_m``, ``max_error_across_m`` (largest
        component across the wall axis), ``rms_error_across_m``, ``torque_max_nm``,
        ``torque_rate_max_nm_s`` over the conflict samples and in the transition windows.
    """
    c, limit, sign = _wall_side(run, wall)
    e = task_error(run, task)
    at_limit = sign * (c - limit) >= -AT_LIMIT
    sacrificed = np.abs(e[:, axis]) > CONFLICT_ERROR
    mask = at_limit & sacrificed & ~push_mask(run, settle)
    across = np.delete(e, axis, axis=1)
    tau = run.rec["truth/tau_motor"]
    rate = np.zeros_like(tau)
    rate[1:] = np.abs(np.diff(tau, axis=0)) / run.dt
    conflict = at_limit & sacrificed
    edges = np.flatnonzero(np.diff(conflict.astype(int)) != 0)
    w = round(0.2 / run.dt)
    window = np.zeros(len(c), dtype=bool)
    for k in edges:
        window[max(0, k - w): k + w + 1] = True
    out: dict[str, Any] = {
        "samples": int(mask.sum()),
        "duration_s": float(mask.sum() * run.dt),
        "transitions": len(edges),
        "max_error_along_m": float(np.abs(e[mask, axis]).max(initial=0.0)),
        "max_error_across_m": float(np.abs(across[mask]).max(initial=0.0)),
        "rms_error_across_m": rms(across[mask]) if mask.any() else 0.0,
        "torque_max_nm": float(np.abs(tau[mask]).max(initial=0.0)),
        "torque_rate_max_nm_s": float(rate[mask].max(initial=0.0)),
        "transition_torque_rate_max_nm_s": float(rate[window].max(initial=0.0)),
        "torque_rate_max_outside_nm_s": float(rate[~conflict].max(initial=0.0)),
    }
    return out


def recovery_metrics(run: Ch4Run, *, wall: str) -> dict[str, Any]:
    """Return of a wall row after a push got past it (see module docstring).

    Returns:
        ``excess_max_mm``, ``t_peak_s`` (controller time of the largest excess),
        ``recovery_time_s`` (from the peak until the excess stays below `AT_LIMIT`; ``inf`` if it
        never does), ``regrowths`` (times the excess grows again by more than 0.1 mm after the
        peak) and ``torque_rate_max_nm_s`` from the peak to 0.5 s after the recovery.
    """
    c, limit, sign = _wall_side(run, wall)
    t = run.rec["t"]
    excess = np.maximum(sign * (c - limit), 0.0)
    peak = int(np.argmax(excess))
    tail = excess[peak:]
    above = np.flatnonzero(tail > AT_LIMIT)
    if len(above) and above[-1] == len(tail) - 1:
        recovery = math.inf
    else:
        recovery = float((above[-1] + 1) * run.dt) if len(above) else 0.0
    running_min = np.minimum.accumulate(tail)
    regrow = np.flatnonzero(tail - running_min > 1e-4)
    regrowths = int(np.count_nonzero(np.diff(regrow) > 1) + (1 if len(regrow) else 0))
    stop = len(t) if math.isinf(recovery) else min(len(t), peak + round((recovery + 0.5) / run.dt))
    tau = run.rec["truth/tau_motor"][peak:stop]
    rate = np.abs(np.diff(tau, axis=0)) / run.dt if len(tau) > 1 else np.zeros((1, tau.shape[1]))
    return {
        "excess_max_mm": 1e3 * float(excess[peak]),
        "t_peak_s": float(t[peak]),
        "recovery_time_s": recovery,
        "regrowths": regrowths,
        "torque_rate_max_nm_s": float(rate.max(initial=0.0)),
    }


def cup_ending(run: Ch4Run, *, task: str) -> dict[str, Any]:
    """Where a cup run ends (module docstring): final TCP, task error, walls, tilt.

    Args:
        run: The run.
        task: The main task whose final error must be below `ZONE_TOLERANCE`.
    """
    p = frame_positions(run, ["tcp"], every=max(1, run.rec.rows - 1))["tcp"][-1]
    err = float(np.linalg.norm(task_error(run, task)[-1]))
    walls_ok = True
    margins: dict[str, float] = {}
    angles: dict[str, dict[str, float]] = {}
    for c in run.cfg.controller.constraints:
        val = float(run.rec[f"constraint/{c.name}/c"][-1, 0]) if c.kind != "joint_limits" else 0.0
        if isinstance(c, CartesianWallConfig):
            lo = -math.inf if c.min is None else c.min
            hi = math.inf if c.max is None else c.max
            margin = min(hi - val, val - lo)
            margins[c.name] = 1e3 * margin
            walls_ok = walls_ok and margin >= -AT_LIMIT
        elif isinstance(c, RotationalConeConfig | RotationalPlaneConfig):
            lo = (-c.max if c.min is None else c.min) if isinstance(c, RotationalPlaneConfig) else (
                0.0 if c.min is None else c.min)
            angles[c.name] = {
                "final_deg": math.degrees(val),
                "max_deg": math.degrees(c.max),
                "ok": bool(lo - BOUNDS["angle_rad"] <= val <= c.max + BOUNDS["angle_rad"]),
            }
    return {
        "tcp_final_m": [float(v) for v in p],
        "task_error_final_m": err,
        "wall_margin_final_mm": margins,
        "angles": angles,
        "in_zone": bool(walls_ok and err <= ZONE_TOLERANCE),
        "angles_ok": all(a["ok"] for a in angles.values()),
    }


# ---------------------------------------------------------------------------------------------
# Writing tables


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, np.floating | np.integer | np.bool_):
        return value.item()
    return value


def _write(out_dir: Path, name: str, data: dict[str, Any], markdown: str) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    js = out_dir / f"{name}.json"
    js.write_text(json.dumps(_finite(data), indent=2))
    md = out_dir / f"{name}.md"
    md.write_text(markdown)
    print(markdown)
    return [js, md]


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def bounds_markdown(rows: dict[str, dict[str, Any]]) -> str:
    """A markdown table of `bound_table` rows per run: ``{run: {constraint: row}}``."""
    lines = ["| run | constraint | measured | bound | ok |", "|---|---|---|---|---|"]
    for run, table in rows.items():
        for name, r in table.items():
            if r["kind"] == "joint_limits":
                meas = f"pos {100 * r['position_rel']:.4f} % of range, vel {100 * r['velocity_rel']:.4f} %"
                bound = "0.1 %, 1 %"
            elif r["kind"] == "cartesian_wall":
                meas = f"{r['crossing_mm']:.4f} mm (vel {100 * r['velocity_rel']:.2f} %)"
                bound = "1 mm"
            elif "excess_deg" in r:
                meas = f"{r['excess_deg']:.4f} deg (vel {100 * r['velocity_rel']:.2f} %)"
                bound = "0.5 deg"
            else:
                meas, bound = str(r.get("position")), "-"
            lines.append(f"| {run} | {name} | {meas} | {bound} | {_fmt(bool(r['ok']))} |")
    return "\n".join(lines) + "\n"


def summary(study: StudyResult, out_dir: Path) -> list[Path]:
    """Bounds, events and tracking of every run: ``<study>_summary.{json,md}``."""
    runs = study_runs(study)
    data: dict[str, Any] = {"study": study.config.name, "bounds": BOUNDS, "runs": {}}
    tables: dict[str, dict[str, dict[str, Any]]] = {}
    for r in runs:
        table = bound_table(r)
        tables[r.name] = table
        data["runs"][r.name] = {
            "ok": bool(r.report["ok"]),
            "all_bounds_ok": all(row["ok"] for row in table.values()),
            "bounds": table,
            "events": solver_events(r),
            "tracking": r.report["tracking"],
            "torque": r.report["torque"],
        }
    md = [f"# {study.config.name}: measured maxima (ground truth)\n", bounds_markdown(tables)]
    md.append("\n| run | stops | solver failures | first stop |\n|---|---|---|---|")
    for name, d in data["runs"].items():
        ev = d["events"]
        md.append(f"| {name} | {ev['stops']} | {ev['solver_failures']} | {ev['first_stop'] or '-'} |")
    return _write(out_dir, f"{study.config.name}_summary", data, "\n".join(md) + "\n")


# ---------------------------------------------------------------------------------------------
# Figures


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _joint_limits(run: Ch4Run) -> tuple[FloatArray, FloatArray] | None:
    for c in run.cfg.controller.constraints:
        if isinstance(c, JointLimitsConfig):
            lo = c.position_min if c.position_min is not None else run.robot.limits.position_min
            hi = c.position_max if c.position_max is not None else run.robot.limits.position_max
            return np.degrees(np.array(lo)), np.degrees(np.array(hi))
    return None


def _plot_joints(axes: Sequence[Axes] | NDArray[Any], run: Ch4Run, key: str = "truth/q", *,
                 limits: bool = True) -> None:
    t = run.rec["t"]
    x = np.degrees(run.rec[key])
    lim = _joint_limits(run) if limits else None
    for j, ax in enumerate(axes):
        ax.plot(t, x[:, j], lw=1.0)
        if lim is not None:
            for v in (lim[0][j], lim[1][j]):
                ax.axhline(v, color="0.5", ls="--", lw=0.8)
        ax.set_ylabel(f"q{j + 1} [deg]" if key == "truth/q" else f"dq{j + 1} [deg/s]", fontsize=8)
        ax.tick_params(labelsize=7)


def _joint_figure(run: Ch4Run, path: Path, title: str, *, velocities: bool = False) -> Path:
    n = run.rec["truth/q"].shape[1]
    cols = 2 if velocities else 1
    fig, axes = plt.subplots(n, cols, figsize=(5.5 * cols, 1.25 * n + 0.8), sharex=True, squeeze=False)
    _plot_joints(axes[:, 0], run)
    if velocities:
        _plot_joints(axes[:, 1], run, "truth/dq", limits=False)
        for c in run.cfg.controller.constraints:
            if isinstance(c, JointLimitsConfig) and c.velocity_max is not None:
                for j, ax in enumerate(axes[:, 1]):
                    v = math.degrees(c.velocity_max[j])
                    ax.axhline(v, color="0.5", ls="--", lw=0.8)
                    ax.axhline(-v, color="0.5", ls="--", lw=0.8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def _by_label(runs: Sequence[Ch4Run], label: str) -> Ch4Run | None:
    return next((r for r in runs if r.label == label), None)


def elbow_roof_figures(study: StudyResult, out_dir: Path) -> list[Path]:
    """Fig. 4.3 (elbow z and joints, strict run), Fig. 4.4 (3-D paths), Fig. 4.5 (errors) + RMS table.

    Expects labels ``strict`` (augmented, joints + elbow roof) and ``soft`` (successive); other
    labels are drawn in Fig. 4.4/4.5 and listed in ``elbow_roof_metrics.{json,md}``.
    """
    runs = study_runs(study)
    strict = _by_label(runs, "strict") or runs[0]
    paths: list[Path] = []
    wall = next((c for c in strict.cfg.controller.constraints if isinstance(c, CartesianWallConfig)), None)
    t = strict.rec["t"]
    if wall is not None:
        fig, axes = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
        c = strict.rec[f"constraint/{wall.name}/c"][:, 0]
        dc = strict.rec[f"constraint/{wall.name}/dc"][:, 0]
        axes[0].plot(t, c, lw=1.2)
        if wall.max is not None:
            axes[0].axhline(wall.max, color="0.5", ls="--", lw=0.8)
        axes[0].set_ylabel("z elbow [m]")
        axes[1].plot(t, dc, lw=1.2)
        axes[1].axhline(wall.velocity_max, color="0.5", ls="--", lw=0.8)
        vmin = -wall.velocity_max if wall.velocity_min is None else wall.velocity_min
        axes[1].axhline(vmin, color="0.5", ls="--", lw=0.8)
        axes[1].set_ylabel("dz elbow [m/s]")
        axes[1].set_xlabel("t [s]")
        fig.suptitle("Fig. 4.3 (top): elbow height and velocity, limits dashed", fontsize=10)
        paths.append(_save(fig, out_dir / "fig4_3_elbow.png"))
    paths.append(_joint_figure(strict, out_dir / "fig4_3_joints.png",
                               "Fig. 4.3 (bottom): joint positions of the strict run, limits dashed"))

    fig = plt.figure(figsize=(11, 5))
    shown = [r for r in runs if r.label in ("strict_joints", "strict")] or [strict]
    for i, r in enumerate(shown):
        ax = fig.add_subplot(1, len(shown), i + 1, projection="3d")
        every = max(1, r.rec.rows // 2000)
        pos = frame_positions(r, ["tcp", "elbow"], every)
        e = task_error(r, "ee_circle")[::every]
        des = pos["tcp"] + e
        ax.plot(*des.T, "k--", lw=0.8, label="x_EE,d")
        ax.plot(*pos["tcp"].T, lw=1.2, label="x_EE,cur")
        ax.plot(*pos["elbow"].T, lw=1.2, label="x_elb,cur")
        rw = next((c for c in r.cfg.controller.constraints if isinstance(c, CartesianWallConfig)), None)
        if rw is not None and rw.max is not None and rw.axis == "z":
            xs = np.linspace(pos["elbow"][:, 0].min() - 0.1, pos["elbow"][:, 0].max() + 0.1, 2)
            ys = np.linspace(pos["elbow"][:, 1].min() - 0.1, pos["elbow"][:, 1].max() + 0.1, 2)
            X, Y = np.meshgrid(xs, ys)
            ax.plot_surface(X, Y, np.full_like(X, rw.max), alpha=0.25, color="tab:blue")
        ax.set_title(f"{r.label}", fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.legend(fontsize=7)
    fig.suptitle("Fig. 4.4: end effector (desired, current) and elbow, roof z = 0.5 m", fontsize=10)
    paths.append(_save(fig, out_dir / "fig4_4_paths.png"))

    fig, ax = plt.subplots(figsize=(7, 3.5))
    metrics: dict[str, Any] = {"runs": {}}
    for r in runs:
        e = np.linalg.norm(task_error(r, "ee_circle"), axis=1)
        ax.plot(r.rec["t"], 1e3 * e, lw=1.0, label=f"{r.label} ({r.cfg.controller.solver.kind})")
        metrics["runs"][r.name] = {
            "solver": r.cfg.controller.solver.kind,
            "constraints": [c.name for c in r.cfg.controller.constraints],
            "rms_error_m": rms(task_error(r, "ee_circle")),
            "max_error_m": float(e.max()),
            "events": solver_events(r),
        }
    ax.set_ylabel("|x_d - x| [mm]")
    ax.set_xlabel("t [s]")
    ax.set_yscale("log")
    ax.set_ylim(bottom=1e-3)
    ax.legend(fontsize=7)
    fig.suptitle("Fig. 4.5: Euclidean error of the end effector, strict vs soft hierarchy", fontsize=10)
    paths.append(_save(fig, out_dir / "fig4_5_error.png"))
    soft = _by_label(runs, "soft")
    if soft is not None:
        metrics["strict_rms_m"] = metrics["runs"][strict.name]["rms_error_m"]
        metrics["soft_rms_m"] = metrics["runs"][soft.name]["rms_error_m"]
        metrics["strict_beats_soft"] = metrics["strict_rms_m"] < metrics["soft_rms_m"]
    md = ["| run | solver | constraints | RMS error [mm] | max error [mm] | stops |",
          "|---|---|---|---|---|---|"]
    for name, m in metrics["runs"].items():
        md.append(f"| {name} | {m['solver']} | {', '.join(m['constraints'])} | "
                  f"{1e3 * m['rms_error_m']:.3f} | {1e3 * m['max_error_m']:.3f} | {m['events']['stops']} |")
    if "strict_beats_soft" in metrics:
        md.append(f"\nstrict beats soft: {_fmt(metrics['strict_beats_soft'])}")
    paths += _write(out_dir, "elbow_roof_metrics", metrics, "\n".join(md) + "\n")
    return paths


def _ee_axes_figure(run: Ch4Run, task: str, path: Path, title: str,
                    wall: CartesianWallConfig | None) -> Path:
    t = run.rec["t"]
    every = max(1, run.rec.rows // 4000)
    pos = frame_positions(run, ["tcp"], every)["tcp"]
    ts = t[::every]
    des = pos + task_error(run, task)[::every]
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 8), sharex=True)
    for i, name in enumerate("xyz"):
        axes[i].plot(ts, des[:, i], "k--", lw=0.8, label="desired")
        axes[i].plot(ts, pos[:, i], lw=1.2, label="current")
        axes[i].set_ylabel(f"{name}_EE [m]")
        if wall is not None and wall.axis == name:
            for v in (wall.min, wall.max):
                if v is not None:
                    axes[i].axhline(v, color="0.5", ls="--", lw=0.8)
    axes[0].legend(fontsize=7)
    axes[3].plot(t, run.rec["truth/tau_ext"], lw=0.8)
    axes[3].set_ylabel("τ_ext [Nm]")
    axes[3].set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def y_limit_figures(study: StudyResult, out_dir: Path) -> list[Path]:
    """Fig. 4.6 per run (end-effector axes, limit, external torques; joints) + conflict metrics.

    Runs whose label starts with ``push_through`` also get `recovery_metrics`.
    """
    runs = study_runs(study)
    paths: list[Path] = []
    metrics: dict[str, Any] = {}
    for r in runs:
        wall = next((c for c in r.cfg.controller.constraints
                     if isinstance(c, CartesianWallConfig) and c.frame == "tcp"), None)
        paths.append(_ee_axes_figure(r, "ee_circle", out_dir / f"fig4_6_{r.name}.png",
                                     f"Fig. 4.6 ({r.name}): end effector vs y limit, external torques", wall))
        paths.append(_joint_figure(r, out_dir / f"fig4_6_{r.name}_joints.png",
                                   f"Fig. 4.6 ({r.name}): joint positions, limits dashed"))
        if wall is None:
            continue
        axis = "xyz".index(wall.axis) if wall.axis is not None else 1
        m: dict[str, Any] = {"conflict": conflict_metrics(r, wall=wall.name, task="ee_circle", axis=axis),
                             "events": solver_events(r)}
        if r.label.startswith("push_through"):
            m["recovery"] = recovery_metrics(r, wall=wall.name)
        metrics[r.name] = m
    md = ["| run | conflict [s] | max e_y [m] | max e_x/e_z [mm] | τ max [Nm] | τ rate max in conflict / at "
          "transitions / outside [Nm/s] | stops |", "|---|---|---|---|---|---|---|"]
    for name, m in metrics.items():
        c = m["conflict"]
        md.append(f"| {name} | {c['duration_s']:.2f} | {c['max_error_along_m']:.3f} | "
                  f"{1e3 * c['max_error_across_m']:.2f} | {c['torque_max_nm']:.1f} | "
                  f"{c['torque_rate_max_nm_s']:.0f} / {c['transition_torque_rate_max_nm_s']:.0f} / "
                  f"{c['torque_rate_max_outside_nm_s']:.0f} | {m['events']['stops']} |")
    for name, m in metrics.items():
        if "recovery" in m:
            rc = m["recovery"]
            md.append(f"\n{name}: pushed {rc['excess_max_mm']:.2f} mm past the wall "
                      f"(t = {rc['t_peak_s']:.3f} s), "
                      f"back within 1 mm {rc['recovery_time_s']:.3f} s later, {rc['regrowths']} regrowths, "
                      f"peak torque rate {rc['torque_rate_max_nm_s']:.0f} Nm/s")
    paths += _write(out_dir, "y_limit_metrics", metrics, "\n".join(md) + "\n")
    return paths


def _handshake(run: Ch4Run) -> float:
    """Simulated time before commanding started [s] (wrench times are simulation times)."""
    for e in run.report["events"]:
        if "COMMANDING_ACTIVE" in str(e["detail"]):
            return float(e["t"])
    return 0.0


def fast_circle_figures(study: StudyResult, out_dir: Path) -> list[Path]:
    """Fig. 4.7 per run: end-effector axes and external torques, joint positions and velocities."""
    runs = study_runs(study)
    paths: list[Path] = []
    metrics: dict[str, Any] = {}
    for r in runs:
        paths.append(_ee_axes_figure(r, "ee_circle", out_dir / f"fig4_7_{r.name}.png",
                                     f"Fig. 4.7 ({r.name}): circle at 2.51 rad/s, external torques", None))
        paths.append(_joint_figure(r, out_dir / f"fig4_7_{r.name}_joints.png",
                                   f"Fig. 4.7 ({r.name}): joints, limits dashed", velocities=True))
        t = r.rec["t"]
        e = task_error(r, "ee_circle")
        first_push = min((w.t0 for w in r.cfg.sim.wrenches), default=math.inf) - _handshake(r)
        ramp = r.cfg.controller.tasks[0].reference.ramp_time  # type: ignore[union-attr]
        before = (t >= ramp + 1.0) & (t < first_push)
        metrics[r.name] = {
            "rms_error_before_push_m": rms(e[before]) if before.any() else None,
            "max_error_before_push_m": float(np.linalg.norm(e[before], axis=1).max(initial=0.0)),
            "rms_error_m": rms(e),
            "events": solver_events(r),
        }
    md = ["| run | RMS error before the push [mm] | max before [mm] | RMS whole run [mm] | stops |",
          "|---|---|---|---|---|"]
    for name, m in metrics.items():
        b = m["rms_error_before_push_m"]
        shown = "-" if b is None else f"{1e3 * b:.2f}"
        md.append(f"| {name} | {shown} | {1e3 * m['max_error_before_push_m']:.2f} | "
                  f"{1e3 * m['rms_error_m']:.1f} | {m['events']['stops']} |")
    paths += _write(out_dir, "fast_circle_metrics", metrics, "\n".join(md) + "\n")
    return paths


def _main_task(run: Ch4Run) -> str:
    return run.cfg.controller.tasks[0].name


def _wall_planes(ax: Any, run: Ch4Run, centre: FloatArray, size: float) -> None:
    """Draw the walls of ``run`` as translucent patches of planes ``n·p = max (+0.04)`` near ``centre``."""
    for c in run.cfg.controller.constraints:
        if not isinstance(c, CartesianWallConfig) or c.normal is None:
            continue
        n = np.array(c.normal) / np.linalg.norm(c.normal)
        d = c.max if c.max is not None else c.min
        if d is None:
            continue
        u = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        base = centre + (d - n @ centre) * n
        s = np.linspace(-size, size, 2)
        A, B = np.meshgrid(s, s)
        P = base[:, None, None] + u[:, None, None] * A + w[:, None, None] * B
        ax.plot_surface(P[0], P[1], P[2], alpha=0.12, color="tab:blue")


def _angles_figure(group: Sequence[Ch4Run], case: Ch4Run,
                   rot: Sequence[RotationalConeConfig | RotationalPlaneConfig], path: Path,
                   title: str) -> Path:
    fig, axes = plt.subplots(len(rot), 2, figsize=(10, 2.2 * len(rot) + 0.6), sharex=True, squeeze=False)
    for row, c in zip(axes, rot, strict=True):
        for r in group:
            col = "tab:green" if r is case else "0.6"
            t = r.rec["t"]
            row[0].plot(t, np.degrees(r.rec[f"constraint/{c.name}/c"][:, 0]), color=col, lw=0.8)
            row[1].plot(t, np.degrees(r.rec[f"constraint/{c.name}/dc"][:, 0]), color=col, lw=0.8)
        row[0].axhline(math.degrees(c.max), color="0.3", ls="--", lw=0.8)
        if isinstance(c, RotationalPlaneConfig):
            lower = -c.max if c.min is None else c.min
            row[0].axhline(math.degrees(lower), color="0.3", ls="--", lw=0.8)
        v_lo = -c.velocity_max if c.velocity_min is None else c.velocity_min
        for v in (c.velocity_max, v_lo):
            row[1].axhline(math.degrees(v), color="0.3", ls="--", lw=0.8)
        row[0].set_ylabel(f"{c.name} [deg]")
        row[1].set_ylabel(f"{c.name} rate [deg/s]")
    for a in axes[-1]:
        a.set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def cup_figures(study: StudyResult, out_dir: Path) -> list[Path]:
    """Fig. 4.10 (grasp) and 4.11 (place): paths of every start, wall velocities, angles, one case.

    Runs are grouped by label; for each label: ``fig4_<label>_paths.png`` (3-D TCP paths, the case
    of seed 0 in green, the walls), ``fig4_<label>_walls.png`` (velocity along every wall normal
    with its limits), ``fig4_<label>_angles.png`` (rotational rows and their rates),
    ``fig4_<label>_case_joints.png`` (joint positions and velocities of the first run), and
    ``cup_endings.{json,md}`` with `cup_ending` of every run.
    """
    runs = study_runs(study)
    paths: list[Path] = []
    endings: dict[str, Any] = {}
    for label in dict.fromkeys(r.label for r in runs):
        group = [r for r in runs if r.label == label]
        case = group[0]
        fig = plt.figure(figsize=(6.5, 5.5))
        ax = fig.add_subplot(1, 1, 1, projection="3d")
        finals = []
        for r in group:
            every = max(1, r.rec.rows // 800)
            p = frame_positions(r, ["tcp"], every)["tcp"]
            finals.append(p[-1])
            ax.plot(*p.T, color="tab:green" if r is case else "0.45", lw=1.4 if r is case else 0.8)
            ax.scatter(*p[0], color="k", s=6)
        centre = np.mean(finals, axis=0)
        _wall_planes(ax, case, centre, 0.15)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.set_title(f"{label}: TCP paths from {len(group)} starts (green: seed {case.seed})", fontsize=9)
        paths.append(_save(fig, out_dir / f"fig4_{label}_paths.png"))

        walls = [c for c in case.cfg.controller.constraints if isinstance(c, CartesianWallConfig)]
        if walls:
            fig, axes = plt.subplots(len(walls), 1, figsize=(7, 1.6 * len(walls) + 0.6), sharex=True,
                                     squeeze=False)
            for ax2, c in zip(axes[:, 0], walls, strict=True):
                for r in group:
                    ax2.plot(r.rec["t"], r.rec[f"constraint/{c.name}/dc"][:, 0],
                             color="tab:green" if r is case else "0.6", lw=0.8)
                ax2.axhline(c.velocity_max, color="0.3", ls="--", lw=0.8)
                ax2.axhline(-c.velocity_max if c.velocity_min is None else c.velocity_min, color="0.3",
                            ls="--", lw=0.8)
                ax2.set_ylabel(f"{c.name} [m/s]", fontsize=8)
            axes[-1, 0].set_xlabel("t [s]")
            fig.suptitle(f"{label}: velocity towards each plane, limits dashed", fontsize=10)
            paths.append(_save(fig, out_dir / f"fig4_{label}_walls.png"))

        rot: list[RotationalConeConfig | RotationalPlaneConfig] = [
            c for c in case.cfg.controller.constraints
            if isinstance(c, RotationalConeConfig | RotationalPlaneConfig)
        ]
        if rot:
            paths.append(_angles_figure(group, case, rot, out_dir / f"fig4_{label}_angles.png",
                                        f"{label}: limited angle and its rate, limits dashed"))
        title = f"{label}, seed {case.seed}: joint positions and velocities, limits dashed"
        paths.append(_joint_figure(case, out_dir / f"fig4_{label}_case_joints.png", title, velocities=True))
        for r in group:
            endings[r.name] = {**cup_ending(r, task=_main_task(r)), "events": solver_events(r)}
    md = ["| run | final TCP [m] | task error [mm] | in zone | angles (final / max deg) | stops |",
          "|---|---|---|---|---|---|"]
    for name, e in endings.items():
        ang = ", ".join(f"{k} {a['final_deg']:.1f}/{a['max_deg']:.0f}" for k, a in e["angles"].items())
        tcp = ", ".join(f"{v:.3f}" for v in e["tcp_final_m"])
        md.append(f"| {name} | ({tcp}) | {1e3 * e['task_error_final_m']:.2f} | {_fmt(e['in_zone'])} | "
                  f"{ang} | {e['events']['stops']} |")
    paths += _write(out_dir, "cup_endings", endings, "\n".join(md) + "\n")
    return paths
