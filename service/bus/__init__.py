"""The cell bus: Zenoh sessions, key expressions, deadline receive, heartbeat and presence."""

from service.bus.heartbeat import Heartbeat, PeerState, PeerWatch, decode_heartbeat, encode_heartbeat
from service.bus.inbox import Inbox
from service.bus.keys import ProcessKeys, RobotKeys, all_alive, all_of, all_status, cell_process
from service.bus.presence import Presence, query_alive, query_status
from service.bus.session import BusConfig, BusError, open_session

__all__ = [
    "BusConfig",
    "BusError",
    "Heartbeat",
    "Inbox",
    "PeerState",
    "PeerWatch",
    "Presence",
    "ProcessKeys",
    "RobotKeys",
    "all_alive",
    "all_of",
    "all_status",
    "cell_process",
    "decode_heartbeat",
    "encode_heartbeat",
    "open_session",
    "query_alive",
    "query_status",
]
