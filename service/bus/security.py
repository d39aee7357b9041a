"""Bus security of a cell: user/password authentication and access control in Zenoh.

Every process of a cell has an identity (a Zenoh ``usrpwd`` user): ``<robot>.driver``,
``<robot>.controller``, ``geometry``, ``monitor``, ``status`` (``phri status``) and ``tools``
(observers such as the soak tool). One credentials file holds ``user:password`` per line (Zenoh's
dictionary format); a listening process admits only sessions that authenticate against it, so a
process without valid credentials cannot open a session with any process of the cell.

Access control (Zenoh ``access_control``, checked by the receiving process on ingress): on the
keys a process owns, only its identity may put, delete, declare a queryable or a liveliness
token; every other known identity is denied there. The owners::

    <cell>/<robot>/fri/command, <cell>/<robot>/control/**, <cell>/<robot>/controller/**
                                                            <robot>.controller
    <cell>/<robot>/fri/state, <cell>/<robot>/sim/**, <cell>/<robot>/driver/**   <robot>.driver
    <cell>/<robot>/geometry/**, <cell>/geometry/**                              geometry
    <cell>/monitor/**                                                           monitor

Create the credentials file with ``phri credentials <cell.yaml>`` (``phri up`` creates it when
absent). The file is written with mode 0600; anyone who can read it can act as any identity, so
keep it on the cell's hosts only (copy it to each host of a multi-host cell).
"""

from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path

from pydantic import Field

from service.config.base import StrictModel
from service.errors import ConfigError

ACL_MESSAGES = ("put", "delete", "declare_queryable", "liveliness_token")
"""What only a key's owner may do on it."""

CELL_IDENTITIES = ("geometry", "monitor", "status", "tools")
"""Identities of the cell-wide processes and clients."""


class AuthConfig(StrictModel):
    """Zenoh ``usrpwd`` authentication of one process.

    Attributes:
        user: This process's identity.
        password: Its password.
        dictionary_file: The credentials file (``user:password`` lines) a listener checks others against.
    """

    user: str = Field(min_length=1)
    password: str = Field(min_length=1, repr=False)
    dictionary_file: Path


class AclRule(StrictModel):
    """Only ``owners`` may put/delete/declare on ``key_exprs``; every other known user is denied.

    Attributes:
        key_exprs: Key expressions.
        owners: The identities allowed.
    """

    key_exprs: list[str] = Field(min_length=1)
    owners: list[str] = Field(min_length=1)


def robot_identity(robot: str, role: str) -> str:
    """Identity of a robot's process (``<robot>.<role>``)."""
    return f"{robot}.{role}"


def identities(robots: list[str]) -> list[str]:
    """Every identity of a cell with these robots."""
    out = [robot_identity(r, role) for r in robots for role in ("driver", "controller")]
    return out + list(CELL_IDENTITIES)


def acl_rules(cell: str, robots: list[str]) -> list[AclRule]:
    """The access-control rules of a cell (see the module docstring)."""
    rules: list[AclRule] = []
    for r in robots:
        p = f"{cell}/{r}"
        rules += [
            AclRule(key_exprs=[f"{p}/fri/command", f"{p}/control/**", f"{p}/controller/**"],
                    owners=[robot_identity(r, "controller")]),
            AclRule(key_exprs=[f"{p}/fri/state", f"{p}/sim/**", f"{p}/driver/**"],
                    owners=[robot_identity(r, "driver")]),
            AclRule(key_exprs=[f"{p}/geometry/**"], owners=["geometry"]),
        ]
    rules += [AclRule(key_exprs=[f"{cell}/geometry/**"], owners=["geometry"]),
              AclRule(key_exprs=[f"{cell}/monitor/**"], owners=["monitor"])]
    return rules


def access_control(rules: list[AclRule], known_users: list[str]) -> dict[str, object]:
    """The Zenoh ``access_control`` section for ``rules`` (default allow, deny the non-owners)."""
    out_rules, subjects, policies = [], [], []
    for i, rule in enumerate(rules):
        others = sorted(u for u in known_users if u not in rule.owners)
        if not others:
            continue
        out_rules.append({"id": f"r{i}", "messages": list(ACL_MESSAGES), "flows": ["ingress"],
                          "permission": "deny", "key_exprs": list(rule.key_exprs)})
        subjects.append({"id": f"s{i}", "usernames": others})
        policies.append({"rules": [f"r{i}"], "subjects": [f"s{i}"]})
    return {"enabled": True, "default_permission": "allow", "rules": out_rules, "subjects": subjects,
            "policies": policies}


def read_credentials(path: Path) -> dict[str, str]:
    """Read a credentials file (``user:password`` per line; ``#`` comments and blank lines skipped).

    Raises:
        ConfigError: Missing file or a malformed line.
    """
    if not path.is_file():
        raise ConfigError(f"{path}: credentials file not found (create it: phri credentials <cell.yaml>)")
    out: dict[str, str] = {}
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        user, sep, pw = line.partition(":")
        if not sep or not user or not pw:
            raise ConfigError(f"{path}: line {i}: expected 'user:password'")
        out[user] = pw
    return out


def write_credentials(path: Path, users: list[str], *, force: bool = False) -> bool:
    """Create a credentials file with a random password per user (mode 0600).

    Atomic: several processes may call it at once; the first file written wins and the others
    keep it. Returns True if this call wrote it.

    Raises:
        ConfigError: The folder cannot be created or written.
    """
    path = Path(path)
    if path.exists() and not force:
        return False
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write("# phri cell credentials (Zenoh usrpwd dictionary): user:password\n")
            for u in users:
                f.write(f"{u}:{secrets.token_urlsafe(24)}\n")
        try:
            if force:
                os.replace(tmp, path)
                return True
            try:
                os.link(tmp, path)
            except FileExistsError:
                return False
            return True
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot write the credentials file: {exc}") from exc


def auth_for(path: Path, user: str) -> tuple[AuthConfig, list[str]]:
    """Authentication of ``user`` from the credentials file, and every user in it.

    Raises:
        ConfigError: Missing file, or no entry for ``user``.
    """
    creds = read_credentials(path)
    if user not in creds:
        raise ConfigError(f"{path}: no credentials for identity {user!r} (users: {sorted(creds)})")
    return AuthConfig(user=user, password=creds[user], dictionary_file=path.resolve()), sorted(creds)
