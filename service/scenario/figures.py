"""PNG figures of a scenario run (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from service.config.robot import RobotConfig
from service.scenario.evaluation import TruthEvaluator
from service.scenario.recording import Recording


def _joint_grid(n: int) -> tuple[Figure, np.ndarray]:
    cols = 4 if n > 4 else n
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), sharex=True, squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_figures(rec: Recording, robot: RobotConfig, evaluator: TruthEvaluator, out_dir: Path,
                  *, title: str) -> list[Path]:
    """Write the standard figures of a run; returns their paths."""
    t = rec["t"]
    q, dq = rec["truth/q"], rec["truth/dq"]
    n = q.shape[1]
    lim = robot.limits
    paths: list[Path] = []

    fig, axes = _joint_grid(n)
    for j, ax in enumerate(axes.flat[:n]):
        ax.plot(t, np.degrees(q[:, j]), lw=1.2, label="q")
        ax.axhline(np.degrees(lim.position_min[j]), color="k", ls="--", lw=0.8)
        ax.axhline(np.degrees(lim.position_max[j]), color="k", ls="--", lw=0.8)
        ax.set_title(f"joint {j + 1} [deg]", fontsize=9)
    fig.suptitle(f"{title}: joint positions (dashed: hardware limits)", fontsize=10)
    paths.append(_save(fig, out_dir / "joint_positions.png"))

    fig, axes = _joint_grid(n)
    for j, ax in enumerate(axes.flat[:n]):
        ax.plot(t, np.degrees(dq[:, j]), lw=1.2, label="true")
        if "estimated/dq" in rec:  # runs across processes record the ground truth only
            ax.plot(t, np.degrees(rec["estimated/dq"][:, j]), lw=0.8, ls=":", label="estimated")
        ax.axhline(np.degrees(lim.velocity_max[j]), color="k", ls="--", lw=0.8)
        ax.axhline(-np.degrees(lim.velocity_max[j]), color="k", ls="--", lw=0.8)
        ax.set_title(f"joint {j + 1} [deg/s]", fontsize=9)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{title}: joint velocities", fontsize=10)
    paths.append(_save(fig, out_dir / "joint_velocities.png"))

    fig, axes = _joint_grid(n)
    tau = rec["truth/tau_motor"]
    for j, ax in enumerate(axes.flat[:n]):
        ax.plot(t, tau[:, j], lw=1.2, label="motor (incl. gravity)")
        ax.plot(t, rec["command/tau"][:, j], lw=0.9, label="commanded overlay")
        ax.set_title(f"joint {j + 1} [Nm]", fontsize=9)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{title}: joint torques", fontsize=10)
    paths.append(_save(fig, out_dir / "joint_torques.png"))

    fig, axes = _joint_grid(n)
    for j, ax in enumerate(axes.flat[:n]):
        ax.plot(t, rec["truth/tau_ext"][:, j], lw=1.2, label="true Jᵀ F")
        ax.plot(t, rec["estimated/tau_ext"][:, j], lw=0.9, ls="--", label="robot estimate")
        ax.set_title(f"joint {j + 1} [Nm]", fontsize=9)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{title}: external torques", fontsize=10)
    paths.append(_save(fig, out_dir / "external_torques.png"))

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for task in evaluator.tasks:
        e = np.linalg.norm(rec[f"task/{task.name}/error"], axis=1)
        axes[0].plot(t, e, label=task.name)
    axes[0].set_ylabel("task error norm")
    axes[0].legend(fontsize=7)
    axes[1].plot(t, rec["kinetic_energy"], label="kinetic")
    axes[1].plot(t, rec["nullspace_kinetic_energy"], label="null space of task 1")
    axes[1].set_ylabel("energy [J]")
    axes[1].legend(fontsize=7)
    axes[2].plot(t, rec["compute_us"], lw=0.6)
    axes[2].set_ylabel("compute [µs]")
    axes[2].set_xlabel("t [s]")
    fig.suptitle(f"{title}: tasks, energy, timing", fontsize=10)
    paths.append(_save(fig, out_dir / "summary.png"))
    return paths
