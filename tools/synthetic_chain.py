"""Synthetic serial chains of n revolute joints for the DOF scaling of ``tools/bench_suite.py``.

A chain has the iiwa's shape stretched over ``n`` joints: joint axes alternate between the link's
own axis (``z``, a twist) and a bending axis (``y``), starting with a twist; every link is a
rod of length ``L / n`` along its ``z`` (total length ``L = 1.2 m``, about the iiwa's reach),
mass ``m / n`` (``m = 24 kg``), centre of mass at the middle of the rod and the inertia of a solid
cylinder of radius 0.06 m. Frames as the project expects them: ``tcp`` and ``flange`` at the
end of the last link, ``elbow`` at the origin of link ``n // 2 + 1`` (the middle of the chain),
``base`` the fixed first link. Limits: ±170° (twists) and ±120° (bends), 100°/s, and torques
falling from 320 Nm at the base to 40 Nm at the tip (the iiwa's range). The start posture
`start_posture` spreads the iiwa's bends (about 1.9 rad in all) over the bending joints, so the
chain starts as an arc away from its singular straight line.

``write_chain(n, folder)`` writes ``chain<n>.urdf`` and ``chain<n>.yaml`` (a project robot
config) and returns the YAML's path; ``.venv/bin/python tools/synthetic_chain.py 14 /tmp/c14``
does the same from the shell.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

LENGTH = 1.2
"""Total length of the chain [m]."""
MASS = 24.0
"""Total mass of the chain's moving links [kg]."""
RADIUS = 0.06
"""Radius of each link's cylinder inertia [m]."""
BEND_TOTAL = 1.9
"""Sum of the start posture's bending angles [rad]."""


def _is_twist(j: int) -> bool:
    return j % 2 == 0


def torque_limits(n: int) -> list[float]:
    """Torque limits [Nm] of joints ``0..n-1``: 320 Nm at the base down to 40 Nm at the tip."""
    return [round(40.0 + 280.0 * (1.0 - j / max(n - 1, 1)) ** 1.5, 1) for j in range(n)]


def start_posture(n: int) -> np.ndarray:
    """The start posture [rad], shape (n,): twists 0.25 rad, the bends share `BEND_TOTAL`."""
    bends = [j for j in range(n) if not _is_twist(j)]
    q = np.zeros(n)
    for k, j in enumerate(bends):
        q[j] = BEND_TOTAL / len(bends) * (1.0 if k < max(1, len(bends) - 1) else -0.5)
    for j in range(n):
        if _is_twist(j):
            q[j] = 0.25
    return q


def chain_urdf(n: int) -> str:
    """URDF text of the chain with ``n`` revolute joints (see the module docstring)."""
    if n < 2:
        raise ValueError(f"a chain needs at least 2 joints, got {n}")
    ell = LENGTH / n
    m = MASS / n
    ixx = m * (ell**2 / 12.0 + RADIUS**2 / 4.0)
    izz = m * RADIUS**2 / 2.0
    lines = [
        '<?xml version="1.0"?>',
        f'<robot name="chain{n}">',
        '  <link name="world"/>',
        '  <joint name="world_to_base" type="fixed"><parent link="world"/><child link="link_0"/>'
        '<origin xyz="0 0 0" rpy="0 0 0"/></joint>',
        '  <link name="link_0"><inertial><origin xyz="0 0 0.05"/><mass value="5.0"/>'
        '<inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.03"/></inertial></link>',
    ]
    tau = torque_limits(n)
    for j in range(n):
        lo = math.radians(170.0 if _is_twist(j) else 120.0)
        axis = "0 0 1" if _is_twist(j) else "0 1 0"
        offset = 0.1 if j == 0 else ell
        lines += [
            f'  <joint name="joint_{j + 1}" type="revolute"><parent link="link_{j}"/>'
            f'<child link="link_{j + 1}"/><origin xyz="0 0 {offset:.6f}" rpy="0 0 0"/>'
            f'<axis xyz="{axis}"/><limit lower="{-lo:.10f}" upper="{lo:.10f}" effort="{tau[j]}" '
            f'velocity="{math.radians(100.0):.10f}"/></joint>',
            f'  <link name="link_{j + 1}"><inertial><origin xyz="0 0 {ell / 2:.6f}"/>'
            f'<mass value="{m:.6f}"/><inertia ixx="{ixx:.8f}" ixy="0" ixz="0" iyy="{ixx:.8f}" '
            f'iyz="0" izz="{izz:.8f}"/></inertial></link>',
        ]
    lines += [
        f'  <joint name="flange_joint" type="fixed"><parent link="link_{n}"/><child link="flange"/>'
        f'<origin xyz="0 0 {ell:.6f}" rpy="0 0 0"/></joint>',
        '  <link name="flange"/>',
        '  <joint name="tcp_joint" type="fixed"><parent link="flange"/><child link="tcp"/>'
        '<origin xyz="0 0 0" rpy="0 0 0"/></joint>',
        '  <link name="tcp"/>',
        f'  <joint name="elbow_joint" type="fixed"><parent link="link_{n // 2 + 1}"/>'
        '<child link="elbow"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>',
        '  <link name="elbow"/>',
        "</robot>",
    ]
    return "\n".join(lines) + "\n"


def chain_yaml(n: int) -> str:
    """The project robot config (``service.config.robot.RobotConfig``) of ``chain<n>.urdf``."""
    deg_lo = [(-170 if _is_twist(j) else -120) for j in range(n)]
    return (
        f"name: chain{n}\n"
        f"urdf: chain{n}.urdf\n"
        "frames: {base: link_0, flange: flange, tcp: tcp, elbow: elbow}\n"
        "limits:\n"
        f"  position_min: {{deg: {deg_lo}}}\n"
        f"  position_max: {{deg: {[-v for v in deg_lo]}}}\n"
        f"  velocity_max: {{deg: {[100] * n}}}\n"
        f"  torque_max: {torque_limits(n)}\n"
    )


def write_chain(n: int, folder: Path) -> Path:
    """Write ``chain<n>.urdf`` and ``chain<n>.yaml`` into ``folder``; returns the YAML's path."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"chain{n}.urdf").write_text(chain_urdf(n))
    path = folder / f"chain{n}.yaml"
    path.write_text(chain_yaml(n))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int, help="number of joints")
    ap.add_argument("folder", type=Path)
    args = ap.parse_args()
    print(write_chain(args.n, args.folder))


if __name__ == "__main__":
    main()
