"""Small controls: loopback addresses parsed, not matched by prefix; the credentials file 0600
from its creation in a 0700 folder; MAVLink signatures compared in constant time; the loopback
CAN's sending socket bound to 127.0.0.1.  References: Python's ipaddress (RFC 5735 127.0.0.0/8,
RFC 4291 ::1), os.umask semantics (a mode given at creation), the kernel's socket table."""

from __future__ import annotations

import inspect
import os
import socket
import stat

import pytest

from archytas.bus import acl
from archytas.bus.zenoh_bus import check_loopback, is_loopback_host
from ground_station.dashboard import DashboardServer


@pytest.mark.parametrize("bad", [
    "tcp/127.0.0.1.nip.io:7447",   # a name that begins like a loopback address
    "tcp/127.evil.example:7447",
    "tcp/localhost.example:7447",
    "tcp/[::ffff:10.0.0.1]:7447",
    "tcp/127.0.0.1",                # no port
    "tcp/127.0.0.1:0",
    "tcp/127.0.0.1:70000",
    "tcp/127.0.0.1:7447#iface=eth0",
    "quic/127.0.0.1:7447",
])
def test_names_and_malformed_endpoints_that_look_local_are_refused(bad):
    with pytest.raises(ValueError, match="not on loopback"):
        check_loopback(bad)


@pytest.mark.parametrize("good", ["tcp/127.0.0.1:7447", "tcp/127.1.2.3:1", "tcp/[::1]:7447",
                                  "udp/localhost:7447"])
def test_loopback_endpoints_are_accepted(good):
    check_loopback(good)


def test_dashboard_refuses_a_name_that_only_starts_like_loopback():
    assert not is_loopback_host("127.0.0.1.nip.io")
    with pytest.raises(ValueError, match="loopback"):
        DashboardServer(dict, 0, host="127.0.0.1.nip.io")


def test_credentials_are_never_readable_by_others(tmp_path, monkeypatch):
    # GIVEN a permissive umask (the file would be 0644 if written then chmod-ed)
    old = os.umask(0o022)
    try:
        created = []
        real_open = os.open

        def spy_open(path, flags, mode=0o777, *a, **kw):
            fd = real_open(path, flags, mode, *a, **kw)
            created.append((str(path), stat.S_IMODE(os.fstat(fd).st_mode)))
            return fd

        monkeypatch.setattr(os, "open", spy_open)
        folder = tmp_path / "zenoh"
        folder.mkdir(mode=0o755)  # an existing, too open folder is tightened
        acl_path = acl.write_router_acl(folder, acl.make_credentials())
        monkeypatch.undo()
    finally:
        os.umask(old)
    # THEN the folder is 0700, both files 0600, and every file was 0600 the moment it existed
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    for p in (folder / "users.txt", acl_path):
        assert stat.S_IMODE(p.stat().st_mode) == 0o600, p
    files = [(p, m) for p, m in created if "users.txt" in p or "acl.json" in p]
    assert files and all(m == 0o600 for _, m in files), files


def test_signature_compare_is_constant_time():
    from archytas import mavlink_security

    src = inspect.getsource(mavlink_security)
    assert "hmac.compare_digest(h.digest()[:6]" in src and "digest()[:6] !=" not in src


def test_loopback_can_sending_socket_is_bound_to_127_0_0_1():
    from archytas.bus.can_loopback import LoopbackCanBus

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    bus = LoopbackCanBus(f"239.74.67.{200 + os.getpid() % 50}:{port}")
    try:
        host, _ = bus._tx.getsockname()
        assert host == "127.0.0.1"
    finally:
        bus.shutdown()


def test_dashboard_refuses_a_foreign_host_header():
    """DNS rebinding: a page on evil.example whose name now resolves to 127.0.0.1 sends
    Host: evil.example:<port>; the server answers 403 and never the state."""
    import http.client

    server = DashboardServer(lambda: {"secret": 1}, 0).start()
    try:
        for host, want in ((f"evil.example:{server.port}", 403),
                           (f"127.0.0.1:{server.port}", 200), (f"localhost:{server.port}", 200)):
            c = http.client.HTTPConnection("127.0.0.1", server.port, timeout=5)
            c.putrequest("GET", "/state.json", skip_host=True)
            c.putheader("Host", host)
            c.endheaders()
            r = c.getresponse()
            body = r.read()
            c.close()
            assert r.status == want, host
            assert (b"secret" in body) == (want == 200)
    finally:
        server.stop()


def test_a_relative_constellation_path_resolves_against_the_scenario_file(tmp_path):
    from archytas.scenario import SCENARIO_DIR, ConfigError, load_scenario

    text = (SCENARIO_DIR / "half-doublet.toml").read_text()
    alm = tmp_path / "sc" / "week.alm"
    alm.parent.mkdir()
    alm.write_text("ID: 01\nEccentricity: 0\n")
    sc_path = tmp_path / "sc" / "mine.toml"
    sc_path.write_text(text + '\n[gnss]\nconstellation = "week.alm"\n' if "[gnss]" not in text
                       else text.replace("[gnss]", '[gnss]\nconstellation = "week.alm"', 1))
    assert load_scenario(str(sc_path)).gnss.constellation == str(alm.resolve())
    sc_path.write_text(sc_path.read_text().replace('"week.alm"', '"missing.alm"'))
    with pytest.raises(ConfigError, match=r"gnss.constellation = 'missing.alm': no such file"):
        load_scenario(str(sc_path))
