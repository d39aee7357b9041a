"""Thesis chapter 6 (DCTS against projector and QP solvers): figures and numbers of ``configs/studies/ch6_*``.

Figure functions follow the study interface ``fn(study: StudyResult, out_dir: Path) -> list[Path]``
and each writes ``ch6_summary_<name>.json`` with the measured numbers:

- `rotation_figures`: 6.2.1 rotation task (Fig. 6.1-6.2): task error, acceleration energy,
  task-space and null-space kinetic energy per solver, and the ratios to the OSC run;
- `drill_figures`: drill teaching (Fig. 6.3-6.4): acceleration and kinetic energy, motion of the
  tool in the free coordinates, task error, and the numbers of `drill_numbers`;
- `payload_figures`: 6.2.2 unmodelled payload (Fig. 6.10): acceleration energy and the tool's
  motion, with the sign of its vertical motion per solver;
- `octagon_figures`: the octagon star (Fig. 6.5-6.8, Table 6.2): path, joint positions,
  velocities and torques against the Table 6.1 limits, average position and acceleration errors.

**Quantities** (replayed on the recorded true states ``q, q̇, q̈`` through `RobotModel`; task 1 is
the scenario's first task, ``J ∈ R^{m×n}`` its Jacobian):

- acceleration energy (eq. 6.3) ``E_acc = ½ τ_cᵀ M⁻¹ τ_c`` with ``τ_c = τ - g`` the overlay torque
  sent to the robot (recorded by the runner);
- task-space kinetic energy ``E_t = ½ ẋᵀ Λ ẋ``, ``ẋ = J q̇``, ``Λ = (J M⁻¹ Jᵀ)⁻¹``; null-space
  kinetic energy ``E_n = ½ q̇_nᵀ M q̇_n``, ``q̇_n = q̇ - M⁻¹ Jᵀ Λ J q̇`` (dynamically consistent split,
  ``E_t + E_n = ½ q̇ᵀ M q̇``);
- octagon position error: distance of the tool to the star path (the 16 segments centre-vertex);
  acceleration error ``‖ẍ_cmd - ẍ‖`` with ``ẍ_cmd`` the task's commanded acceleration at the true
  state and ``ẍ = J q̈ + J̇ q̇`` the true one; beside it the torque-level error
  ``‖ẍ_cmd - ẍ_τ‖``, ``ẍ_τ = J M⁻¹ (τ - ν - g) + J̇ q̇`` what the drive torque produces in the model
  (no friction, joint damping, push or estimation lag): the thesis's Table 6.2 error grows "only
  when the task was scaled", i.e. it is this solver-level quantity.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from service.config.robot import RobotConfig
from service.config.scenario import ScenarioConfig, load_scenario
from service.errors import ConfigError
from service.model.robot_model import RobotModel
from service.model.snapshot import FloatArray, ModelSnapshot
from service.scenario.recording import Recording
from service.scenario.study import StudyEntry, StudyResult
from service.tasks.factory import build_task

PUSH_THRESHOLD = 1e-3
"""A sample counts as pushed when some true external joint torque exceeds this [Nm]."""


@dataclass
class Ch6Series:
    """Per-row quantities of one run (arrays of length T unless noted).

    Attributes:
        t: Controller time [s].
        x: Tool position (T, 3) [m].
        error: Norm of task 1's error [task units].
        e_acc: Acceleration energy ``½ τ_cᵀ M⁻¹ τ_c`` (eq. 6.3).
        e_task: Task-space kinetic energy [J].
        e_null: Null-space kinetic energy [J].
        ddx_cmd: Task 1's commanded acceleration (T, m).
        ddx: Task 1's true acceleration (T, m).
        ddx_tau: Task 1's acceleration produced by the drive torque alone in the model,
            ``J M⁻¹ (τ - ν - g) + J̇ q̇`` at the true state (T, m): no friction, damping or push.
        q: True joint positions (T, n) [rad].
        dq: True joint velocities (T, n) [rad/s].
        tau: Total motor torque (T, n) [Nm].
        pushed: True where an external wrench acts.
        scaling: The solver's task scaling factors (T, n_tasks) (1 where a task is realised).
        xd: Tool linear velocity (T, 3) [m/s], world axes.
        xdd: Tool linear acceleration ``J_p q̈ + J̇_p q̇`` (T, 3) [m/s²], world axes.
        e: Task 1's error per coordinate (T, m) [task units].
        active: Active constraint rows of the solver per cycle (T,).
    """

    t: FloatArray
    x: FloatArray
    error: FloatArray
    e_acc: FloatArray
    e_task: FloatArray
    e_null: FloatArray
    ddx_cmd: FloatArray
    ddx: FloatArray
    ddx_tau: FloatArray
    q: FloatArray
    dq: FloatArray
    tau: FloatArray
    pushed: FloatArray
    scaling: FloatArray
    xd: FloatArray
    xdd: FloatArray
    e: FloatArray
    active: FloatArray


def replay(rec: Recording, scenario: ScenarioConfig, robot: RobotConfig) -> Ch6Series:
    """Replay the scenario's first task on the recorded true states (see the module docstring)."""
    model = RobotModel(robot)
    task = build_task(scenario.controller.tasks[0], model)
    t, q, dq, ddq = rec["t"], rec["truth/q"], rec["truth/dq"], rec["truth/ddq"]
    n = len(t)
    m = task.dim
    x = np.zeros((n, 3))
    err = np.zeros(n)
    e_task = np.zeros(n)
    e_null = np.zeros(n)
    ddx_cmd = np.zeros((n, m))
    ddx = np.zeros((n, m))
    ddx_tau = np.zeros((n, m))
    xd = np.zeros((n, 3))
    xdd = np.zeros((n, 3))
    e = np.zeros((n, m))
    tau = rec["truth/tau_motor"]
    for k in range(n):
        snap = model.update(q[k], dq[k], float(t[k]))
        if k == 0:
            task.reset(snap, float(t[k]))
        terms = task.compute(snap, float(t[k]))
        tcp = snap.frame("tcp")
        x[k] = tcp.p
        xd[k] = tcp.J[:3] @ dq[k]
        xdd[k] = tcp.J[:3] @ ddq[k] + tcp.dJdq[:3]
        e[k] = terms.error
        err[k] = float(np.linalg.norm(terms.error))
        J = terms.J
        MiJT = snap.M_inv @ J.T
        lam = np.linalg.pinv(J @ MiJT, rcond=1e-10)
        v = J @ dq[k]
        e_task[k] = 0.5 * float(v @ lam @ v)
        dqn = dq[k] - MiJT @ (lam @ v)
        e_null[k] = 0.5 * float(dqn @ snap.M @ dqn)
        ddx_cmd[k] = terms.ddx
        ddx[k] = J @ ddq[k] + terms.dJdq
        ddx_tau[k] = MiJT.T @ (tau[k] - snap.nu - snap.g) + terms.dJdq
    pushed = np.abs(rec["truth/tau_ext"]).max(axis=1) > PUSH_THRESHOLD
    return Ch6Series(t=t, x=x, error=err, e_acc=rec["acceleration_energy"], e_task=e_task, e_null=e_null,
                     ddx_cmd=ddx_cmd, ddx=ddx, ddx_tau=ddx_tau, q=q, dq=dq, tau=tau,
                     pushed=pushed.astype(float), scaling=np.atleast_2d(rec["solver/scaling"].T).T,
                     xd=xd, xdd=xdd, e=e, active=np.asarray(rec["solver/active_rows"], dtype=float))


def _entry_scenario(study: StudyResult, entry: StudyEntry) -> tuple[ScenarioConfig, RobotConfig]:
    run = next(r for r in study.config.runs if r.label == entry.label)
    overrides = dict(run.overrides)
    overrides["seed"] = entry.seed
    return load_scenario(run.scenario, overrides)


def _series(study: StudyResult) -> dict[str, tuple[Ch6Series, StudyEntry, ScenarioConfig]]:
    out = {}
    for e in study.entries:
        sc, robot = _entry_scenario(study, e)
        out[e.label] = (replay(e.recording(), sc, robot), e, sc)
    if not out:
        raise ConfigError("ch6: the study has no runs")
    return out


def _write_summary(out_dir: Path, name: str, data: dict[str, Any]) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"ch6_summary_{name}.json"
    path.write_text(json.dumps(data, indent=2, default=float))
    return path


def _shade(ax: Any, s: Ch6Series) -> None:
    on = s.pushed > 0
    if on.any():
        ax.axvspan(float(s.t[on][0]), float(s.t[on][-1]), color="g", alpha=0.12)


def _pair_figure(series: dict[str, tuple[Ch6Series, StudyEntry, ScenarioConfig]], path: Path, title: str,
                 left: tuple[str, str], right: tuple[str, str]) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for ax, (attr, label) in zip(axes, (left, right), strict=True):
        for name, (s, _, _) in series.items():
            ax.plot(s.t, getattr(s, attr), lw=1.0, label=name)
            _shade(ax, s)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(label)
        if attr in ("e_null", "e_acc"):
            ax.set_yscale("symlog", linthresh=1e-6)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def energy_numbers(s: Ch6Series) -> dict[str, float]:
    """Mean acceleration energy, peaks and final values of the kinetic energies of one run."""
    return {
        "acceleration_energy_mean": float(s.e_acc.mean()),
        "task_kinetic_max_j": float(s.e_task.max()),
        "null_kinetic_max_j": float(s.e_null.max()),
        "null_kinetic_final_j": float(s.e_null[-1]),
        "error_final": float(s.error[-1]),
    }


def rest_energy_ratios(snap: ModelSnapshot, J: FloatArray, r: FloatArray) -> dict[str, float]:
    """Acceleration-energy ratios to OSC of one task command at rest, in closed form.

    At ``q̇ = 0`` (``ν = 0``) the strict QP realises ``J q̈ = r`` exactly and its last level picks
    the null-space part: QP-MD (``min ‖q̈ + D q̇‖ = ‖q̈‖``) takes ``q̈ = J⁺ r`` (Euclidean
    pseudo-inverse), QP-MT (``min ‖τ - g‖``) takes ``τ_c = (J M⁻¹)⁺ r``, OSC takes
    ``τ_c = Jᵀ Λ r`` with ``Λ = (J M⁻¹ Jᵀ)⁻¹`` (the minimiser of eq. 6.3). The ratios
    ``τ_cᵀ M⁻¹ τ_c / rᵀ Λ r`` depend on the posture and on the direction of ``r`` only, not on
    the gains (they scale ``r``) or on the duration.

    Args:
        snap: Snapshot at rest.
        J: Task Jacobian ``J ∈ R^{m×nv}``.
        r: Task acceleration command ``r ∈ R^m`` (any scale).

    Returns:
        ``{"qp_md": E_MD / E_OSC, "qp_mt": E_MT / E_OSC}``.
    """
    Mi = snap.M_inv
    lam = np.linalg.inv(J @ Mi @ J.T)
    e_osc = float(r @ lam @ r)
    tau_md = snap.M @ (np.linalg.pinv(J) @ r)
    tau_mt = np.linalg.pinv(J @ Mi) @ r
    return {"qp_md": float(tau_md @ Mi @ tau_md) / e_osc, "qp_mt": float(tau_mt @ Mi @ tau_mt) / e_osc}


def rotation_figures(study: StudyResult, out_dir: Path) -> list[Path]:
    """Fig. 6.1 (task error, acceleration energy) and Fig. 6.2 (task and null-space kinetic energy).

    The summary gives, per run, the mean and peak acceleration energy (eq. 6.3 is instantaneous;
    the mean over the run is its time integral over the duration) and their ratios to the OSC
    run of the same scenario (the run whose solver is ``augmented``), and per scenario the
    closed-form ratios at the start (`rest_energy_ratios`).
    """
    series = _series(study)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    groups: dict[str, list[str]] = {}
    for k, (_, _, sc) in series.items():
        groups.setdefault(sc.name, []).append(k)
    for name, labels in groups.items():
        sub = {k: series[k] for k in labels}
        tag = "" if name == "ch6_rotation" else "_" + name.removeprefix("ch6_rotation_")
        paths += [
            _pair_figure(sub, out_dir / f"fig_6_1{tag}.png", f"Fig. 6.1: 2-D rotation task ({name})",
                         ("error", "orientation error [rad]"), ("e_acc", "acceleration energy ½τᵀM⁻¹τ")),
            _pair_figure(sub, out_dir / f"fig_6_2{tag}.png", f"Fig. 6.2: kinetic energy ({name})",
                         ("e_task", "task-space kinetic energy [J]"),
                         ("e_null", "null-space kinetic energy [J]")),
        ]
    summary: dict[str, Any] = {}
    for k, (s, _, _) in series.items():
        summary[k] = {**energy_numbers(s), "acceleration_energy_peak": float(s.e_acc.max())}
    ratios: dict[str, dict[str, float]] = {}
    rest: dict[str, dict[str, float]] = {}
    for name, labels in groups.items():
        ref = next((k for k in labels if series[k][2].controller.solver.kind == "augmented"), None)
        sc = series[labels[0]][2]
        robot = load_scenario(next(r for r in study.config.runs if r.label == labels[0]).scenario)[1]
        model = RobotModel(robot)
        task = build_task(sc.controller.tasks[0], model)
        snap = model.update(np.array(sc.initial.q), np.zeros(model.nv), 0.0)
        task.reset(snap, 0.0)
        terms = task.compute(snap, 0.0)
        rest[name] = rest_energy_ratios(snap, terms.J, terms.ddx - terms.dJdq)
        if ref is None:
            continue
        for k in labels:
            ratios[k] = {
                "mean": summary[k]["acceleration_energy_mean"] / summary[ref]["acceleration_energy_mean"],
                "peak": summary[k]["acceleration_energy_peak"] / summary[ref]["acceleration_energy_peak"],
                "null_kinetic_max_j": summary[k]["null_kinetic_max_j"],
            }
    summary["acceleration_energy_ratio_to_osc"] = {k: v["mean"] for k, v in ratios.items()}
    summary["energy_ratios_to_osc"] = ratios
    summary["rest_energy_ratios_closed_form"] = rest
    paths.append(_write_summary(out_dir, "rotation", summary))
    return paths


def _motion_figure(series: dict[str, tuple[Ch6Series, StudyEntry, ScenarioConfig]], path: Path,
                   title: str) -> Path:
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for k, lab in enumerate("xyz"):
        for name, (s, _, _) in series.items():
            axes[k].plot(s.t, (s.x[:, k] - s.x[0, k]) * 1e3, lw=1.0, label=name)
            _shade(axes[k], s)
        axes[k].set_xlabel("t [s]")
        axes[k].set_ylabel(f"Δ{lab} tool [mm]")
    axes[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


DRILL_NEWTON_WINDOW = (0.05, 0.07)
"""Interval after the push's onset [s] over which the tool's initial acceleration is averaged:
after the task's own transient (ω_n = √K ≈ 32 rad/s for K = 1000), before a limit binds."""

DRILL_VARIANT = "_ext"
"""Label suffix of the drill runs whose task rows compensate ``J M⁻¹ τ_ext`` (eq. 6.4e); they
are drawn beside the OSC run in figures of their own (``fig_6_3_ext.png``, ``fig_6_4_ext.png``)."""


def newton_acceleration(snap: ModelSnapshot, J: FloatArray, force: FloatArray) -> FloatArray:
    """Tool acceleration a push ``force`` produces at rest under a task held by OSC [m/s²].

    The task rows ``J ∈ R^{m×nv}`` are held (``J q̈ = 0`` with dynamically consistent
    redundancy resolution), so ``q̈ = N̄ M⁻¹ J_pᵀ f`` with ``N̄ = I - M⁻¹ Jᵀ Λ J``,
    ``Λ = (J M⁻¹ Jᵀ)⁻¹`` and ``ẍ = J_p q̈`` (thesis: "ẍ = Λ⁻¹ f_ext in the null space").

    Args:
        snap: Snapshot at rest.
        J: Task Jacobian ``J ∈ R^{m×nv}``.
        force: Force at the TCP ``f ∈ R^3`` [N], world axes.

    Returns:
        ``ẍ ∈ R^3`` [m/s²], world axes.
    """
    Mi = snap.M_inv
    Jp = snap.frame("tcp").J[:3]
    a0 = Mi @ (Jp.T @ force)
    lam = np.linalg.inv(J @ Mi @ J.T)
    return Jp @ (a0 - Mi @ (J.T @ (lam @ (J @ a0))))


def drill_numbers(s: Ch6Series, entry: StudyEntry, robot: RobotConfig) -> dict[str, Any]:
    """Fig. 6.3-6.4 numbers of one drill run.

    Tool displacement along the push (world x) at the push's end and at the end of the run,
    peak tool speed, the tool's initial acceleration under the push (averaged over
    `DRILL_NEWTON_WINDOW`), rotational errors per coordinate (peak, at the push's end, final),
    energies, null-space motion (joint 7's travel), the share of cycles with active constraint
    rows, and the maxima against the robot's hardware limits (``|q̇| / v_max``, ``|τ| / τ_max``,
    the smallest distance to the position range).
    """
    on = s.pushed > 0
    idx = np.flatnonzero(on)
    end = int(idx[-1]) if on.any() else len(s.t) - 1
    t_on = float(s.t[idx[0]]) if on.any() else float(s.t[0])
    win = (s.t >= t_on + DRILL_NEWTON_WINDOW[0]) & (s.t <= t_on + DRILL_NEWTON_WINDOW[1])
    lim = robot.limits
    q_min, q_max = np.array(lim.position_min), np.array(lim.position_max)
    active = s.active > 0
    stops = [ev for ev in entry.report.get("events", []) if ev["kind"] in ("stop", "reject")]
    return {
        **energy_numbers(s),
        "ok": entry.report["ok"],
        "solver_failures": entry.report.get("controller", {}).get("solver_failures"),
        "first_stop_or_reject": stops[0] if stops else None,
        "push_s": [t_on, float(s.t[end])],
        "dx_push_end_m": float(s.x[end, 0] - s.x[0, 0]),
        "dx_final_m": float(s.x[-1, 0] - s.x[0, 0]),
        "tool_displacement_at_push_end_m": (s.x[end] - s.x[0]).tolist(),
        "tool_displacement_final_m": (s.x[-1] - s.x[0]).tolist(),
        "tool_speed_max_m_s": float(np.linalg.norm(s.xd, axis=1).max()),
        "tool_initial_acceleration_m_s2": s.xdd[win].mean(axis=0).tolist() if win.any() else None,
        "rotation_error_max_rad": np.abs(s.e).max(axis=0).tolist(),
        "rotation_error_push_end_rad": s.e[end].tolist(),
        "rotation_error_final_rad": s.e[-1].tolist(),
        "kinetic_at_push_end_j": float(s.e_task[end] + s.e_null[end]),
        "kinetic_final_j": float(s.e_task[-1] + s.e_null[-1]),
        "joint7_travel_rad": float(np.abs(np.diff(s.q[:, 6])).sum()),
        "constraint_active_share": float(active.mean()),
        "constraint_first_active_s": float(s.t[active][0]) if active.any() else None,
        "velocity_ratio_max": (np.abs(s.dq) / np.array(lim.velocity_max)).max(axis=0).tolist(),
        "torque_ratio_max": (np.abs(s.tau) / np.array(lim.torque_max)).max(axis=0).tolist(),
        "position_range_margin_min_rad": float(np.minimum(q_max - s.q, s.q - q_min).min()),
    }


def _drill_figures(series: dict[str, tuple[Ch6Series, StudyEntry, ScenarioConfig]], out_dir: Path,
                   tag: str = "") -> list[Path]:
    """Fig. 6.3 (acceleration and kinetic energy) and Fig. 6.4 (motion, task error) as in the thesis."""
    colours = {name: f"C{i}" for i, name in enumerate(series)}
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    # The thesis amplifies OSC's kinetic energy x20 in Fig. 6.3(b); here the runs share one
    # scale (OSC's is not the smallest once the velocity limits bind).
    for name, (s, _, _) in series.items():
        ax[0].plot(s.t, s.e_acc, lw=1.0, color=colours[name], label=name)
        ax[1].plot(s.t, s.e_task + s.e_null, lw=1.0, color=colours[name], label=name)
    ax[0].set_ylabel("acceleration energy ½τᵀM⁻¹τ")
    ax[0].set_yscale("log")
    ax[0].set_ylim(bottom=1e-4)
    ax[1].set_ylabel("kinetic energy ½q̇ᵀMq̇ [J]")
    for a, panel in zip(ax, "ab", strict=True):
        _shade(a, next(iter(series.values()))[0])
        a.set_xlabel(f"t [s]\n({panel})")
        a.legend(fontsize=7)
    fig.suptitle(f"Fig. 6.3{tag}: drill teaching, 10 N along +x for 400 ms (green: push)", fontsize=10)
    fig.tight_layout()
    p3 = out_dir / f"fig_6_3{tag}.png"
    fig.savefig(p3, dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    styles = ("-", "--", ":")
    for name, (s, _, _) in series.items():
        for k, lab in enumerate("xyz"):
            ax[0].plot(s.t, (s.x[:, k] - s.x[0, k]) * 1e3, ls=styles[k], lw=1.0, color=colours[name],
                       label=f"{name} {lab}")
        for k in range(s.e.shape[1]):
            ax[1].plot(s.t, np.degrees(s.e[:, k]), ls=styles[k], lw=1.0, color=colours[name],
                       label=f"{name} e_{'xy'[k] if s.e.shape[1] == 2 else k}")
    ax[0].set_ylabel("tool motion Δx, Δy, Δz [mm]")
    ax[1].set_ylabel("orientation error [deg]")
    for a, panel in zip(ax, "ab", strict=True):
        _shade(a, next(iter(series.values()))[0])
        a.set_xlabel(f"t [s]\n({panel})")
        a.legend(fontsize=6, ncol=2)
    fig.suptitle(f"Fig. 6.4{tag}: (a) motion in the Cartesian null space, (b) task error (green: push)",
                 fontsize=10)
    fig.tight_layout()
    p4 = out_dir / f"fig_6_4{tag}.png"
    fig.savefig(p4, dpi=110)
    plt.close(fig)
    return [p3, p4]


def drill_figures(study: StudyResult, out_dir: Path) -> list[Path]:
    """Fig. 6.3 (acceleration and kinetic energy) and Fig. 6.4 (tool motion, task error).

    Runs labelled with the `DRILL_VARIANT` suffix get figures of their own beside the runs
    without a ``τ_ext`` term whose label is their base (``dcts_ext`` beside ``osc``). The summary
    holds `drill_numbers` per run and, under ``newton``, the tool acceleration
    `newton_acceleration` predicts at the start for the scenario's push.
    """
    series = _series(study)
    out_dir.mkdir(parents=True, exist_ok=True)
    main = {k: v for k, v in series.items() if not k.endswith(DRILL_VARIANT)}
    ext = {k: v for k, v in series.items() if k.endswith(DRILL_VARIANT)}
    paths = _drill_figures(main or series, out_dir)
    if ext:
        ref = {k: v for k, v in main.items() if v[2].controller.solver.kind == "augmented"}
        paths += _drill_figures({**ref, **ext}, out_dir, DRILL_VARIANT)
    summary: dict[str, Any] = {}
    robot: RobotConfig | None = None
    for k, (s, e, _) in series.items():
        robot = _entry_scenario(study, e)[1]
        summary[k] = drill_numbers(s, e, robot)
    sc0 = next(iter(series.values()))[2]
    if robot is not None and sc0.sim.wrenches:
        model = RobotModel(robot)
        task = build_task(sc0.controller.tasks[0], model)
        snap = model.update(np.array(sc0.initial.q), np.zeros(model.nv), 0.0)
        task.reset(snap, 0.0)
        force = np.array(sc0.sim.wrenches[0].force, dtype=float)
        summary["newton"] = {"force_n": force.tolist(),
                             "tool_acceleration_m_s2": newton_acceleration(snap, task.compute(snap, 0.0).J,
                                                                           force).tolist()}
    paths.append(_write_summary(out_dir, "drill", summary))
    return paths


def vertical_motion(s: Ch6Series, horizon: float) -> float:
    """Vertical displacement of the tool ``horizon`` [s] after the start [m]."""
    k = min(int(np.searchsorted(s.t, s.t[0] + horizon)), len(s.t) - 1)
    return float(s.x[k, 2] - s.x[0, 2])


def payload_figures(study: StudyResult, out_dir: Path) -> list[Path]:
    """Fig. 6.10: acceleration energy and tool motion; summary with the sign of the vertical motion."""
    series = _series(study)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [
        _pair_figure(series, out_dir / "fig_6_10a.png", "Fig. 6.10(a): unmodelled 4.1 kg payload",
                     ("e_acc", "acceleration energy ½τᵀM⁻¹τ"), ("error", "orientation error [rad]")),
        _motion_figure(series, out_dir / "fig_6_10b.png", "Fig. 6.10(b): tool motion"),
    ]
    summary: dict[str, Any] = {}
    for k, (s, e, _) in series.items():
        dz = vertical_motion(s, 0.1)
        summary[k] = {**energy_numbers(s), "ok": e.report["ok"], "dz_100ms_m": dz,
                      "dx_100ms_m": float(s.x[min(100, len(s.x) - 1), 0] - s.x[0, 0]),
                      "dz_final_m": float(s.x[-1, 2] - s.x[0, 2]),
                      "vertical": "down" if dz < 0 else "up", "error_max": float(s.error.max())}
    paths.append(_write_summary(out_dir, "payload", summary))
    return paths


def star_path(scenario: ScenarioConfig) -> FloatArray:
    """Waypoints of the scenario's polygon reference, shape (p, 3) [m]."""
    ref = getattr(scenario.controller.tasks[0], "reference", None)
    if ref is None or getattr(ref, "kind", None) != "polygon" or ref.centre is None:
        raise ConfigError(f"scenario {scenario.name!r}: task 1 needs a polygon reference with a centre")
    return ref.vertices(np.array(ref.centre, dtype=float))  # type: ignore[no-any-return]


def path_distance(x: FloatArray, points: FloatArray) -> FloatArray:
    """Distance of each row of ``x`` (T, 3) to the polyline through ``points`` (p, 3) [m]."""
    a, b = points[:-1], points[1:]
    ab = b - a
    ll = np.maximum((ab * ab).sum(axis=1), 1e-18)
    d = np.full(len(x), np.inf)
    for i in range(len(a)):
        u = np.clip(((x - a[i]) @ ab[i]) / ll[i], 0.0, 1.0)
        p = a[i] + u[:, None] * ab[i]
        np.minimum(d, np.linalg.norm(x - p, axis=1), out=d)
    return d


def octagon_numbers(s: Ch6Series, scenario: ScenarioConfig, robot: RobotConfig, entry: StudyEntry,
                    limits: dict[str, FloatArray]) -> dict[str, Any]:
    """Table 6.2 errors, limit maxima and task progress of one octagon run.

    Besides the means of Table 6.2: the median acceleration error, the mean over the cycles in
    which the solver did not scale the star task (``s = 1``), the share of scaled cycles, the
    maxima of ``|q̇| / v_max`` and ``|τ| / τ_max`` per joint, the time spent above a velocity
    limit (by more than 0.1 %) and the first such time.
    """
    pts = star_path(scenario)
    d = path_distance(s.x, pts)
    acc_err = np.linalg.norm(s.ddx_cmd - s.ddx, axis=1)
    acc_err_tau = np.linalg.norm(s.ddx_cmd - s.ddx_tau, axis=1)
    q_over = np.maximum(s.q - limits["q_max"], limits["q_min"] - s.q).max(axis=0)
    v_rel = np.abs(s.dq) / limits["v_max"]
    v_ratio = v_rel.max(axis=0)
    t_ratio = (np.abs(s.tau) / limits["tau_max"]).max(axis=0)
    reached = np.linalg.norm(s.x[:, None, :] - pts[None], axis=2).min(axis=0) <= 2e-3
    unscaled = s.scaling[:, 0] >= 1.0 - 1e-6
    over = (v_rel > 1.001).any(axis=1)
    dt = float(np.median(np.diff(s.t))) if len(s.t) > 1 else 0.0
    return {
        "ok": entry.report["ok"],
        "position_error_mean_m": float(d.mean()),
        "acceleration_error_mean_m_s2": float(acc_err.mean()),
        "acceleration_error_median_m_s2": float(np.median(acc_err)),
        "acceleration_error_mean_unscaled_m_s2": float(acc_err[unscaled].mean()) if unscaled.any() else None,
        # Table 6.2's reading ("the error of the acceleration only increased when the task was
        # scaled"): the command against what the drive torque produces in the model.
        "torque_acceleration_error_mean_m_s2": float(acc_err_tau.mean()),
        "torque_acceleration_error_median_m_s2": float(np.median(acc_err_tau)),
        "task_error_mean": float(s.error.mean()),
        "scaled_share": float(1.0 - unscaled.mean()),
        "velocity_over_limit_s": float(over.sum() * dt),
        "velocity_first_over_limit_s": float(s.t[over][0]) if over.any() else None,
        "position_excess_max_rad": q_over.tolist(),
        "position_excess_after_start_max_rad": float(
            (np.maximum(s.q - limits["q_max"], limits["q_min"] - s.q)
             - np.maximum(s.q[0] - limits["q_max"], limits["q_min"] - s.q[0]).clip(min=0.0)).max()),
        "velocity_ratio_max": v_ratio.tolist(),
        "torque_ratio_max": t_ratio.tolist(),
        "torque_abs_max_nm": np.abs(s.tau).max(axis=0).tolist(),
        "points_reached": int(reached.sum()),
        "points": len(pts),
    }


def octagon_figures(study: StudyResult, out_dir: Path) -> list[Path]:
    """Fig. 6.5/6.7 (tool path per run), Fig. 6.6/6.8 (joints against limits), Table 6.2."""
    series = _series(study)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    summary: dict[str, Any] = {}
    for k, (s, e, sc) in series.items():
        robot = load_scenario(next(r for r in study.config.runs if r.label == k).scenario)[1]
        jl = next(c for c in sc.controller.constraints if c.kind == "joint_limits")
        tau_max = np.full(len(s.q[0]), 100.0)
        limits = {"q_min": np.array(jl.position_min), "q_max": np.array(jl.position_max),
                  "v_max": np.array(jl.velocity_max), "tau_max": tau_max}
        summary[k] = octagon_numbers(s, sc, robot, e, limits)
        pts = star_path(sc)
        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        ax[0].plot(pts[:, 1], pts[:, 2], "r--", lw=0.8, label="star")
        ax[0].plot(s.x[:, 1], s.x[:, 2], "b-", lw=0.8, label="tool")
        ax[0].set_xlabel("y [m]")
        ax[0].set_ylabel("z [m]")
        ax[0].set_aspect("equal")
        ax[0].legend(fontsize=7)
        ax[1].plot(s.t, path_distance(s.x, pts) * 1e3, lw=0.8)
        ax[1].set_xlabel("t [s]")
        ax[1].set_ylabel("distance to the star [mm]")
        fig.suptitle(f"Fig. 6.5/6.7 ({k}): tool path", fontsize=10)
        fig.tight_layout()
        p = out_dir / f"fig_6_5_7_{k}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
        fig, ax = plt.subplots(2, 2, figsize=(12, 7))
        ax[0, 0].plot(s.t, np.degrees(s.q), lw=0.7)
        for lim in (limits["q_min"], limits["q_max"]):
            for v in np.degrees(lim):
                ax[0, 0].axhline(v, color="k", lw=0.3, ls=":")
        ax[0, 0].set_ylabel("q [deg]")
        ax[0, 1].plot(s.t, np.abs(s.dq) / limits["v_max"], lw=0.7)
        ax[0, 1].axhline(1.0, color="r", lw=0.8)
        ax[0, 1].set_ylabel("|q̇| / v_max")
        ax[1, 0].plot(s.t, s.tau, lw=0.7)
        ax[1, 0].axhline(100.0, color="r", lw=0.8)
        ax[1, 0].axhline(-100.0, color="r", lw=0.8)
        ax[1, 0].set_ylabel("τ [Nm]")
        ax[1, 1].plot(s.t, np.linalg.norm(s.ddx_cmd - s.ddx, axis=1), lw=0.7)
        ax[1, 1].set_ylabel("‖ẍ_cmd - ẍ‖ [m/s²]")
        for a in ax.flat:
            a.set_xlabel("t [s]")
        fig.suptitle(f"Fig. 6.6/6.8 ({k}): joints against Table 6.1 limits, acceleration error", fontsize=10)
        fig.tight_layout()
        p = out_dir / f"fig_6_6_8_{k}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    summary["table_6_2_thesis"] = {"projector": [0.018, 0.0294], "dcts": [0.016, 0.0248]}
    paths.append(_write_summary(out_dir, "octagon", summary))
    return paths
