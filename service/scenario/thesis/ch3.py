"""Thesis ch. 3 (joint limits): comparison metrics and figures of the studies ``configs/studies/ch3_*``.

Figure functions follow the study interface ``fn(study: StudyResult, out_dir: Path) -> list[Path]``:

- `circle_comparison`: ch. 3.4.1, FIRAS vs variable-gain FIRAS vs SJS on a circle (Fig. 3.8 and
  Fig. 3.9) plus the metric table;
- `velocity_limits_figure`: ch. 3.4.2, the circle with reduced velocity limits (Fig. 3.12);
- `push_figure`: ch. 3.4.2, a person pushing the joints towards their limits (Fig. 3.13).

Each also writes ``<name>_metrics.json`` and ``<name>_metrics.md`` beside its PNGs and prints the
markdown table.

**Metrics** (per run, from the ground truth the runner records every control period ``δt``):

- *Limit excess*: the largest amount by which a joint position leaves ``[q_min, q_max]`` as a
  fraction of the range ``q_max - q_min``, and a joint velocity leaves ``[v_min, v_max]`` as a
  fraction of the limit it crosses (`service.scenario.evaluation.limit_metrics`). Every run of a
  study is measured against the same *reference limits*: those of the first run with a
  ``joint_limits`` constraint (the SJS virtual limits; for FIRAS they coincide with the border of
  the critical zone), and against the physical limits of Table 3.1 (the robot's hardware range).
- *Peak torque rate* [Nm/s]: ``max_{k,j} |τ_j[k+1] - τ_j[k]| / δt`` of the true motor torque
  (which changes only at control instants).
- *Oscillation*, two measures:
  1. ``hf_torque_rms`` [Nm], spectral energy of the torque above ``f_c = 2 Hz``: per joint the
     trend through the first and last sample is removed (so the signal is continuous when
     repeated), the rFFT bins at or below ``f_c`` are cleared, and the RMS of what is left is
     taken (Parseval: the square root of the energy above ``f_c`` per unit time); the value is
     the root of the sum over joints. The circles of ch. 3 run at 0.05 Hz, so smooth control puts
     almost nothing above 2 Hz, while a field that throws a joint back and forth puts most of its
     energy there.
  2. ``velocity_reversals``: the number of direction reversals of the joint velocities with
     hysteresis ``±1°/s`` (a reversal counts when ``q̇_j`` goes from above ``+1°/s`` to below
     ``-1°/s`` or back), summed over joints. A smooth circle reverses a few joints a few times; a
     joint bouncing in a potential field adds two reversals per bounce.
- *Peak overlay torque* [Nm]: ``max |τ_cmd - g|`` per joint (the torque the controller adds to the
  robot's gravity compensation), and the main task's tracking error (RMS and max) [mm].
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
from service.constraints.joint_limits import JointLimitsConfig
from service.errors import PhriError, ShapeError
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray
from service.scenario.evaluation import limit_metrics
from service.scenario.recording import Recording
from service.scenario.study import StudyEntry, StudyResult
from service.solvers.firas import FirasConfig

OSCILLATION_CUTOFF_HZ = 2.0
"""Cut-off of the high-frequency torque measure [Hz]."""

REVERSAL_THRESHOLD = math.radians(1.0)
"""Hysteresis of the velocity-reversal count [rad/s]."""

PUSH_THRESHOLD = 1e-3
"""A sample counts as pushed when some true external joint torque exceeds this [Nm] (figures)."""


@dataclass(frozen=True, slots=True)
class JointLimitSet:
    """Joint limits a run is measured against, each of shape (n,).

    Attributes:
        q_min: Lower position limits [rad].
        q_max: Upper position limits [rad].
        v_min: Lower velocity limits [rad/s] (``-inf``: none).
        v_max: Upper velocity limits [rad/s] (``+inf``: none).
        source: Where they come from (for tables).
    """

    q_min: FloatArray
    q_max: FloatArray
    v_min: FloatArray
    v_max: FloatArray
    source: str


# ---------------------------------------------------------------------------------------- measures


def torque_rate(tau: FloatArray, dt: float) -> FloatArray:
    """``|τ[k+1] - τ[k]| / δt`` [Nm/s].

    Args:
        tau: Torques, shape (T, n) [Nm].
        dt: Sample period [s].

    Returns:
        Shape (T - 1, n) (empty for fewer than two samples).
    """
    _check_series("tau", tau)
    return np.abs(np.diff(tau, axis=0)) / dt


def high_frequency_rms(x: FloatArray, dt: float, cutoff_hz: float = OSCILLATION_CUTOFF_HZ) -> FloatArray:
    """Per column, the RMS of the content above ``cutoff_hz`` (see the module docstring).

    Args:
        x: Signals, shape (T, n).
        dt: Sample period [s].
        cutoff_hz: Cut-off [Hz]; bins at or below it are removed.

    Returns:
        RMS per column, shape (n,) (units of ``x``); zeros for fewer than 4 samples.
    """
    _check_series("x", x)
    T = x.shape[0]
    if T < 4:
        return np.zeros(x.shape[1])
    ramp = np.linspace(0.0, 1.0, T)[:, None]
    r = x - (x[:1] + (x[-1:] - x[:1]) * ramp)
    X = np.fft.rfft(r, axis=0)
    X[np.fft.rfftfreq(T, dt) <= cutoff_hz] = 0.0
    hf = np.fft.irfft(X, n=T, axis=0)
    rms: FloatArray = np.sqrt(np.mean(hf**2, axis=0))
    return rms


def velocity_reversals(dq: FloatArray, threshold: float = REVERSAL_THRESHOLD) -> FloatArray:
    """Per joint, the number of velocity reversals with hysteresis ``±threshold``.

    Args:
        dq: Joint velocities, shape (T, n) [rad/s].
        threshold: Hysteresis [rad/s], > 0.

    Returns:
        Counts per joint, shape (n,) (as floats).
    """
    _check_series("dq", dq)
    if not threshold > 0.0:
        raise PhriError(f"velocity_reversals: threshold must be > 0, got {threshold}")
    out = np.zeros(dq.shape[1])
    for j in range(dq.shape[1]):
        s = np.sign(dq[:, j])[np.abs(dq[:, j]) > threshold]
        out[j] = float(np.count_nonzero(s[1:] != s[:-1]))
    return out


def _check_series(name: str, x: FloatArray) -> None:
    if x.ndim != 2:
        raise ShapeError(f"{name}: expected shape (T, n), got {x.shape}")


def run_metrics(
    rec: Recording, dt: float, limits: JointLimitSet, physical: JointLimitSet, *,
    task: str | None = None, t_from: float = 0.0,
) -> dict[str, Any]:
    """The metrics of the module docstring for one run.

    Args:
        rec: The run's recording.
        dt: Time between rows [s].
        limits: Reference limits (positions and velocities).
        physical: Physical limits (positions).
        task: Name of the main task (tracking error), or None.
        t_from: Only samples with ``t >= t_from`` [s] count.

    Returns:
        A JSON-serialisable mapping (angles in degrees where the key says ``_deg``).
    """
    keep = rec["t"] >= t_from
    q, dq = rec["truth/q"][keep], rec["truth/dq"][keep]
    tau = rec["truth/tau_motor"][keep]
    ref = limit_metrics(q, dq, None, limits.q_min, limits.q_max, limits.v_max, None, v_min=limits.v_min)
    phys = limit_metrics(
        q, dq, None, physical.q_min, physical.q_max, np.full(q.shape[1], np.inf), None
    )
    rate = torque_rate(tau, dt)
    rate_j = rate.max(axis=0, initial=0.0)
    hf = high_frequency_rms(tau, dt)
    margin = np.minimum(q - physical.q_min, physical.q_max - q).min(axis=0)
    out: dict[str, Any] = {
        "position_violation_rel": ref["position_max_violation_rel"],
        "position_violation_deg": math.degrees(ref["position_max_violation"]),
        "velocity_violation_rel": ref["velocity_max_violation_rel"],
        "physical_position_violation_rel": phys["position_max_violation_rel"],
        "min_distance_to_physical_limit_deg": np.degrees(margin).tolist(),
        "peak_torque_rate_nm_s": float(rate_j.max(initial=0.0)),
        "peak_torque_rate_joint": int(rate_j.argmax()) + 1,
        "peak_torque_rate_per_joint_nm_s": rate_j.tolist(),
        "hf_torque_rms_nm": float(np.sqrt(np.sum(hf**2))),
        "hf_torque_rms_per_joint_nm": hf.tolist(),
        "velocity_reversals": int(velocity_reversals(dq).sum()),
        "peak_overlay_torque_nm": np.abs(rec["command/tau"][keep]).max(axis=0).tolist(),
    }
    if task is not None and f"task/{task}/error" in rec:
        e = np.linalg.norm(rec[f"task/{task}/error"][keep], axis=1)
        out["tracking_rms_mm"] = float(np.sqrt(np.mean(e**2)) * 1e3)
        out["tracking_max_mm"] = float(e.max(initial=0.0) * 1e3)
    return out


# ------------------------------------------------------------------------------------------ limits


def scenario_limits(cfg: ScenarioConfig, robot: RobotConfig) -> tuple[JointLimitSet | None, JointLimitSet]:
    """The limits a scenario enforces and the physical limits.

    Args:
        cfg: The scenario.
        robot: Its robot.

    Returns:
        ``(enforced, physical)``. Enforced: the first ``joint_limits`` constraint (positions and
        velocities), else for a FIRAS solver the border of its critical zone (positions only),
        else None. Physical: the FIRAS solver's limits, else the robot's hardware range.
    """
    hw = JointLimitSet(
        np.array(robot.limits.position_min), np.array(robot.limits.position_max),
        -np.array(robot.limits.velocity_max), np.array(robot.limits.velocity_max), "hardware",
    )
    enforced: JointLimitSet | None = None
    for c in cfg.controller.constraints:
        if isinstance(c, JointLimitsConfig):
            lim = c.limits(RobotModel(robot))
            enforced = JointLimitSet(lim.c_min, lim.c_max, lim.v_min, lim.v_max, f"constraint {c.name}")
            break
    solver = cfg.controller.solver
    if isinstance(solver, FirasConfig):
        n = robot.dof
        rho0 = np.broadcast_to(np.asarray(solver.critical_distance, dtype=float), (n,))
        lo, hi = np.array(solver.position_min), np.array(solver.position_max)
        physical = JointLimitSet(lo, hi, hw.v_min, hw.v_max, "firas physical")
        if enforced is None:
            inf = np.full(n, np.inf)
            enforced = JointLimitSet(lo + rho0, hi - rho0, -inf, inf, "firas critical zone")
        return enforced, physical
    return enforced, hw


def entry_scenario(study: StudyResult, entry: StudyEntry) -> tuple[ScenarioConfig, RobotConfig]:
    """Reload the scenario (with its overrides and seed) that produced ``entry``."""
    run = next(r for r in study.config.runs if r.label == entry.label)
    overrides = dict(run.overrides)
    if run.seeds is not None:
        overrides["seed"] = entry.seed
    return load_scenario(run.scenario, overrides)


@dataclass
class _Run:
    label: str
    cfg: ScenarioConfig
    robot: RobotConfig
    rec: Recording
    dt: float
    enforced: JointLimitSet | None
    physical: JointLimitSet
    method: str


def _method(cfg: ScenarioConfig) -> str:
    s = cfg.controller.solver
    if isinstance(s, FirasConfig):
        name = "FIRAS, variable η" if s.variable_gain else "FIRAS"
        return f"{name} (η = {s.eta:g}, {s.hierarchy.kind})" if isinstance(s.eta, float) else name
    if any(isinstance(c, JointLimitsConfig) for c in cfg.controller.constraints):
        return f"SJS ({s.kind})"
    return f"no limits ({s.kind})"


def _runs(study: StudyResult) -> list[_Run]:
    runs = []
    for e in study.entries:
        cfg, robot = entry_scenario(study, e)
        enforced, physical = scenario_limits(cfg, robot)
        label = e.label if len(study.by_label(e.label)) == 1 else f"{e.label}_seed{e.seed}"
        runs.append(_Run(label, cfg, robot, e.recording(), float(e.report["dt"]), enforced, physical,
                         _method(cfg)))
    if not runs:
        raise PhriError(f"study {study.config.name!r}: no runs to compare")
    return runs


def _reference(runs: Sequence[_Run]) -> JointLimitSet:
    for r in runs:
        if r.enforced is not None and np.isfinite(r.enforced.v_max).any():
            return r.enforced
    for r in runs:
        if r.enforced is not None:
            return r.enforced
    return runs[0].physical


# ------------------------------------------------------------------------------------------ tables

_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("peak_torque_rate_nm_s", "peak dτ/dt [Nm/s]", "{:.0f}"),
    ("peak_torque_rate_joint", "at joint", "{:d}"),
    ("hf_torque_rms_nm", "τ RMS > 2 Hz [Nm]", "{:.3f}"),
    ("velocity_reversals", "q̇ reversals", "{:d}"),
    ("peak_overlay_max_nm", "max |τ - g| [Nm]", "{:.1f}"),
    ("position_violation_rel", "q excess [% range]", "{:.4%}"),
    ("velocity_violation_rel", "q̇ excess [% limit]", "{:.3%}"),
    ("physical_position_violation_rel", "q past physical [% range]", "{:.3%}"),
    ("tracking_rms_mm", "e RMS [mm]", "{:.2f}"),
    ("tracking_max_mm", "e max [mm]", "{:.2f}"),
)


def metrics_table(rows: dict[str, dict[str, Any]]) -> str:
    """A markdown table, one row per run (label and method), the metrics side by side."""
    head = "| run | method | " + " | ".join(c[1] for c in _COLUMNS) + " |"
    sep = "|" + "---|" * (len(_COLUMNS) + 2)
    lines = [head, sep]
    for label, m in rows.items():
        cells = []
        for key, _, fmt in _COLUMNS:
            v = m.get(key)
            cells.append("–" if v is None else fmt.format(v))
        lines.append(f"| {label} | {m.get('method', '')} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _write_metrics(name: str, runs: Sequence[_Run], out_dir: Path, *, task: str | None,
                   t_from: float = 0.0) -> tuple[dict[str, dict[str, Any]], list[Path]]:
    ref = _reference(runs)
    rows: dict[str, dict[str, Any]] = {}
    for r in runs:
        m = run_metrics(r.rec, r.dt, ref, r.physical, task=task, t_from=t_from)
        m["peak_overlay_max_nm"] = float(max(m["peak_overlay_torque_nm"]))
        m["method"] = r.method
        rows[r.label] = m
    table = metrics_table(rows)
    doc = {
        "definitions": {
            "reference_limits": ref.source,
            "position_violation_rel": "max excess of q over the reference limits / (q_max - q_min)",
            "velocity_violation_rel": "max excess of q̇ over the reference velocity limit / that limit",
            "peak_torque_rate_nm_s": "max over joints and samples of |Δτ_motor| / δt",
            "hf_torque_rms_nm": f"sqrt(sum over joints of the RMS² of τ_motor above "
                                f"{OSCILLATION_CUTOFF_HZ:g} Hz), end-point trend removed",
            "velocity_reversals": f"direction reversals of q̇ with ±{math.degrees(REVERSAL_THRESHOLD):g}°/s "
                                  "hysteresis, summed over joints",
            "t_from_s": t_from,
        },
        "reference_limits_deg": {
            "q_min": np.degrees(ref.q_min).tolist(), "q_max": np.degrees(ref.q_max).tolist(),
            "v_min": np.degrees(ref.v_min).tolist(), "v_max": np.degrees(ref.v_max).tolist(),
        },
        "runs": rows,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    js = out_dir / f"{name}_metrics.json"
    js.write_text(json.dumps(doc, indent=2, allow_nan=False, default=_finite))
    md = out_dir / f"{name}_metrics.md"
    md.write_text(f"# {name}\n\nReference limits: {ref.source}.\n\n{table}\n")
    print(table)
    return rows, [js, md]


def _finite(value: Any) -> Any:
    if isinstance(value, np.floating | np.integer):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


# ----------------------------------------------------------------------------------------- figures


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _joint_legend(ax: Axes, n: int) -> None:
    ax.legend([f"q{j + 1}" for j in range(n)], fontsize=7, ncol=2, loc="lower left")


def _normalised(q: FloatArray, physical: JointLimitSet) -> FloatArray:
    """``q / q̄`` on the upper side and ``q / |q_|`` on the lower side (thesis Fig. 3.9)."""
    out: FloatArray = np.where(q >= 0.0, q / physical.q_max, q / np.abs(physical.q_min))
    return out


def _tcp_positions(run: _Run) -> tuple[FloatArray, FloatArray | None]:
    model = RobotModel(run.robot)
    q, dq = run.rec["truth/q"], run.rec["truth/dq"]
    x = np.zeros((len(q), 3))
    for k in range(len(q)):
        x[k] = model.update(q[k], dq[k]).frame("tcp").p
    task = run.cfg.controller.tasks[0].name
    key = f"task/{task}/error"
    xd = x + run.rec[key] if key in run.rec and run.rec[key].shape[1] == 3 else None
    return x, xd


def circle_comparison(study: StudyResult, out_dir: Path) -> list[Path]:
    """Ch. 3.4.1: Fig. 3.8 (end-effector position), Fig. 3.9 (joints and torques), metric table.

    Args:
        study: The finished study (runs of the same circle with different methods).
        out_dir: Where to write ``fig_3_8_tcp.png``, ``fig_3_9_joints_torques.png`` and
            ``circle_methods_metrics.{json,md}``.

    Returns:
        The paths written.
    """
    runs = _runs(study)
    rows, paths = _write_metrics("circle_methods", runs, out_dir, task=runs[0].cfg.controller.tasks[0].name)

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, r in enumerate(runs):
        x, xd = _tcp_positions(r)
        t = r.rec["t"]
        for c, ax in enumerate(axes):
            if i == 0 and xd is not None:
                ax.plot(t, xd[:, c], "k--", lw=1.0, label="desired")
            ax.plot(t, x[:, c], lw=1.0, label=r.label)
            ax.set_ylabel(f"{'xyz'[c]} [m]")
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{study.config.name}: end-effector position (Fig. 3.8)", fontsize=10)
    paths.append(_save(fig, out_dir / "fig_3_8_tcp.png"))

    n = runs[0].rec["truth/q"].shape[1]
    fig, axes = plt.subplots(len(runs), 2, figsize=(13, 3.0 * len(runs)), sharex=True, squeeze=False)
    for i, r in enumerate(runs):
        t = r.rec["t"]
        ax = axes[i, 0]
        ax.plot(t, _normalised(r.rec["truth/q"], r.physical), lw=1.0)
        for y in (-1.0, 1.0):
            ax.axhline(y, color="0.5", ls="--", lw=0.8)
        if r.enforced is not None:
            edges = np.concatenate([_normalised(r.enforced.q_max[None, :], r.physical)[0],
                                    _normalised(r.enforced.q_min[None, :], r.physical)[0]])
            for y in np.unique(np.round(edges[np.isfinite(edges)], 3)):
                ax.axhline(float(y), color="0.7", ls=":", lw=0.7)
        ax.set_ylabel("q / q_limit")
        m = rows[r.label]
        ax.set_title(f"({chr(97 + i)}) {r.label}: {r.method}", fontsize=9, loc="left")
        ax2 = axes[i, 1]
        ax2.plot(t, r.rec["truth/tau_motor"], lw=0.9)
        ax2.set_ylabel("τ [Nm]")
        ax2.set_title(
            f"peak dτ/dt {m['peak_torque_rate_nm_s']:.0f} Nm/s (q{m['peak_torque_rate_joint']}), "
            f"τ RMS > {OSCILLATION_CUTOFF_HZ:g} Hz {m['hf_torque_rms_nm']:.2f} Nm, "
            f"{m['velocity_reversals']} q̇ reversals", fontsize=8, loc="left",
        )
        if i == 0:
            _joint_legend(ax, n)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.suptitle(f"{study.config.name}: normalised joint positions (dashed: physical limits, dotted: "
                 "critical zone / SJS limits) and joint torques (Fig. 3.9)", fontsize=10)
    paths.append(_save(fig, out_dir / "fig_3_9_joints_torques.png"))
    return paths


def _limit_lines(ax: Axes, lo: float, hi: float, *, style: str = "--") -> None:
    for y in (lo, hi):
        if math.isfinite(y):
            ax.axhline(y, color="0.5", ls=style, lw=0.8)


def velocity_limits_figure(study: StudyResult, out_dir: Path) -> list[Path]:
    """Ch. 3.4.2: joint positions and velocities against their limits (Fig. 3.12), metric table.

    One figure per run, ``fig_3_12_<label>.png``: a row per joint, position (left) and velocity
    (right) in degrees, limits dashed.
    """
    runs = _runs(study)
    _, paths = _write_metrics("velocity_limits", runs, out_dir, task=runs[0].cfg.controller.tasks[0].name)
    for r in runs:
        lim = r.enforced if r.enforced is not None else r.physical
        t = r.rec["t"]
        q, dq = np.degrees(r.rec["truth/q"]), np.degrees(r.rec["truth/dq"])
        n = q.shape[1]
        fig, axes = plt.subplots(n, 2, figsize=(11, 1.5 * n + 1), sharex=True, squeeze=False)
        for j in range(n):
            axes[j, 0].plot(t, q[:, j], lw=1.0)
            _limit_lines(axes[j, 0], math.degrees(lim.q_min[j]), math.degrees(lim.q_max[j]))
            axes[j, 0].set_ylabel(f"q{j + 1} [°]", fontsize=8)
            axes[j, 1].plot(t, dq[:, j], lw=1.0)
            _limit_lines(axes[j, 1], math.degrees(lim.v_min[j]), math.degrees(lim.v_max[j]))
            axes[j, 1].set_ylabel(f"q̇{j + 1} [°/s]", fontsize=8)
            for ax in axes[j]:
                ax.tick_params(labelsize=7)
        axes[-1, 0].set_xlabel("t [s]")
        axes[-1, 1].set_xlabel("t [s]")
        fig.suptitle(f"{r.label}: joint positions and velocities, limits dashed (Fig. 3.12)", fontsize=10)
        paths.append(_save(fig, out_dir / f"fig_3_12_{r.label}.png"))
    return paths


def push_figure(study: StudyResult, out_dir: Path) -> list[Path]:
    """Ch. 3.4.2: a person pushes the joints towards their limits (Fig. 3.13), metric table.

    One figure per run, ``fig_3_13_<label>.png``: normalised joint positions, velocities and
    accelerations (by the reference limits), joint torques and the true external torques; the
    samples with an external torque (the pushes) shaded.
    """
    runs = _runs(study)
    task = runs[0].cfg.controller.tasks[0].name
    _, paths = _write_metrics("push", runs, out_dir, task=task)
    ref = _reference(runs)
    a_lim = _acceleration_limits(runs)
    for r in runs:
        t = r.rec["t"]
        q, dq, ddq = r.rec["truth/q"], r.rec["truth/dq"], r.rec["truth/ddq"]
        n = q.shape[1]
        fig, axes = plt.subplots(5, 1, figsize=(10, 12), sharex=True)
        half = 0.5 * (ref.q_max - ref.q_min)
        mid = 0.5 * (ref.q_max + ref.q_min)
        axes[0].plot(t, (q - mid) / half, lw=1.0)
        axes[0].set_ylabel("(q - mid) / half range")
        axes[1].plot(t, np.where(dq >= 0.0, dq / ref.v_max, dq / np.abs(ref.v_min)), lw=1.0)
        axes[1].set_ylabel("q̇ / v_limit")
        for ax in axes[:2]:
            _limit_lines(ax, -1.0, 1.0)
        if a_lim is not None:
            axes[2].plot(t, ddq / a_lim, lw=0.8)
            _limit_lines(axes[2], -1.0, 1.0)
            axes[2].set_ylabel("q̈ / a_max (true)")
        else:
            axes[2].plot(t, np.degrees(ddq), lw=0.8)
            axes[2].set_ylabel("q̈ [°/s²] (true)")
        axes[3].plot(t, r.rec["truth/tau_motor"], lw=0.9)
        axes[3].set_ylabel("τ [Nm]")
        axes[4].plot(t, r.rec["truth/tau_ext"], lw=0.9)
        axes[4].set_ylabel("τ_ext [Nm] (true)")
        axes[4].set_xlabel("t [s]")
        pushed = np.abs(r.rec["truth/tau_ext"]).max(axis=1) > PUSH_THRESHOLD
        for t0, t1 in _windows(t, pushed):
            for ax in axes:
                ax.axvspan(t0, t1, color="0.9", zorder=0)
        _joint_legend(axes[0], n)
        fig.suptitle(f"{r.label} ({r.method}): pushed towards the joint limits (Fig. 3.13)", fontsize=10)
        paths.append(_save(fig, out_dir / f"fig_3_13_{r.label}.png"))
    return paths


def _windows(t: FloatArray, mask: NDArray[np.bool_]) -> list[tuple[float, float]]:
    """Start and end times [s] of the runs of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return [(float(t[a]), float(t[b - 1])) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _acceleration_limits(runs: Sequence[_Run]) -> FloatArray | None:
    for r in runs:
        for c in r.cfg.controller.constraints:
            if isinstance(c, JointLimitsConfig):
                a: FloatArray = c.limits(RobotModel(r.robot)).a_max
                return a
    return None
