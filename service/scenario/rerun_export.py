"""Write a finished run to a Rerun ``.rrd`` recording (offline; never in the control loop)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import rerun as rr

from service.model.robot_model import RobotModel
from service.scenario.recording import Recording


def write_rrd(rec: Recording, model: RobotModel, path: Path, *, name: str, fps: float = 50.0) -> Path:
    """Log the time series with ``send_columns`` and the robot in 3D at ``fps`` frames/s.

    Args:
        rec: The run's recording.
        model: A robot model (used for forward kinematics of the true joint positions).
        path: Output ``.rrd`` file.
        name: Recording name.
        fps: Rate of the 3D frames [1/s].

    Returns:
        ``path``.
    """
    stream = rr.RecordingStream(f"phri_{name}")
    stream.save(str(path))
    t = rec["t"]
    idx = [rr.TimeColumn("t", duration=t)]
    series = {
        "joints/q": "truth/q",
        "joints/dq": "truth/dq",
        "joints/tau_motor": "truth/tau_motor",
        "joints/tau_command": "command/tau",
        "joints/tau_ext_true": "truth/tau_ext",
        "joints/tau_ext_estimate": "estimated/tau_ext",
        "energy/kinetic": "kinetic_energy",
        "energy/nullspace_kinetic": "nullspace_kinetic_energy",
        "energy/acceleration": "acceleration_energy",
        "timing/compute_us": "compute_us",
        "fri/quality": "quality",
        "fri/session_state": "session_state",
    }
    for entity, channel in series.items():
        if channel in rec:
            stream.send_columns(entity, indexes=idx, columns=rr.Scalars.columns(scalars=rec[channel]))
    for channel in rec.channels():
        if channel.startswith("task/") and channel.endswith("/error"):
            stream.send_columns(f"tasks/{channel[5:]}", indexes=idx,
                                columns=rr.Scalars.columns(scalars=rec[channel]))
    m = model.model
    d = m.createData()
    q = rec["truth/q"]
    step = max(1, round(1.0 / (fps * max(float(t[1] - t[0]), 1e-6)))) if len(t) > 1 else 1
    tcp_id = m.getFrameId(model.resolve_frame("tcp"))
    trail: list[np.ndarray] = []
    stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for k in range(0, len(t), step):
        pin.framesForwardKinematics(m, d, q[k])
        pts = np.array([d.oMi[i].translation for i in range(1, m.njoints)] + [d.oMf[tcp_id].translation])
        pts = np.vstack([np.zeros(3), pts])
        trail.append(pts[-1].copy())
        stream.set_time("t", duration=float(t[k]))
        stream.log("world/robot/skeleton", rr.LineStrips3D([pts], radii=0.02))
        stream.log("world/robot/joints", rr.Points3D(pts, radii=0.03))
        stream.log("world/tcp_trail", rr.LineStrips3D([np.array(trail)], radii=0.004))
    stream.flush()
    stream.disconnect()
    return path
