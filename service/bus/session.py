"""Zenoh session factory: peer mode, explicit endpoints, no scouting, finite connect timeout.

Open a session only after any ``fork()``: Zenoh's runtime threads do not survive a fork. Every
process of the cell opens exactly one session with `open_session`.
"""

from __future__ import annotations

import json
import re

import zenoh
from pydantic import Field, field_validator

from service.bus.security import AclRule, AuthConfig, TlsConfig, access_control
from service.config.base import StrictModel
from service.errors import PhriError

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|unixsock-stream|ws)/\S+$")


class BusError(PhriError):
    """The bus cannot be opened or used as configured."""


class BusConfig(StrictModel):
    """Zenoh settings of one process.

    Attributes:
        listen: Endpoints this process listens on, e.g. ``tcp/127.0.0.1:7447`` (empty: none).
        connect: Endpoints this process connects to; it keeps retrying the ones that are down.
        connect_timeout_ms: How long opening the session waits for the connect endpoints [ms];
            the session opens anyway after it and keeps retrying in the background.
        retry_min_ms: First reconnection period [ms].
        retry_max_ms: Largest reconnection period [ms] (the period doubles up to it).
        lowlatency: Zenoh's low-latency transport (no fragmentation; every peer must agree).
        auth: User/password authentication of this process (None: none; `service.bus.security`).
        tls: Mutual TLS of this process (None: none). Every endpoint must then be ``tls/...``
            (checked by `open_session`), and Zenoh accepts no other protocol
            (``transport.link.protocols``).
        acl: Access-control rules this process enforces on what it receives (empty: none).
        known_users: Every identity of the cell (the rules deny the non-owners among them, as
            ``usrpwd`` users when ``auth`` is set and as certificate common names when ``tls`` is).
    """

    listen: list[str] = Field(default_factory=list)
    connect: list[str] = Field(default_factory=list)
    connect_timeout_ms: int = Field(default=1000, gt=0, le=60_000)
    retry_min_ms: int = Field(default=100, gt=0)
    retry_max_ms: int = Field(default=500, gt=0)
    lowlatency: bool = False
    auth: AuthConfig | None = None
    tls: TlsConfig | None = None
    acl: list[AclRule] = Field(default_factory=list)
    known_users: list[str] = Field(default_factory=list)

    @property
    def secure(self) -> bool:
        """Authentication (user/password or mutual TLS) is on."""
        return self.auth is not None or self.tls is not None

    @property
    def identity(self) -> str | None:
        """This process's identity (user or certificate name; None: anonymous)."""
        if self.auth is not None:
            return self.auth.user
        return self.tls.identity if self.tls is not None else None

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, value: list[str]) -> list[str]:
        return check_endpoints(value)


def check_endpoints(value: list[str]) -> list[str]:
    """Return ``value`` if every entry looks like a Zenoh endpoint, else raise ValueError."""
    for ep in value:
        if not _ENDPOINT.match(ep):
            raise ValueError(f"endpoint {ep!r}: expected '<protocol>/<address>', e.g. 'tcp/127.0.0.1:7447'")
    return value


def check_transport(endpoints: list[str], *, tls: bool, where: str) -> None:
    """Raise ValueError unless every endpoint is ``tls/...`` (``tls``) or none is (not ``tls``).

    Args:
        endpoints: Zenoh endpoints.
        tls: The transport is mutual TLS.
        where: What to call the endpoints in the message.
    """
    for ep in endpoints:
        if tls and not ep.startswith("tls/"):
            raise ValueError(f"{where} {ep!r}: security.transport is 'tls': expected 'tls/<host>:<port>'")
        if not tls and ep.startswith("tls/"):
            raise ValueError(f"{where} {ep!r}: a 'tls/' endpoint needs security.transport 'tls' "
                             "(the cell's certificates)")


def tls_section(tls: TlsConfig) -> dict[str, object]:
    """The Zenoh ``transport.link.tls`` section of mutual TLS (the same key for listening and connecting)."""
    key, cert = str(tls.private_key), str(tls.certificate)
    return {"root_ca_certificate": str(tls.root_ca_certificate),
            "listen_private_key": key, "listen_certificate": cert,
            "connect_private_key": key, "connect_certificate": cert,
            "enable_mtls": True, "verify_name_on_connect": tls.verify_name}


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    """The Zenoh configuration for ``cfg`` (peer mode, multicast and gossip scouting off)."""
    c = zenoh.Config()
    entries: list[tuple[str, object]] = [
        ("mode", "peer"),
        ("listen/endpoints", list(cfg.listen)),
        ("connect/endpoints", list(cfg.connect)),
        ("connect/timeout_ms", cfg.connect_timeout_ms),
        ("connect/exit_on_failure", False),
        ("connect/retry", {"period_init_ms": cfg.retry_min_ms,
                           "period_max_ms": max(cfg.retry_min_ms, cfg.retry_max_ms),
                           "period_increase_factor": 2}),
        ("listen/exit_on_failure", True),
        ("scouting/multicast/enabled", False),
        ("scouting/gossip/enabled", False),
        ("timestamping/enabled", False),
        ("transport/unicast/lowlatency", cfg.lowlatency),
    ]
    if cfg.lowlatency:
        entries.append(("transport/unicast/qos/enabled", False))
    if cfg.auth is not None:
        entries.append(("transport/auth/usrpwd", {"user": cfg.auth.user, "password": cfg.auth.password,
                                                   "dictionary_file": str(cfg.auth.dictionary_file)}))
    if cfg.tls is not None:
        entries += [("transport/link/tls", tls_section(cfg.tls)), ("transport/link/protocols", ["tls"])]
    if cfg.acl:
        acl = access_control(cfg.acl, cfg.known_users, usernames=cfg.auth is not None,
                             cert_common_names=cfg.tls is not None)
        entries.append(("access_control", acl))
    for key, value in entries:
        c.insert_json5(key, json.dumps(value))
    return c


def open_session(cfg: BusConfig) -> zenoh.Session:
    """Open the process's Zenoh session.

    Raises:
        BusError: Zenoh refused the configuration or an endpoint (e.g. the port is taken), or
            the endpoints do not match the transport (``tls/`` exactly when ``cfg.tls`` is set).
    """
    try:
        check_transport(cfg.listen + cfg.connect, tls=cfg.tls is not None, where="endpoint")
    except ValueError as exc:
        raise BusError(str(exc)) from exc
    try:
        return zenoh.open(zenoh_config(cfg))
    except zenoh.ZError as exc:
        who = f", as {cfg.identity!r}" if cfg.identity is not None else ""
        raise BusError(
            f"cannot open the Zenoh session (listen {cfg.listen}, connect {cfg.connect}{who}): {exc}"
        ) from exc


def undeclare(*entities: object) -> None:
    """Undeclare Zenoh entities (publishers, subscribers, queryables, tokens), ignoring errors."""
    for ent in entities:
        try:
            ent.undeclare()  # type: ignore[attr-defined]
        except zenoh.ZError:
            pass


def close_session(session: zenoh.Session) -> None:
    """Close a session (its tokens disappear at once for the peers)."""
    try:
        session.close()  # type: ignore[no-untyped-call]
    except zenoh.ZError:
        pass
