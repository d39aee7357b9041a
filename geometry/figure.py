"""Fig. 4.14-style PNG of a dynamic obstacle avoidance run (thesis 4.6.3; matplotlib, headless).

Three panels over time: the shortest distance of each avoiding link to the obstacle with the
safe distance ``d_s``; the relative approach speed of each link's closest pair with ``±v_max``;
the external joint torques (one or more runs, e.g. without and with pushes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from service.model.snapshot import FloatArray


@dataclass(frozen=True, slots=True)
class AvoidanceSeries:
    """One run's series for the figure.

    Attributes:
        label: Run label (``"without pushes"``).
        t: Time [s], shape (k,).
        links: Link names, shape (L,).
        distance: Shortest distance per link [m], shape (k, L).
        approach_speed: Approach speed of each link's closest pair ``-ḋ`` [m/s], shape (k, L).
        tau_ext: External joint torques [Nm], shape (k, n).
    """

    label: str
    t: FloatArray
    links: tuple[str, ...]
    distance: FloatArray
    approach_speed: FloatArray
    tau_ext: FloatArray


def avoidance_figure(runs: Sequence[AvoidanceSeries], path: Path, *, safe_distance: float,
                     approach_speed_max: float, links: Sequence[str] | None = None,
                     title: str = "") -> Path:
    """Write the figure.

    Args:
        runs: One or more runs (solid and dashed lines in turn).
        path: Output PNG.
        safe_distance: ``d_s`` [m].
        approach_speed_max: ``v_max`` [m/s].
        links: Links to draw (default every link of the first run).
        title: Figure title.

    Returns:
        ``path``.
    """
    fig, axes = plt.subplots(3, 1, figsize=(8.0, 8.5), sharex=True)
    show = list(links) if links is not None else list(runs[0].links)
    styles = ("-", "--", ":", "-.")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for r, run in enumerate(runs):
        ls = styles[r % len(styles)]
        for c, link in enumerate(show):
            if link not in run.links:
                continue
            j = run.links.index(link)
            col = colours[c % len(colours)]
            axes[0].plot(run.t, run.distance[:, j], ls, color=col, label=f"{link} ({run.label})")
            axes[1].plot(run.t, run.approach_speed[:, j], ls, color=col, label=f"{link} ({run.label})")
        for i in range(run.tau_ext.shape[1]):
            axes[2].plot(run.t, run.tau_ext[:, i], ls, color=colours[i % len(colours)],
                         label=f"joint {i + 1} ({run.label})" if r == 0 or i == 0 else None)
    axes[0].axhline(safe_distance, color="k", lw=1.0, label=f"d_s = {safe_distance:g} m")
    axes[0].set_ylabel("shortest distance [m]")
    axes[0].set_ylim(0.0, max(0.3, 4.0 * safe_distance))
    axes[1].axhline(approach_speed_max, color="k", lw=1.0, label=f"v_max = {approach_speed_max:g} m/s")
    axes[1].set_ylabel("approach speed -d' [m/s]")
    axes[2].set_ylabel("external torque [Nm]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, ncol=3, loc="upper right")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
