"""A process's presence on the bus: liveliness token, heartbeat and status queryable.

The status queryable is served from the main loop (`Presence.tick`), not from a callback
thread: a process that answers its status is a process whose loop runs. Status payloads are
JSON objects (rare, human-facing; the per-cycle messages are fixed-layout binary).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from typing import Any

import zenoh

from service.bus.heartbeat import Heartbeat
from service.bus.keys import ProcessKeys
from service.bus.session import undeclare

StatusProvider = Callable[[], dict[str, Any]]
"""Returns the process's current status (JSON-serialisable)."""


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def status_json(status: dict[str, Any]) -> str:
    """Serialise a status dict (non-finite floats become null)."""
    return json.dumps(_finite(status), default=str, allow_nan=False)


class Presence:
    """Declares the token, publishes the heartbeat and answers status queries.

    Args:
        session: The process's session.
        keys: The process's keys.
        status: Called when a query arrives.
        robot_id: Robot id of the heartbeat header (0 for cell-wide processes).
        heartbeat_period: [s].
    """

    def __init__(self, session: zenoh.Session, keys: ProcessKeys, status: StatusProvider, *,
                 robot_id: int = 0, heartbeat_period: float = 0.02) -> None:
        self.keys = keys
        self._status = status
        self._token = session.liveliness().declare_token(keys.alive)
        self.heartbeat = Heartbeat(session, keys, robot_id=robot_id, period=heartbeat_period)
        self._queries = session.declare_queryable(keys.status, zenoh.handlers.FifoChannel(16))
        self.served = 0

    def tick(self, now: float | None = None) -> None:
        """Beat if due and answer pending status queries; call often from the main loop."""
        self.heartbeat.beat(time.perf_counter() if now is None else now)
        while (q := self._queries.try_recv()) is not None:
            with q:
                q.reply(self.keys.status, status_json(self._status()))
            self.served += 1

    def close(self) -> None:
        """Undeclare everything (the token last)."""
        self.heartbeat.close()
        undeclare(self._queries, self._token)


def query_status(session: zenoh.Session, selector: str, *, timeout: float = 1.0) -> dict[str, dict[str, Any]]:
    """Ask every status queryable matching ``selector``.

    Returns:
        Key expression -> decoded status; an unparsable reply maps to ``{"error": ...}``.
    """
    out: dict[str, dict[str, Any]] = {}
    for reply in session.get(selector, timeout=timeout):
        ok = reply.ok
        if ok is None:
            continue
        key = str(ok.key_expr)
        try:
            value = json.loads(ok.payload.to_bytes())
            out[key] = value if isinstance(value, dict) else {"error": "status is not a JSON object"}
        except ValueError as exc:
            out[key] = {"error": f"unparsable status: {exc}"}
    return out


def query_alive(session: zenoh.Session, key_expr: str, *, timeout: float = 1.0) -> list[str]:
    """Key expressions of the liveliness tokens matching ``key_expr`` present now."""
    replies = session.liveliness().get(key_expr, timeout=timeout)
    return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)
