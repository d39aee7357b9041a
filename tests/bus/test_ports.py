"""Loopback ports handed out for cell files are never handed out twice."""

from __future__ import annotations

import socket
from typing import Any

import pytest

from service.bus import ports
from service.bus.ports import free_port
from service.bus.session import BusError


def test_ports_are_distinct_and_bindable():
    got = [free_port() for _ in range(200)]
    assert len(set(got)) == len(got)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", got[-1]))


class _SamePort:
    """A socket whose kernel always hands out the same port."""

    def __init__(self, *args: Any) -> None:
        pass

    def __enter__(self) -> _SamePort:
        return self

    def __exit__(self, *args: Any) -> None:
        pass

    def bind(self, address: tuple[str, int]) -> None:
        pass

    def getsockname(self) -> tuple[str, int]:
        return ("127.0.0.1", 40001)


def test_a_port_the_kernel_repeats_is_not_handed_out_again(monkeypatch):
    monkeypatch.setattr(ports, "_HANDED_OUT", set())
    monkeypatch.setattr(ports.socket, "socket", _SamePort)
    assert free_port() == 40001
    with pytest.raises(BusError, match=r"no new free TCP port on 127\.0\.0\.1"):
        free_port()
