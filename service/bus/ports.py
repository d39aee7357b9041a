"""Loopback TCP ports for cells started on one machine (tests, benchmarks, soaks)."""

from __future__ import annotations

import socket

from service.bus.session import BusError

_HANDED_OUT: set[int] = set()
_ATTEMPTS = 64


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that was free a moment ago and that this process has not handed out.

    The kernel may give the same ephemeral port to two binds in a row once the first socket is
    closed, so two endpoints of one cell file could otherwise collide. Ports are remembered for
    the life of the process.

    Args:
        host: Address to bind to (IPv4).

    Returns:
        A port number in the kernel's ephemeral range.

    Raises:
        BusError: If no new port was found in 64 attempts.
    """
    for _ in range(_ATTEMPTS):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind((host, 0))
            port = int(s.getsockname()[1])
        if port not in _HANDED_OUT:
            _HANDED_OUT.add(port)
            return port
    raise BusError(f"no new free TCP port on {host} in {_ATTEMPTS} attempts")
