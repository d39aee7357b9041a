"""FRI message contents and enumerations, as in KUKA's FRI client SDK.

The robot sends a `MonitoringMessage` every send period; in the commanding states the client
answers with a `CommandMessage` that reflects the monitoring message's sequence counter. FRI
gives no joint velocity: a client estimates it from measured positions.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class SessionState(IntEnum):
    """FRI session state."""

    IDLE = 0
    MONITORING_WAIT = 1
    MONITORING_READY = 2
    COMMANDING_WAIT = 3
    COMMANDING_ACTIVE = 4


class ConnectionQuality(IntEnum):
    """Connection quality graded by the robot from reply latency and missed replies."""

    POOR = 0
    FAIR = 1
    GOOD = 2
    EXCELLENT = 3


class SafetyState(IntEnum):
    """Safety state: normal operation or a stop category."""

    NORMAL = 0
    STOP0 = 1
    STOP1 = 2
    STOP2 = 3


class DriveState(IntEnum):
    """Drive state."""

    OFF = 0
    TRANSITIONING = 1
    ACTIVE = 2


class OperationMode(IntEnum):
    """Operation mode of the robot controller."""

    T1 = 0
    T2 = 1
    AUT = 2


class ControlMode(IntEnum):
    """Robot-side controller the FRI overlay runs on."""

    POSITION = 0
    CARTESIAN_IMPEDANCE = 1
    JOINT_IMPEDANCE = 2
    NO_CONTROL = 3


class ClientCommandMode(IntEnum):
    """What the client commands."""

    NO_COMMAND = 0
    POSITION = 1
    WRENCH = 2
    TORQUE = 3


@dataclass(slots=True)
class MonitoringMessage:
    """One monitoring message from the robot (all joint vectors have shape (n,)).

    Attributes:
        seq: Sequence counter, incremented every send period.
        time_sec: Robot time stamp, seconds part.
        time_nsec: Robot time stamp, nanoseconds part.
        sample_time: Send period [s].
        session_state: FRI session state.
        quality: Connection quality.
        safety_state: Safety state.
        drive_state: Drive state.
        operation_mode: Operation mode.
        control_mode: Robot-side control mode.
        command_mode: Client command mode of the session.
        tracking_performance: 0..1, how well the robot follows the commanded position.
        measured_position: Measured joint positions [rad].
        measured_torque: Measured joint torques (sensors) [Nm].
        commanded_position: Last commanded joint positions [rad].
        commanded_torque: Last commanded (overlay) joint torques [Nm].
        external_torque: Estimated external joint torques [Nm] (filtered).
        ipo_position: Interpolator joint positions [rad].
    """

    seq: int
    time_sec: int
    time_nsec: int
    sample_time: float
    session_state: SessionState
    quality: ConnectionQuality
    safety_state: SafetyState
    drive_state: DriveState
    operation_mode: OperationMode
    control_mode: ControlMode
    command_mode: ClientCommandMode
    tracking_performance: float
    measured_position: FloatArray
    measured_torque: FloatArray
    commanded_position: FloatArray
    commanded_torque: FloatArray
    external_torque: FloatArray
    ipo_position: FloatArray

    @property
    def time(self) -> float:
        """Robot time [s]."""
        return self.time_sec + 1e-9 * self.time_nsec


@dataclass(slots=True)
class CommandMessage:
    """The client's reply in TORQUE command mode.

    Attributes:
        seq: The sequence counter of the monitoring message being answered.
        joint_position: Commanded joint positions [rad], shape (n,); must stay close to the
            measured positions. The robot's joint impedance acts around it.
        torque: Commanded overlay torque [Nm], shape (n,), added on top of the robot's own
            gravity compensation.
    """

    seq: int
    joint_position: FloatArray
    torque: FloatArray
