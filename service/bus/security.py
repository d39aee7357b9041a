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

Mutual TLS (``security.transport: tls``): every endpoint is ``tls/host:port``; every process
presents its identity's certificate (common name = the identity) when it listens and when it
connects, and accepts only peers whose certificate the cell's CA signed. The access-control
rules then name the sender by its certificate's common name, and, with user/password on top, by
the pair (user, common name): a message is denied on an owned key when either names another
identity. User/password authentication stays on under TLS by default
(``security.usrpwd``), so a process needs both its key and its password: a leaked key alone, or a
leaked credentials file alone, opens no session. Create the CA and one key/certificate per
identity with ``phri certs <cell.yaml>`` (``openssl`` on the PATH; keys mode 0600)::

    <certs>/ca.pem  ca.key  <identity>.pem  <identity>.key

``ca.key`` is needed only to issue certificates; the processes read ``ca.pem`` and their own
key and certificate. A certificate names the hosts its process listens on (plus ``localhost``,
``127.0.0.1`` and ``::1``); with ``security.verify_name`` the connecting side checks them, so
run ``phri certs --force`` after moving a listen endpoint to another host.
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import secrets
import shutil
import subprocess
import tempfile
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


class TlsConfig(StrictModel):
    """Mutual TLS of one process (Zenoh ``transport.link.tls``).

    Attributes:
        identity: This process's identity (its certificate's common name).
        root_ca_certificate: The cell's CA certificate (PEM) every peer's certificate must chain to.
        private_key: This process's private key (PEM, PKCS#8), for listening and connecting.
        certificate: Its certificate (PEM), signed by the CA.
        verify_name: When connecting, check that the listener's certificate names the endpoint's host.
    """

    identity: str = Field(min_length=1)
    root_ca_certificate: Path
    private_key: Path
    certificate: Path
    verify_name: bool = True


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


def access_control(rules: list[AclRule], known_users: list[str], *, usernames: bool = True,
                   cert_common_names: bool = False) -> dict[str, object]:
    """The Zenoh ``access_control`` section for ``rules`` (default allow, deny the non-owners).

    Zenoh matches a session against every subject and lets a message pass when any matching
    subject allows it, so a session must match exactly one subject combination: with both ways
    of naming, the subjects are (user, certificate name) pairs, denied when either names a
    non-owner (``{usernames: others, cert_common_names: all}`` and the mirror image).

    Args:
        rules: The ownership rules.
        known_users: Every identity of the cell.
        usernames: The sessions carry ``usrpwd`` users (subject ``usernames``).
        cert_common_names: They carry TLS certificate common names (subject ``cert_common_names``).

    Raises:
        ConfigError: Neither way of naming the identities.
    """
    if not (usernames or cert_common_names):
        raise ConfigError("access control: needs usernames or cert_common_names to name the identities")
    known = sorted(known_users)
    out_rules: list[dict[str, object]] = []
    subjects: list[dict[str, object]] = []
    policies: list[dict[str, object]] = []
    for i, rule in enumerate(rules):
        others = [u for u in known if u not in rule.owners]
        if not others:
            continue
        out_rules.append({"id": f"r{i}", "messages": list(ACL_MESSAGES), "flows": ["ingress"],
                          "permission": "deny", "key_exprs": list(rule.key_exprs)})
        mine: list[dict[str, object]]
        if usernames and cert_common_names:
            mine = [{"id": f"s{i}u", "usernames": others, "cert_common_names": known},
                    {"id": f"s{i}c", "usernames": known, "cert_common_names": others}]
        else:
            mine = [{"id": f"s{i}", ("usernames" if usernames else "cert_common_names"): others}]
        subjects += mine
        policies.append({"rules": [f"r{i}"], "subjects": [str(m["id"]) for m in mine]})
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


# ---------------------------------------------------------------------- mutual TLS

CA_CERT = "ca.pem"
"""The CA certificate's file name in the certificates folder."""

CA_KEY = "ca.key"
"""The CA private key's file name (needed only to issue certificates)."""

LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
"""Host names every certificate carries."""

CA_DAYS = 3650
"""Validity of the CA certificate [days]."""

CERT_DAYS = 825
"""Validity of an identity's certificate [days]."""

_CA_EXT = """[req]
distinguished_name = dn
prompt = no
[dn]
[ca]
basicConstraints = critical, CA:TRUE, pathlen:0
keyUsage = critical, keyCertSign, cRLSign
subjectKeyIdentifier = hash
"""

_LEAF_EXT = """[leaf]
basicConstraints = critical, CA:FALSE
keyUsage = critical, digitalSignature
extendedKeyUsage = serverAuth, clientAuth
subjectKeyIdentifier = hash
authorityKeyIdentifier = keyid
subjectAltName = {san}
"""


def cert_paths(folder: Path, identity: str) -> tuple[Path, Path]:
    """``(certificate, private key)`` of ``identity`` in the certificates folder."""
    return folder / f"{identity}.pem", folder / f"{identity}.key"


def tls_for(folder: Path, identity: str, *, verify_name: bool = True) -> TlsConfig:
    """Mutual TLS of ``identity`` from the certificates folder.

    Raises:
        ConfigError: The CA certificate, the identity's certificate or its key is missing (names the file).
    """
    cert, key = cert_paths(folder, identity)
    ca = folder / CA_CERT
    for path, what in ((ca, "the cell's CA certificate"), (cert, f"the certificate of {identity!r}"),
                       (key, f"the private key of {identity!r}")):
        if not path.is_file():
            raise ConfigError(f"{path}: {what} not found "
                              "(create the cell's certificates: phri certs <cell.yaml>)")
    return TlsConfig(identity=identity, root_ca_certificate=ca.resolve(), private_key=key.resolve(),
                     certificate=cert.resolve(), verify_name=verify_name)


def endpoint_host(endpoint: str) -> str:
    """The host of a ``<protocol>/<host>:<port>`` endpoint (brackets of an IPv6 address removed)."""
    addr = endpoint.split("/", 1)[-1].split("#", 1)[0].split("?", 1)[0]
    host = addr.rsplit(":", 1)[0] if ":" in addr else addr
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def subject_alt_names(hosts: list[str]) -> str:
    """The ``subjectAltName`` value naming ``hosts`` and the loopback names (IP or DNS entries)."""
    out: list[str] = []
    for h in [*LOOPBACK_NAMES, *hosts]:
        try:
            entry = f"IP:{ipaddress.ip_address(h)}"
        except ValueError:
            entry = f"DNS:{h}"
        if entry not in out:
            out.append(entry)
    return ", ".join(out)


def _openssl(*args: str) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise ConfigError("openssl not found on the PATH: phri certs needs it to create the certificates")
    p = subprocess.run([exe, *args], capture_output=True, text=True, timeout=60, check=False)
    if p.returncode != 0:
        raise ConfigError(f"openssl {args[0]} failed ({p.returncode}): {p.stderr.strip()[-500:]}")


def _new_key(path: Path) -> None:
    _openssl("genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(path))
    os.chmod(path, 0o600)


def _issue(work: Path, ca_cert: Path, ca_key: Path, identity: str, hosts: list[str]) -> None:
    """Create ``identity``'s key and certificate (signed by the CA) in ``work``."""
    cert, key = cert_paths(work, identity)
    _new_key(key)
    csr = work / f"{identity}.csr"
    ext = work / f"{identity}.ext"
    ext.write_text(_LEAF_EXT.format(san=subject_alt_names(hosts)), encoding="utf-8")
    _openssl("req", "-new", "-key", str(key), "-subj", f"/CN={identity}", "-out", str(csr))
    _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca_cert), "-CAkey", str(ca_key),
             "-set_serial", f"0x{secrets.token_hex(16)}", "-days", str(CERT_DAYS), "-sha256",
             "-extfile", str(ext), "-extensions", "leaf", "-out", str(cert))
    csr.unlink()
    ext.unlink()


def write_certs(folder: Path, hosts: dict[str, list[str]], *, cell: str = "cell",
                force: bool = False) -> list[str]:
    """Create the cell's CA and a key/certificate per identity (keys mode 0600) with ``openssl``.

    An existing folder is completed: identities without a certificate get one from the existing
    CA (which needs ``ca.key``). ``force`` replaces everything, CA included. Files appear
    complete or not at all (written in a private temporary folder, then renamed).

    Args:
        folder: The certificates folder.
        hosts: Identity -> the hosts its process listens on (its certificate names them).
        cell: The cell's name (in the CA's common name).
        force: Replace the CA and every certificate.

    Returns:
        The identities whose certificates were written (empty: all were there).

    Raises:
        ConfigError: ``openssl`` missing or failing, the folder not writable, or identities missing
            while the CA key is not there.
    """
    folder = Path(folder)
    ca_cert, ca_key = folder / CA_CERT, folder / CA_KEY
    new_ca = force or not ca_cert.is_file()
    todo = [i for i in hosts if force or new_ca or not all(p.is_file() for p in cert_paths(folder, i))]
    if not todo:
        return []
    if not new_ca and not ca_key.is_file():
        raise ConfigError(f"{ca_key}: the CA key is needed to issue certificates for {todo} "
                          "(or replace the whole CA: phri certs --force)")
    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        with tempfile.TemporaryDirectory(prefix=".certs-", dir=folder) as tmp:
            work = Path(tmp)  # mode 0700: keys are never readable by others, not even briefly
            if new_ca:
                cnf = work / "ca.cnf"
                cnf.write_text(_CA_EXT, encoding="utf-8")
                _new_key(work / CA_KEY)
                _openssl("req", "-x509", "-new", "-key", str(work / CA_KEY),
                         "-subj", f"/CN={cell} phri cell CA", "-days", str(CA_DAYS), "-sha256",
                         "-config", str(cnf), "-extensions", "ca",
                         "-out", str(work / CA_CERT))
                cnf.unlink()
                sign_cert, sign_key = work / CA_CERT, work / CA_KEY
            else:
                sign_cert, sign_key = ca_cert, ca_key
            for identity in todo:
                _issue(work, sign_cert, sign_key, identity, hosts[identity])
            # certificates and keys first, the CA last: a reader never pairs a new CA with old leaves
            names = [n for i in todo for n in (f"{i}.key", f"{i}.pem")]
            names += [CA_KEY, CA_CERT] if new_ca else []
            for name in names:
                os.replace(work / name, folder / name)
    except OSError as exc:
        raise ConfigError(f"{folder}: cannot write the certificates: {exc}") from exc
    return todo
