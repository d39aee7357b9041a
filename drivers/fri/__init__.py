"""KUKA Fast Robot Interface (FRI) protocol types, independent of any transport."""

from drivers.fri.protocol import (
    ClientCommandMode,
    CommandMessage,
    ConnectionQuality,
    ControlMode,
    DriveState,
    MonitoringMessage,
    OperationMode,
    SafetyState,
    SessionState,
)

__all__ = [
    "ClientCommandMode",
    "CommandMessage",
    "ConnectionQuality",
    "ControlMode",
    "DriveState",
    "MonitoringMessage",
    "OperationMode",
    "SafetyState",
    "SessionState",
]
