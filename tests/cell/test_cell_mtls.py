"""Mutual TLS of a cell (``security.transport: tls``) across real processes on loopback.

- ``phri certs`` writes the CA and a key/certificate per identity (keys 0600, common name = identity,
  signed by the CA as ``openssl verify`` checks); the processes' Zenoh configs carry them; the cell
  file rejects mixed endpoints and a process with a missing certificate names the file.
- ``verify_name``: a listener whose certificate does not name the endpoint's host is refused (and
  accepted with the check off).
- Against a TLS driver: a client without a certificate (but with a valid password), a client with
  a certificate of another CA, and plain TCP open no session; valid certificates of a non-controller
  identity, and the controller's certificate with another identity's password (or the reverse), send
  1,000 well-formed commands each and the driver applies 0.
- Then the controller connects over mutual TLS and commands the robot (its replies reach the driver).
"""

import json
import os
import stat
import subprocess
import sys
import time

import pytest
import yaml
import zenoh
from cell_helpers import endpoints, free_port, processes, wait_for, write_cell
from test_cell_security import N_ROGUE, _driver_status, _rogue_commands

from service.bus.presence import query_status
from service.bus.security import (
    CA_CERT,
    CA_KEY,
    access_control,
    acl_rules,
    cert_paths,
    tls_for,
    write_certs,
    write_credentials,
)
from service.bus.session import BusConfig, BusError, close_session, open_session, zenoh_config
from service.config.cell import load_cell
from service.errors import ConfigError


def _tls_cell(tmp_path, *, mode="realtime", security=None, certs=True):
    cell = write_cell(tmp_path, mode=mode, extra={"security": {"mode": "on", "transport": "tls",
                                                               **(security or {})}})
    cell.write_text(cell.read_text(encoding="utf-8").replace("tcp/", "tls/"), encoding="utf-8")
    c = load_cell(cell)
    if c.security.usrpwd:
        assert write_credentials(c.security.credentials, c.identities())
    if certs:
        p = subprocess.run([sys.executable, "-m", "service.cli", "certs", str(cell)], capture_output=True,
                           text=True, timeout=120)
        assert p.returncode == 0, p.stderr
    return cell


def _session(cell, identity, *, eps=None, **update):
    c = load_cell(cell)
    bus = BusConfig(connect=eps or [endpoints(cell)["driver"]], connect_timeout_ms=500)
    bus = c.secure_bus(bus, identity)
    return open_session(bus.model_copy(update=update))


def _no_session(s, label):
    try:
        time.sleep(0.5)
        assert list(s.info.peers_zid()) == [], label
        assert query_status(s, "cell/**/status", timeout=0.3) == {}, label
    finally:
        close_session(s)


def _openssl(*args):
    return subprocess.run(["openssl", *args], capture_output=True, text=True, timeout=30, check=True).stdout


def test_certs_command_tls_bus_and_validation(tmp_path):
    cell = _tls_cell(tmp_path)
    c = load_cell(cell)
    folder = c.security.cert_dir
    assert folder == tmp_path / "runs" / "certs"  # beside the credentials by default
    moved = c.security.model_copy(update={"credentials": tmp_path / "elsewhere" / "creds"})
    assert moved.cert_dir == tmp_path / "elsewhere" / "certs"
    assert (folder / CA_CERT).is_file() and stat.S_IMODE(os.stat(folder / CA_KEY).st_mode) == 0o600
    for ident in c.identities():
        cert, key = cert_paths(folder, ident)
        assert stat.S_IMODE(os.stat(key).st_mode) == 0o600, ident
        assert f"CN={ident}" in _openssl("x509", "-in", str(cert), "-noout", "-subject").replace(" ", "")
        assert _openssl("verify", "-CAfile", str(folder / CA_CERT), str(cert)).strip() == f"{cert}: OK"
    san = _openssl("x509", "-in", str(cert_paths(folder, "iiwa.driver")[0]), "-noout",
                   "-ext", "subjectAltName")
    assert "IP Address:127.0.0.1" in san and "DNS:localhost" in san
    before = (folder / CA_CERT).read_bytes()
    assert write_certs(folder, c.listen_hosts(), cell=c.name) == []  # complete: nothing rewritten
    assert (folder / CA_CERT).read_bytes() == before
    os.unlink(cert_paths(folder, "tools")[0])
    assert write_certs(folder, c.listen_hosts(), cell=c.name) == ["tools"]  # completed from the same CA
    assert (folder / CA_CERT).read_bytes() == before
    os.rename(folder / CA_KEY, tmp_path / "ca.key.away")
    os.unlink(cert_paths(folder, "tools")[0])
    with pytest.raises(ConfigError, match=f"{folder / CA_KEY}: the CA key is needed"):
        write_certs(folder, c.listen_hosts(), cell=c.name)
    os.rename(tmp_path / "ca.key.away", folder / CA_KEY)
    assert write_certs(folder, c.listen_hosts(), cell=c.name) == ["tools"]

    # the driver's Zenoh config: mutual TLS with its own key, only the tls protocol, user/password on top
    bus = c.driver_bus(c.robots[0])
    assert bus.tls is not None and bus.auth is not None and bus.auth.user == "iiwa.driver"
    z = zenoh_config(bus)
    tls = json.loads(z.get_json("transport/link/tls"))
    cert, key = cert_paths(folder, "iiwa.driver")
    assert tls["root_ca_certificate"] == str((folder / CA_CERT).resolve())
    assert tls["listen_certificate"] == tls["connect_certificate"] == str(cert.resolve())
    assert tls["listen_private_key"] == tls["connect_private_key"] == str(key.resolve())
    assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
    assert json.loads(z.get_json("transport/link/protocols")) == ["tls"]
    assert json.loads(z.get_json("listen/endpoints"))[0].startswith("tls/127.0.0.1:")
    acl = json.loads(z.get_json("access_control"))
    assert {"usernames", "cert_common_names"} <= set(acl["subjects"][0])

    # mixing is rejected at load, naming the key and the endpoint
    data = yaml.safe_load(cell.read_text(encoding="utf-8"))
    data["robots"][0]["controller"]["listen"] = ["tcp/127.0.0.1:7999"]
    bad = tmp_path / "mixed.yaml"
    bad.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"mixed.yaml.*robots.iiwa.controller.listen.*tcp/127.0.0.1:7999"):
        load_cell(bad)
    data = yaml.safe_load(cell.read_text(encoding="utf-8"))
    data["security"]["transport"] = "tcp"
    bad.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"robots.iiwa.driver.listen.*'tls/' endpoint needs security"):
        load_cell(bad)
    data["security"]["usrpwd"] = False
    bad.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError, match="usrpwd: false needs transport 'tls'"):
        load_cell(bad)
    # a missing certificate or key: the error names the file
    cert, key = cert_paths(folder, "iiwa.controller")
    os.unlink(key)
    with pytest.raises(ConfigError, match=f"{key}: the private key of 'iiwa.controller' not found"):
        c.controller_bus(c.robots[0])
    p = subprocess.run([sys.executable, "-m", "service.cli", "controller", str(cell)], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2 and str(key) in p.stderr, p.stderr[-2000:]
    # a tls cell cannot run insecure; a bus with tls endpoints but no certificate is refused
    with pytest.raises(ConfigError, match=r"security\.transport is 'tls' but security is off"):
        c.with_security("off").driver_bus(c.robots[0])
    with pytest.raises(BusError, match="'tls/' endpoint needs"):
        open_session(BusConfig(connect=[endpoints(cell)["driver"]]))


def test_verify_name_checks_the_listeners_host(tmp_path):
    """A listener on 127.0.0.2 whose certificate names only the loopback names of 127.0.0.1."""
    folder = tmp_path / "certs"
    write_certs(folder, {"a": [], "b": []})
    port = free_port()
    ep = f"tls/127.0.0.2:{port}"
    listener = open_session(BusConfig(listen=[ep], tls=tls_for(folder, "a")))
    try:
        peers = {}
        for verify in (True, False):
            s = open_session(BusConfig(connect=[ep], connect_timeout_ms=500,
                                       tls=tls_for(folder, "b", verify_name=verify)))
            try:
                wait_for(lambda s=s: list(s.info.peers_zid()), timeout=1.0 if verify else 10.0)
                peers[verify] = len(list(s.info.peers_zid()))
            finally:
                close_session(s)
    finally:
        close_session(listener)
    assert peers == {True: 0, False: 1}


def test_access_control_pairs_of_user_and_certificate():
    """Zenoh lets a message pass when any matching subject allows it: one (user, name) pair per session."""
    rules = acl_rules("cell", ["iiwa"])
    users = sorted(["iiwa.driver", "iiwa.controller", "tools"])
    both = access_control(rules, users, usernames=True, cert_common_names=True)
    cmd = next(i for i, r in enumerate(rules) if "cell/iiwa/fri/command" in r.key_exprs)
    policy = next(p for p in both["policies"] if p["rules"] == [f"r{cmd}"])  # type: ignore[attr-defined]
    subjects = {s["id"]: s for s in both["subjects"]}  # type: ignore[attr-defined]

    def denied(user, name):
        return any(user in subjects[s]["usernames"] and name in subjects[s]["cert_common_names"]
                   for s in policy["subjects"])

    assert not denied("iiwa.controller", "iiwa.controller")
    assert denied("tools", "iiwa.controller") and denied("iiwa.controller", "tools")
    assert denied("tools", "tools")
    only_tls = access_control(rules, users, usernames=False, cert_common_names=True)
    assert all(set(s) == {"id", "cert_common_names"} for s in only_tls["subjects"])  # type: ignore[attr-defined]
    with pytest.raises(ConfigError):
        access_control(rules, users, usernames=False, cert_common_names=False)


def test_mtls_driver_refuses_strangers_applies_0_rogue_commands_and_obeys_its_controller(tmp_path):
    cell = _tls_cell(tmp_path)
    c = load_cell(cell)
    other = tmp_path / "other_ca"
    write_certs(other, c.listen_hosts(), cell="other")
    drv_ep = endpoints(cell)["driver"]
    with processes() as start:
        drv = start("driver", ["driver", str(cell)], tmp_path)
        status = _session(cell, "status")
        try:
            assert wait_for(lambda: _driver_status(status), timeout=60), drv.log()
            # no certificate (a valid password), another CA's certificate, plain TCP: no session
            auth = c.secure_bus(BusConfig(), "tools").auth
            assert auth is not None
            raw = zenoh.Config()
            for k, v in (("mode", "peer"), ("connect/endpoints", [drv_ep]),
                         ("scouting/multicast/enabled", False),
                         ("transport/link/tls", {"root_ca_certificate": str(c.security.cert_dir / CA_CERT)}),
                         ("transport/auth/usrpwd", {"user": auth.user, "password": auth.password})):
                raw.insert_json5(k, json.dumps(v))
            _no_session(zenoh.open(raw), "no certificate")
            for ident in ("tools", "iiwa.controller"):
                foreign = c.model_copy(update={"security": c.security.model_copy(update={"certs": other})})
                bus = BusConfig(connect=[drv_ep], connect_timeout_ms=500)
                _no_session(open_session(foreign.secure_bus(bus, ident)), f"other CA {ident}")
            tcp = BusConfig(connect=[drv_ep.replace("tls/", "tcp/")], connect_timeout_ms=500)
            _no_session(open_session(tcp), "plain tcp")
            # valid identities that are not the controller, or only half of it: 1,000 commands, 0 applied
            tools = _session(cell, "tools")
            ctl_auth = c.secure_bus(BusConfig(), "iiwa.controller").auth
            ctl_tls = c.secure_bus(BusConfig(), "iiwa.controller").tls
            rogues = {"tools": tools,
                      "controller cert + tools password": _session(cell, "tools", tls=ctl_tls),
                      "tools cert + controller password": _session(cell, "tools", auth=ctl_auth)}
            sent = {}
            for name, s in rogues.items():
                try:
                    assert wait_for(lambda s=s: list(s.info.peers_zid()), timeout=10), name
                    sent[name] = _rogue_commands(s, N_ROGUE)
                finally:
                    close_session(s)
            time.sleep(0.2)
            st = _driver_status(status)
            print(f"\nmTLS rogues: sent {sent}, driver decoded {st['decode']['accepted']}, "
                  f"applied {st['replies']}")
            assert all(n == N_ROGUE for n in sent.values()), sent
            assert st["decode"]["accepted"] == 0 and sum(st["decode"]["rejected"].values()) == 0
            assert st["replies"] == 0 and st["session_cycles"]["COMMANDING_ACTIVE"] == 0

            # the controller over mutual TLS commands the robot
            ctl = start("controller", ["controller", str(cell)], tmp_path)

            def commanding():
                s = _driver_status(status)
                return s if s and s["session_state"] == "COMMANDING_ACTIVE" and s["replies"] >= 500 else None

            st = wait_for(commanding, timeout=90)
            assert st, drv.log()[-3000:] + ctl.log()[-3000:]
        finally:
            close_session(status)
    print(f"controller over mTLS: {st['replies']} commands applied, decoded {st['decode']['accepted']}, "
          f"commanding cycles {st['session_cycles']['COMMANDING_ACTIVE']}, bindings {st['bindings']}")
    assert st["bindings"] >= 1 and st["foreign_commands"] == 0


def test_mtls_without_usrpwd(tmp_path):
    """Certificates only (``usrpwd: false``): the identity is the certificate's common name."""
    cell = _tls_cell(tmp_path, security={"usrpwd": False, "mode": "auto"})
    c = load_cell(cell)
    assert c.secure and not c.security.credentials.exists()
    bus = c.driver_bus(c.robots[0])
    assert bus.auth is None and bus.tls is not None and bus.identity == "iiwa.driver"
    with processes() as start:
        drv = start("driver", ["driver", str(cell)], tmp_path)
        status = _session(cell, "status")
        try:
            assert wait_for(lambda: _driver_status(status), timeout=60), drv.log()
            rogue = _session(cell, "tools")
            try:
                assert wait_for(lambda: list(rogue.info.peers_zid()), timeout=10)
                sent = _rogue_commands(rogue, 300)
            finally:
                close_session(rogue)
            time.sleep(0.2)
            st = _driver_status(status)
        finally:
            close_session(status)
    assert sent == 300
    assert st["decode"]["accepted"] == 0 and st["replies"] == 0


def test_phri_up_creates_the_certificates_of_a_tls_cell(tmp_path):
    """``phri up``'s security step writes the credentials and, for a TLS cell, every certificate."""
    from service.launcher import _up_security

    cell = load_cell(_tls_cell(tmp_path, certs=False))
    folder = cell.security.cert_dir
    assert not folder.exists()
    assert _up_security(cell, insecure=False) == "on"
    assert cell.security.credentials.is_file()
    for identity in cell.identities():
        for path in cert_paths(folder, identity):
            assert path.is_file(), path
    assert (folder / "ca.pem").is_file()
    assert _up_security(cell, insecure=False) == "on"  # a second start keeps what is there
