"""Thesis chapter 5 figures and numbers: TIMC scans (Table 5.3), pulls and holds (Table 5.4).

The TIMC diagnostics (mode, active waypoint, ``S(r)``, ``v``, potential energy) are recomputed
from a run's recorded ground truth by replaying the scenario's TIMC task on the true states
(the task is time invariant and deterministic, so this is what the controller's copy computed, up
to the velocity estimate). Energies: ``E_kin = ½ q̇ᵀ M q̇`` (eq. 5.12) [J], ``E_p = ½ v K ‖e_l‖²``
(eq. 5.8, K of Table 5.1 in N/m), ``E_T = E_kin + E_p``.

Figure functions are called by `phri study run` as ``fn(study, out_dir) -> [paths]``; each also
writes ``ch5_summary.json`` with the measured numbers.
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
from service.model.snapshot import FloatArray
from service.scenario.recording import Recording
from service.scenario.study import StudyEntry, StudyResult
from service.tasks.factory import build_task
from service.tasks.timc import TimcTask


@dataclass
class TimcSeries:
    """Per-row TIMC diagnostics of a run (all arrays of length T).

    Attributes:
        t: Time [s].
        x: Tool position (T, 3) [m].
        speed: Tool speed [m/s].
        mode: `TimcMode` values.
        index: Active waypoint.
        s_max: Speed limit of the mode [m/s].
        v: Speed scale of eq. 5.5.
        r: Distance to the active waypoint [m].
        e_kin: ``½ q̇ᵀ M q̇`` [J].
        e_pot: Spring potential [J].
        tau_ext: ``‖τ_ext‖`` (true) [Nm].
        axis_error: Angle between the tool axis and the active waypoint's target axis [rad]
            (NaN without orientation rows).
        path: Waypoints (n, 3).
        finished_t: Time the last waypoint was reached [s] (NaN if never).
    """

    t: FloatArray
    x: FloatArray
    speed: FloatArray
    mode: FloatArray
    index: FloatArray
    s_max: FloatArray
    v: FloatArray
    r: FloatArray
    e_kin: FloatArray
    e_pot: FloatArray
    tau_ext: FloatArray
    axis_error: FloatArray
    path: FloatArray
    finished_t: float

    @property
    def e_total(self) -> FloatArray:
        """``E_T = E_kin + E_p`` [J]."""
        return self.e_kin + self.e_pot

    def waypoint_distances(self) -> FloatArray:
        """Closest approach of the tool to each waypoint [m], (n,)."""
        out = np.full(len(self.path), np.inf)
        for k in range(0, len(self.x), 2000):
            d = np.linalg.norm(self.x[k:k + 2000, None, :] - self.path[None], axis=2).min(axis=0)
            np.minimum(out, d, out=out)
        return out

    def interaction_windows(self, threshold: float = 3.0) -> list[tuple[float, float]]:
        """Intervals [s] with ``‖τ_ext‖`` above ``threshold`` [Nm]."""
        on = self.tau_ext > threshold
        edges = np.flatnonzero(np.diff(on.astype(int)))
        wins: list[tuple[float, float]] = []
        start = self.t[0] if on[0] else None
        for i in edges:
            if on[i + 1]:
                start = self.t[i + 1]
            elif start is not None:
                wins.append((float(start), float(self.t[i])))
                start = None
        if start is not None:
            wins.append((float(start), float(self.t[-1])))
        return wins


def replay_timc(rec: Recording, scenario: ScenarioConfig, robot: RobotConfig) -> TimcSeries:
    """Replay the scenario's first TIMC task on the recorded true states.

    Raises:
        ConfigError: If the scenario has no TIMC task.
    """
    model = RobotModel(robot)
    cfgs = [c for c in scenario.controller.tasks if c.kind == "timc"]
    if not cfgs:
        raise ConfigError(f"scenario {scenario.name!r}: no timc task to replay")
    task = build_task(cfgs[0], model)
    if not isinstance(task, TimcTask):  # pragma: no cover - the factory builds TimcTask for timc
        raise ConfigError("timc task expected")
    t, q, dq = rec["t"], rec["truth/q"], rec["truth/dq"]
    n = len(t)
    keys = ("speed", "mode", "index", "s_max", "v", "r", "e_kin", "e_pot", "axis_error")
    out = {k: np.zeros(n) for k in keys}
    axes = task.target_axes
    x = np.zeros((n, 3))
    finished = np.nan
    for k in range(n):
        snap = model.update(q[k], dq[k], float(t[k]))
        if k == 0:
            task.reset(snap, float(t[k]))
        task.compute(snap, float(t[k]))
        fs = snap.frame(task.frame)
        x[k] = fs.p
        out["speed"][k] = float(np.linalg.norm(fs.v[:3]))
        out["mode"][k] = int(task.mode)
        out["index"][k] = task.index
        out["s_max"][k] = task.s_max
        out["v"][k] = task.speed_factor
        out["r"][k] = task.distance
        out["e_kin"][k] = snap.kinetic_energy()
        out["e_pot"][k] = task.potential_energy
        out["axis_error"][k] = (np.nan if axes is None else
                                float(np.arccos(np.clip(fs.R[:, 2] @ axes[task.index], -1.0, 1.0))))
        if task.finished and np.isnan(finished):
            finished = float(t[k])
    tau = np.linalg.norm(rec["truth/tau_ext"], axis=1)
    return TimcSeries(t=t, x=x, tau_ext=tau, path=task.path.points.copy(), finished_t=finished, **out)


def summarize_timc(s: TimcSeries, cfg: dict[str, float]) -> dict[str, Any]:
    """Measured numbers of one run (see the module docstring)."""
    d = s.waypoint_distances()
    traj = s.mode == 3
    inter = s.mode == 1
    free = s.tau_ext < 3.0
    settled = np.arange(len(s.t)) > 0.5 / max(float(np.median(np.diff(s.t))), 1e-9)
    wins = s.interaction_windows()
    out: dict[str, Any] = {
        "waypoints": len(s.path),
        "waypoints_reached": int(s.index.max()) + 1,
        "finished_t": s.finished_t,
        "max_waypoint_distance_m": float(d.max()),
        "kinetic_max_j": float(s.e_kin.max()),
        "potential_max_j": float(s.e_pot.max()),
        "total_max_j": float(s.e_total.max()),
        "speed_max": float(s.speed.max()),
        "axis_error_max_rad": float(np.nanmax(s.axis_error)) if np.any(np.isfinite(s.axis_error))
        else float("nan"),
        "speed_median_trajectory_free": float(np.median(s.speed[traj & free & settled]))
        if np.any(traj & free & settled) else float("nan"),
        "speed_median_interaction_free": float(np.median(s.speed[inter & free & settled]))
        if np.any(inter & free & settled) else float("nan"),
        "fraction_trajectory_mode": float(traj.mean()),
        "interactions": [],
    }
    for a, b in wins:
        sel = (s.t >= a) & (s.t <= b + 1.0)
        before = int(np.searchsorted(s.t, a))
        out["interactions"].append({
            "t0": a, "t1": b,
            "max_distance_to_waypoint_m": float(s.r[sel].max()),
            "interaction_mode": bool(np.any(s.mode[sel] == 1)),
            "total_energy_before_j": float(s.e_total[before]),
            "total_energy_peak_j": float(s.e_total[sel].max()),
            "potential_gain_j": float(s.e_pot[sel].max() - s.e_pot[before]),
        })
    return out


def speed_drops(s: TimcSeries, s_tr: float, frac: float = 0.6) -> list[dict[str, float]]:
    """Where the free speed in trajectory mode drops below ``frac·s_tr``, with the path's turn there."""
    from geometry.phantom import turn_angles

    turn = np.degrees(turn_angles(s.path))
    free = (s.tau_ext < 3.0) & (s.mode == 3) & (s.t > 1.0)
    if not np.isnan(s.finished_t):
        free &= s.t < s.finished_t
    low = free & (s.speed < frac * s_tr)
    out: list[dict[str, float]] = []
    last_t = -1.0
    for k in np.flatnonzero(low):
        if s.t[k] - last_t < 0.2:
            last_t = s.t[k]
            continue
        w = int(s.index[k])
        lo, hi = max(0, w - 3), min(len(turn), w + 4)
        out.append({"t": float(s.t[k]), "waypoint": w, "speed": float(s.speed[k]),
                    "max_turn_deg_near": float(turn[lo:hi].max())})
        last_t = s.t[k]
    return out


def speed_events(s: TimcSeries, s_tr: float, tol: float = 1.5e-3,
                 gap: float = 0.05) -> list[dict[str, float]]:
    """Where the free speed in trajectory mode leaves ``s_tr`` by more than ``tol`` [m/s].

    One entry per excursion (samples closer than ``gap`` [s] are merged), at its largest
    deviation, with the active waypoint, the path's largest turn and longest segment near it
    (a dropped stretch of a noisy recording shows as a long segment).

    Returns:
        Dicts ``t`` [s], ``waypoint``, ``speed`` [m/s], ``max_turn_deg_near``,
        ``max_segment_m_near``.
    """
    from geometry.phantom import turn_angles

    turn = np.degrees(turn_angles(s.path))
    seg = np.linalg.norm(np.diff(s.path, axis=0), axis=1) if len(s.path) > 1 else np.zeros(1)
    free = (s.tau_ext < 3.0) & (s.mode == 3)
    if not np.isnan(s.finished_t):
        free &= s.t < s.finished_t
    dev = np.abs(s.speed - s_tr)
    idx = np.flatnonzero(free & (dev > tol))
    out: list[dict[str, float]] = []
    if idx.size == 0:
        return out
    step = max(float(np.median(np.diff(s.t))), 1e-9)
    breaks = np.flatnonzero(np.diff(idx) > gap / step)
    for group in np.split(idx, breaks + 1):
        k = int(group[np.argmax(dev[group])])
        w = int(s.index[k])
        out.append({"t": float(s.t[k]), "waypoint": w, "speed": float(s.speed[k]),
                    "max_turn_deg_near": float(turn[max(0, w - 3):w + 4].max()),
                    "max_segment_m_near": float(seg[max(0, w - 2):w + 2].max())})
    return out


def _entry_series(study: StudyResult, entry: StudyEntry) -> tuple[TimcSeries, ScenarioConfig]:
    run = next(r for r in study.config.runs if r.label == entry.label)
    overrides = dict(run.overrides)
    overrides["seed"] = entry.seed
    scenario, robot = load_scenario(run.scenario, overrides)
    return replay_timc(entry.recording(), scenario, robot), scenario


def _timc_params(scenario: ScenarioConfig) -> dict[str, float]:
    c = next(c for c in scenario.controller.tasks if c.kind == "timc")
    return {k: float(getattr(c, k)) for k in ("r_d", "r_i", "r_e", "s_int", "s_tr")}


def _plot_run(s: TimcSeries, p: dict[str, float], title: str, path: Path,
              baseline: TimcSeries | None = None) -> Path:
    fig = plt.figure(figsize=(13, 4.2))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    ax.plot(*s.path.T, "r-", lw=0.8, label="path")
    ax.plot(*s.x.T, "b-", lw=0.8, label="tool")
    u, v = np.mgrid[0:2 * np.pi:12j, 0:np.pi:7j]
    for w in range(0, len(s.path), max(1, len(s.path) // 25)):
        c = s.path[w]
        ax.plot_wireframe(c[0] + p["r_e"] * np.cos(u) * np.sin(v), c[1] + p["r_e"] * np.sin(u) * np.sin(v),
                          c[2] + p["r_e"] * np.cos(v), color="g", alpha=0.12, lw=0.4)
    ax.set_title("path, tool, transition zone (r_e)", fontsize=9)
    ax.set_xlabel("x [m]", fontsize=7)
    ax.set_ylabel("y [m]", fontsize=7)
    ax.set_zlabel("z [m]", fontsize=7)
    ax.legend(fontsize=7)
    ax2 = fig.add_subplot(1, 3, 2)
    ax2.plot(s.t, s.speed, lw=0.8, label="‖ẋ‖")
    ax2.plot(s.t, s.s_max, lw=0.8, ls="--", label="s_max (mode)")
    ax2.axhline(p["s_int"], color="k", lw=0.5, ls=":")
    ax2.axhline(p["s_tr"], color="k", lw=0.5, ls=":")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("speed [m/s]")
    ax2.set_ylim(0, 2.0 * p["s_tr"])
    ax2.legend(fontsize=7)
    ax3 = fig.add_subplot(1, 3, 3)
    ax3.plot(s.t, s.e_kin, lw=0.8, label="E_kin")
    ax3.plot(s.t, s.e_pot, lw=0.8, label="E_p")
    ax3.plot(s.t, s.e_total, lw=1.0, label="E_T")
    if baseline is not None:
        ax3.plot(baseline.t, baseline.e_total, lw=0.8, ls="--", color="r", label="E_T fixed K, time-indexed")
        # the baseline reaches tens of J: a symmetric log scale keeps the TIMC energies readable
        ax3.set_yscale("symlog", linthresh=0.1)
        ax3.set_ylim(bottom=0.0)
    ax3.set_xlabel("t [s]")
    ax3.set_ylabel("energy [J]")
    ax4 = ax3.twinx()
    ax4.plot(s.t, s.tau_ext, lw=0.6, color="gray", alpha=0.6)
    ax4.set_ylabel("‖τ_ext‖ [Nm]", color="gray")
    ax4.set_ylim(0.0, max(1.0, 1.1 * float(np.max(s.tau_ext))))
    for a, b in s.interaction_windows():
        for axx in (ax2, ax3):
            axx.axvspan(a, b, color="g", alpha=0.15)
    ax3.legend(fontsize=7, loc="upper right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _write_summary(out_dir: Path, name: str, data: dict[str, Any]) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"ch5_summary_{name}.json"
    path.write_text(json.dumps(data, indent=2, default=float))
    return path


def table_5_3(study: StudyResult, out_dir: Path) -> list[Path]:
    """Scans without interaction (Table 5.3): one figure per run, summary with speed drops."""
    paths: list[Path] = []
    summary: dict[str, Any] = {}
    for entry in study.entries:
        s, scenario = _entry_series(study, entry)
        p = _timc_params(scenario)
        summary[entry.label] = {**summarize_timc(s, p), "speed_drops": speed_drops(s, p["s_tr"]),
                                "speed_events": speed_events(s, p["s_tr"])}
        paths.append(_plot_run(s, p, f"{entry.label}: TIMC scan", out_dir / f"table_5_3_{entry.label}.png"))
    paths.append(_write_summary(out_dir, "table_5_3", summary))
    return paths


def table_5_4(study: StudyResult, out_dir: Path) -> list[Path]:
    """Pulls and holds (Table 5.4): TIMC runs, with the time-indexed baseline's E_T overlaid.

    A run labelled ``baseline`` (or containing ``baseline``) is the fixed-stiffness reference.
    """
    series = {e.label: _entry_series(study, e) for e in study.entries}
    base = next((v[0] for k, v in series.items() if "baseline" in k), None)
    paths: list[Path] = []
    summary: dict[str, Any] = {}
    for label, (s, scenario) in series.items():
        p = _timc_params(scenario)
        summary[label] = summarize_timc(s, p)
        other = base if "baseline" not in label else None
        paths.append(_plot_run(s, p, f"{label}", out_dir / f"table_5_4_{label}.png", baseline=other))
    paths.append(_write_summary(out_dir, "table_5_4", summary))
    return paths
