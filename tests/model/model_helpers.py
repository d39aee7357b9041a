"""Arms and random states shared by the model tests."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Arm:
    """A robot config to test and the extra frames (beyond tcp and flange) to track."""

    name: str
    yaml: Path
    extra_frames: tuple[str, ...]


ARMS = (
    Arm("iiwa14", ROOT / "configs/robots/iiwa14/robot.yaml", ("elbow", "base", "iiwa_link_5")),
    Arm("panda", ROOT / "configs/robots/panda/robot.yaml", ("elbow", "base", "panda_link5")),
)

N_STATES = 20

States = list[tuple[np.ndarray, np.ndarray]]
"""Pairs (q [rad], q̇ [rad/s])."""


def random_states(q_min: np.ndarray, q_max: np.ndarray, dq_max: np.ndarray, seed: int) -> States:
    """``N_STATES`` configurations inside the limits (5 % margin) with velocities up to ``dq_max``."""
    rng = np.random.default_rng(seed)
    margin = 0.05 * (q_max - q_min)
    return [
        (rng.uniform(q_min + margin, q_max - margin), rng.uniform(-dq_max, dq_max))
        for _ in range(N_STATES)
    ]
