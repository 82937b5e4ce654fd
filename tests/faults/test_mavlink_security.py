"""MAVLink 2 signing (archytas.mavlink_security) between two pymavlink connections on 127.0.0.1.

GIVEN the nav-computer side with a key and a CommandAuthenticator installed
WHEN a GCS sends a signed COMMAND_LONG, an unsigned one, and one signed with the wrong key
THEN the first is accepted, the others refused and counted.  Synchronisation: after each
refused command the good GCS sends a signed sentinel; the nav side reads until the sentinel
(UDP on loopback keeps the order of one host's datagrams here; each read has a timeout).
Key derivation reference: MAVProxy's ``signing setup`` = SHA-256 of the passphrase."""

from __future__ import annotations

import hashlib

import pytest
from pymavlink.dialects.v20 import common as mav

from archytas.app.launcher import free_port
from archytas.mavlink_security import (
    CommandAuthenticator,
    key_from_env,
    mavlink2_connection,
    parse_key,
    passphrase_to_key,
    signing_timestamp,
)

SENTINEL = mav.MAV_CMD_REQUEST_MESSAGE


def test_key_parsing(tmp_path):
    assert passphrase_to_key("archytas") == hashlib.sha256(b"archytas").digest()
    hexkey = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff"
    assert parse_key(hexkey) == bytes.fromhex(hexkey)
    assert parse_key(" pass phrase \n") == hashlib.sha256(b"pass phrase").digest()
    f = tmp_path / "key"
    f.write_text(hexkey + "\n")
    assert key_from_env({"ARCHYTAS_MAVLINK_KEY_FILE": str(f)}) == bytes.fromhex(hexkey)
    assert key_from_env({}) is None
    with pytest.raises(ValueError):
        parse_key("  ")
    with pytest.raises(ValueError):
        CommandAuthenticator(b"short")


def _gcs(port: int, key: bytes | None, sysid: int):
    c = mavlink2_connection(f"udpout:127.0.0.1:{port}", sysid, 190)
    if key is not None:
        c.setup_signing(key, sign_outgoing=True)
    return c


def _cmd(conn, command: int, p1: float = 0.0):
    conn.mav.command_long_send(1, 1, command, 0, p1, 0, 0, 0, 0, 0, 0)


def _read_until_sentinel(nav, auth, seen):
    for _ in range(200):
        m = nav.recv_match(type=["COMMAND_LONG", "PARAM_SET", "COMMAND_INT"],
                           blocking=True, timeout=2)
        assert m is not None, "nothing received"
        if auth.check(m).accept:
            seen.append((m.get_srcSystem(), m.command if hasattr(m, "command") else m.get_type()))
            if getattr(m, "command", None) == SENTINEL:
                return
    pytest.fail("no sentinel")


def test_signed_accepted_unsigned_and_wrong_key_refused():
    key = passphrase_to_key("archytas-bench")
    port = free_port(kind=2)  # SOCK_DGRAM
    nav = mavlink2_connection(f"udpin:127.0.0.1:{port}", 1, 1)
    auth = CommandAuthenticator(key)
    auth.install(nav)
    good, unsigned, wrong = (
        _gcs(port, key, 255),
        _gcs(port, None, 254),
        _gcs(port, passphrase_to_key("nope"), 253),
    )
    seen: list = []
    try:
        _cmd(good, mav.MAV_CMD_INJECT_FAILURE, 4)
        _cmd(good, SENTINEL)
        _read_until_sentinel(nav, auth, seen)
        assert seen == [(255, mav.MAV_CMD_INJECT_FAILURE), (255, SENTINEL)]
        assert auth.refusals() == 0

        _cmd(unsigned, mav.MAV_CMD_INJECT_FAILURE, 4)
        unsigned.mav.param_set_send(1, 1, b"EKF_GATE", 3.0, mav.MAV_PARAM_TYPE_REAL32)
        unsigned.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        _cmd(good, SENTINEL)
        _read_until_sentinel(nav, auth, seen)
        assert auth.refused == {"unsigned:COMMAND_LONG": 1, "unsigned:PARAM_SET": 1}

        _cmd(wrong, mav.MAV_CMD_INJECT_FAILURE, 4)
        _cmd(good, SENTINEL)
        _read_until_sentinel(nav, auth, seen)
        assert auth.refused["bad_signature:COMMAND_LONG"] == 1 and auth.refusals() == 3
        assert [s for s in seen if s[0] != 255] == []  # nothing accepted from the other two
        assert nav.mav.signing.reject_count == 3
    finally:
        for c in (nav, good, unsigned, wrong):
            c.close()


def test_check_refuses_unsigned_command_without_install():
    key = passphrase_to_key("k")
    auth = CommandAuthenticator(key)
    sender = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    unsigned = sender.command_long_encode(1, 1, 420, 0, 4, 1, 0, 0, 0, 0, 0).pack(sender)
    hb = sender.heartbeat_encode(6, 8, 0, 0, 0).pack(sender)
    sender.signing.secret_key, sender.signing.sign_outgoing = key, True
    sender.signing.timestamp = signing_timestamp()
    signed = sender.command_long_encode(1, 1, 420, 0, 4, 1, 0, 0, 0, 0, 0).pack(sender)
    assert auth.feed(unsigned + hb) == [] and auth.refused == {"unsigned:COMMAND_LONG": 1}
    (m,) = auth.feed(signed)
    assert m.command == 420 and m.get_signed()
    off = CommandAuthenticator(None)
    assert len(off.feed(unsigned)) == 1 and off.accepted == {"signing_off:COMMAND_LONG": 1}


# ------------------------------------------------------------------ pymavlink's
# record-before-verify

def _forged(sysid: int, compid: int, timestamp: int, link_id: int = 0) -> bytes:
    """A COMMAND_LONG from (sysid, compid) with a signature block of garbage (no key needed)."""
    s = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    s.signing.secret_key, s.signing.sign_outgoing = b"\x00" * 32, True
    s.signing.link_id, s.signing.timestamp = link_id, timestamp
    buf = bytearray(s.command_long_encode(1, 1, 420, 0, 4, 1, 0, 0, 0, 0, 0).pack(s))
    buf[-6:] = b"forged"
    return bytes(buf)


def _signed_cmd(key: bytes, sysid: int = 255, compid: int = 190) -> bytes:
    s = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    s.signing.secret_key, s.signing.sign_outgoing = key, True
    s.signing.timestamp = signing_timestamp()
    return s.command_long_encode(1, 1, 420, 0, 4, 1, 0, 0, 0, 0, 0).pack(s)


def _sig_block(m) -> bool:
    """The frame carries a signature (MAVLink 2 incompat flag 0x01; a reader without the key
    cannot verify it, so ``get_signed()`` is False there)."""
    buf = m.get_msgbuf()
    return buf[0] == 0xFD and bool(buf[2] & 0x01)


def _parse(rx, data: bytes) -> list:
    return [m for m in (rx.parse_buffer(data) or []) if m.get_type() == "COMMAND_LONG"]


def test_one_forged_frame_cannot_lock_the_gcs_out():
    key = passphrase_to_key("archytas-bench")
    forged = _forged(255, 190, (1 << 48) - 1)  # the GCS's stream key, the largest timestamp
    # REFERENCE (the hazard): pymavlink 2.4.50 records the stream timestamp before it checks the
    # signature, so after one forged frame the genuine GCS's commands count as replays
    plain = mav.MAVLink(None)
    plain.robust_parsing = True
    plain.signing.secret_key = key
    assert _parse(plain, forged) == []
    assert _parse(plain, _signed_cmd(key)) == []  # locked out
    # GIVEN the authenticator's own parser (hardened): the genuine command is still accepted
    auth = CommandAuthenticator(key)
    assert auth.feed(forged) == [] and auth.refused == {"bad_signature:COMMAND_LONG": 1}
    (m,) = auth.feed(_signed_cmd(key))
    assert m.command == 420
    # AND a parser set up by hand with auth.allow_unsigned (as nav_computer.mavlink_out does):
    # the first refusal hardens it and clears the poisoned stream
    auth2 = CommandAuthenticator(key)
    rx = mav.MAVLink(None)
    rx.robust_parsing = True
    rx.signing.secret_key, rx.signing.allow_unsigned_callback = key, auth2.allow_unsigned
    rx.signing.timestamp = signing_timestamp()
    assert _parse(rx, forged) == [] and auth2.refused == {"bad_signature:COMMAND_LONG": 1}
    (m,) = _parse(rx, _signed_cmd(key))
    assert m.get_signed() and m.command == 420
    # AND replays are still refused (the stream's timestamp is kept once verified)
    again = _signed_cmd(key)
    assert len(_parse(rx, again)) == 1 and _parse(rx, again) == []


def test_stream_table_is_bounded():
    from archytas.mavlink_security import MAX_STREAMS, harden

    key = passphrase_to_key("k")
    rx = harden(mav.MAVLink(None))
    rx.robust_parsing = True
    rx.signing.secret_key = key
    rx.signing.allow_unsigned_callback = lambda *_: False
    # forged frames from 2000 distinct (system, component, link) keys add nothing
    for k in range(2000):
        _parse(rx, _forged(k % 250 + 1, k // 250 + 1, signing_timestamp(), link_id=k % 7))
    assert rx.signing.stream_timestamps == {}
    # genuinely signed frames from 2 x MAX_STREAMS senders: at most MAX_STREAMS remembered
    n_ok = sum(len(_parse(rx, _signed_cmd(key, sysid=1 + k % 250, compid=1 + k // 250)))
               for k in range(2 * MAX_STREAMS))
    assert n_ok == 2 * MAX_STREAMS and len(rx.signing.stream_timestamps) == MAX_STREAMS


# ------------------------------------------------------------------ GCS <-> nav computer, both
# signed

def _nav(tmp_path, gcs_port: int, key: bytes | None, sink, extra: list[str] = ()):
    from nav_computer.core import NavComputer
    from nav_computer.output import TangentPlane
    from tests.helpers.nav_wiresim import FakeEstimator, WireSim, feed, scenario

    sc = scenario()
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    nc = NavComputer(sc, "fake", tmp_path, estimator=FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef),
                     signing_key=key, fault_sink=sink,
                     mavlink_endpoints=[f"udpout:127.0.0.1:{gcs_port}", *extra])
    nc.params.set("SYS_FAILURE_EN", 1.0)  # fault injection enabled (off by default)
    feed(nc, WireSim(sc).wires(1.2))  # the nav computer speaks first (udpin learns its address)
    return sc, nc


def _until(cond, step, timeout_s: float = 5.0) -> bool:
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        step()
        if cond():
            return True
    return False


def test_gcs_and_nav_both_signed_inject_failure_accepted_rogues_refused_and_counted(tmp_path):
    from ground_station.monitor import Monitor
    from ground_station.telemetry import LiveState

    key = passphrase_to_key("archytas-bench")
    gcs_port = free_port(kind=2)
    mon = Monitor(LiveState(None), gcs_port, tmp_path / "telemetry.tlog", signing_key=key)
    sent: list[bytes] = []
    _, nc = _nav(tmp_path, gcs_port, key, sent.append)
    nav_port = nc.mav.endpoints[0].sock.getsockname()[1]
    rogue, wrong = _gcs(nav_port, None, 254), _gcs(nav_port, passphrase_to_key("nope"), 253)
    try:
        def step():
            nc.mav.poll()
            mon.poll(0.02)

        assert _until(lambda: mon.link.received > 0, step)
        # GIVEN both ends signed; WHEN the GCS sends INJECT_FAILURE(GPS, OFF, 1), signed
        mon.inject_failure(mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_OFF, 1)
        # THEN COMMAND_ACK(420, ACCEPTED) reaches the GCS and the fault is forwarded
        assert _until(lambda: mon.acks, step)
        assert mon.acks == [(420, mav.MAV_RESULT_ACCEPTED)] and len(sent) == 1
        # WHEN an unsigned GCS and one with the wrong key send the same command to the nav port
        _cmd(rogue, mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SENSOR_GPS)
        _cmd(wrong, mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SENSOR_GPS)
        def refused():
            return nc.mav.auth.refused
        assert _until(lambda: refused().get("unsigned:COMMAND_LONG") == 1
                      and refused().get("bad_signature:COMMAND_LONG") == 1, step)
        # THEN neither is executed (nothing forwarded); each is answered COMMAND_ACK DENIED on
        # the link (MavlinkOut answers a refused command; the GCS on the link sees the answers)
        _until(lambda: len(mon.acks) == 3, step)
        assert len(sent) == 1
        assert mon.acks == [(420, mav.MAV_RESULT_ACCEPTED), (420, mav.MAV_RESULT_DENIED),
                            (420, mav.MAV_RESULT_DENIED)]
        assert nc.report()["mavlink_auth"]["refused_total"] == 2
        # AND everything the nav computer sent was signed: the GCS refused nothing of it
        rep = mon.report()
        assert rep["signing"]["signing"] is True and rep["signing"]["refused"] == {}
        assert rep["signing"]["signed_received"] == rep["messages"] > 0
        # WHEN a rogue sends the GCS telemetry, unsigned and wrongly signed
        spoof_u, spoof_w = _gcs(gcs_port, None, 7), _gcs(gcs_port, passphrase_to_key("nope"), 7)
        try:
            spoof_u.mav.heartbeat_send(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_GENERIC, 0, 0, 4)
            spoof_w.mav.global_position_int_send(0, 0, 0, 0, 0, 0, 0, 0, 0)
            assert _until(lambda: mon.signing.refusals() == 2, lambda: mon.poll(0.02))
            # THEN both are dropped before the dashboard and the tlog, counted by reason
            assert mon.signing.refused == {"unsigned:HEARTBEAT": 1,
                                           "bad_signature:GLOBAL_POSITION_INT": 1}
            assert mon.report()["signing"]["unsigned"] == 1
            assert mon.report()["signing"]["bad_signature"] == 1
            assert (7, 190) not in mon.link.components  # never accounted as link traffic
        finally:
            spoof_u.close()
            spoof_w.close()
    finally:
        for c in (rogue, wrong):
            c.close()
        nc.close()
        mon.close()
    # AND the tlog holds only the nav computer's (signed) packets
    from pymavlink import mavutil

    rd = mavutil.mavlink_connection(str(tmp_path / "telemetry.tlog"), dialect="common")
    rd.mav = mav.MAVLink(None)
    got = []
    while (m := rd.recv_match()) is not None:
        got.append(m)
    assert got and {m.get_srcSystem() for m in got} == {1} and all(_sig_block(m) for m in got)


def test_answer_refused_option_acks_denied(tmp_path):
    """The one-line nav-side option (``CommandAuthenticator(key, answer_refused=True)`` in
    MavlinkOut): refused commands are answered COMMAND_ACK DENIED (docs/faults.md section 2),
    still counted by reason and never executed."""
    key = passphrase_to_key("archytas-bench")
    gcs_port = free_port(kind=2)
    gcs = mavlink2_connection(f"udpin:127.0.0.1:{gcs_port}", 255, 190)
    sent: list[bytes] = []
    _, nc = _nav(tmp_path, gcs_port, key, sent.append)
    auth = CommandAuthenticator(key, answer_refused=True)
    nc.mav.auth = auth
    nc.mav._rx.signing.allow_unsigned_callback = auth.allow_unsigned
    acks: list = []
    try:
        assert _until(
            lambda: gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.05) is not None,
            nc.mav.poll,
        )

        def step():
            nc.mav.poll()
            m = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.02)
            if m is not None:
                acks.append((m.result, _sig_block(m)))  # the GCS holds no key until the last

        # the answers go to the GCS port (the nav computer's peer), whoever asked
        nav_port = nc.mav.endpoints[0].sock.getsockname()[1]
        rogue, wrong = _gcs(nav_port, None, 254), _gcs(nav_port, passphrase_to_key("nope"), 253)
        _cmd(rogue, mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SENSOR_GPS)  # unsigned
        assert _until(lambda: len(acks) == 1, step)
        _cmd(wrong, mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SENSOR_GPS)
        assert _until(lambda: len(acks) == 2, step)
        rogue.close()
        wrong.close()
        gcs.setup_signing(key, sign_outgoing=True)
        gcs.mav.command_long_send(1, 1, 420, 0, mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_OFF,
                                  1, 0, 0, 0, 0)
        assert _until(lambda: len(acks) == 3, step)
        assert acks == [(mav.MAV_RESULT_DENIED, True), (mav.MAV_RESULT_DENIED, True),
                        (mav.MAV_RESULT_ACCEPTED, True)]
        assert auth.refused == {"unsigned:COMMAND_LONG": 1,
                                "bad_signature:COMMAND_LONG": 1} and len(sent) == 1
    finally:
        gcs.close()
        nc.close()


def test_fault_cli_sends_signed_inject_failure(tmp_path, monkeypatch, capsys):
    import threading

    from emulators.fault_injector import EXIT_NO_ROUTER, EXIT_OK, cli

    key = passphrase_to_key("archytas-bench")
    gcs_port, cli_port = free_port(kind=2), free_port(kind=2)
    sent: list[bytes] = []
    _, nc = _nav(tmp_path, gcs_port, key, sent.append, extra=[f"udpin:127.0.0.1:{cli_port}"])
    try:
        def run(passphrase: str) -> int:
            monkeypatch.setenv("ARCHYTAS_MAVLINK_KEY", passphrase)
            out: list[int] = []
            th = threading.Thread(target=lambda: out.append(cli(
                ["mavlink", "gps", "off", "1", "--send", f"udpout:127.0.0.1:{cli_port}",
                 "--timeout", "1.5"])))
            th.start()
            while th.is_alive():
                nc.mav.poll()
                th.join(0.01)
            return out[0]

        # GIVEN the nav computer listening on a second endpoint; WHEN the CLI sends, signed
        assert run("archytas-bench") == EXIT_OK
        assert "MAV_RESULT_ACCEPTED" in capsys.readouterr().out and len(sent) == 1
        # AND with the wrong key: no answer (refused in the parser), counted, nothing forwarded
        assert run("wrong-key") == EXIT_NO_ROUTER
        assert "no COMMAND_ACK" in capsys.readouterr().err
        assert nc.mav.auth.refused == {"bad_signature:COMMAND_LONG": 1} and len(sent) == 1
    finally:
        nc.close()


# ------------------------------------------------------------------ authenticated by default:
# reads answered to anyone, state changes need the key (or the explicit unsigned opt-out)

def _link(tmp_path, **kw):
    from tests.helpers.gcs_client import GcsLink

    lk = GcsLink(tmp_path, **kw)
    return lk


def test_without_key_and_without_opt_out_every_state_change_is_refused(tmp_path):
    # GIVEN a nav computer with no key and no ARCHYTAS_MAVLINK_UNSIGNED (the default)
    sent: list[bytes] = []
    lk = _link(tmp_path, fault_sink=sent.append)
    try:
        gcs = lk.client()
        lk.fly(1.5)
        pid = "NAV_DGPS_MAXAGE"
        before = lk.nc.params.get(pid)
        # WHEN an unsigned GCS sets a parameter, enables and injects a failure
        lk.mark(gcs)
        gcs.mav.param_set_send(1, 1, pid.encode(), before - 5.0, mav.MAV_PARAM_TYPE_REAL32)
        pv = lk.wait_for(gcs, "PARAM_VALUE", lambda m: m.param_id == pid)
        ack = lk.command(gcs, mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SENSOR_GPS,
                         mav.FAILURE_TYPE_OFF, 1)
        # THEN the parameter is unchanged (its PARAM_VALUE says so) and the command DENIED
        assert pv is not None and pv.param_value == pytest.approx(before)
        assert lk.nc.params.get(pid) == before
        assert ack is not None and ack.result == mav.MAV_RESULT_DENIED and sent == []
        assert any("needs signing" in m.text for m in lk.got(gcs, "STATUSTEXT"))
        refused = lk.nc.mav.auth.stats()["refused"]
        assert refused == {"no_key:PARAM_SET": 1, "no_key:COMMAND_LONG": 1}
        # AND the reads a GCS connects with still work: parameter list, REQUEST_MESSAGE
        lk.mark(gcs)
        gcs.mav.param_request_read_send(1, 1, pid.encode(), -1)
        assert lk.wait_for(gcs, "PARAM_VALUE", lambda m: m.param_id == pid) is not None
        ack = lk.command(gcs, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
    finally:
        lk.close()


def test_signed_nav_answers_unsigned_reads_and_takes_only_signed_writes(tmp_path):
    key = passphrase_to_key("archytas-bench")
    lk = _link(tmp_path, key=key)
    try:
        # GIVEN a keyless GCS (zero configuration) and one holding the key
        anon, op = lk.client(255), lk.client(254)
        op.setup_signing(key, sign_outgoing=True)
        op.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        lk.fly(1.5)
        # THEN the keyless GCS reads the signed telemetry (signature block present)
        hb = lk.got(anon, "HEARTBEAT")
        assert hb and all(_sig_block(m) for m in hb)
        # AND its reads are answered: the parameter list, the empty mission
        lk.mark(anon)
        anon.mav.param_request_list_send(1, 1)
        anon.mav.mission_request_list_send(1, 1, 0)
        assert lk.wait_for(anon, "MISSION_COUNT") is not None
        n = len(lk.nc.params)
        assert len({m.param_id for m in lk.got(anon, "PARAM_VALUE")}) == n
        # WHEN it sets a parameter unsigned: refused; the GCS holding the key: applied
        pid = "NAV_DGPS_MAXAGE"
        before = lk.nc.params.get(pid)
        anon.mav.param_set_send(1, 1, pid.encode(), 12.0, mav.MAV_PARAM_TYPE_REAL32)
        lk.fly(0.5)
        assert lk.nc.params.get(pid) == before
        lk.mark(op)
        op.mav.param_set_send(1, 1, pid.encode(), 12.0, mav.MAV_PARAM_TYPE_REAL32)
        pv = lk.wait_for(op, "PARAM_VALUE", lambda m: m.param_id == pid and m.param_value == 12.0)
        assert pv is not None and lk.nc.params.get(pid) == 12.0
        stats = lk.nc.mav.auth.stats()
        assert stats["refused"] == {"unsigned:PARAM_SET": 1}
        assert stats["accepted"]["signed:PARAM_SET"] == 1
        # AND the udpin knows which peer proved the key
        assert lk.nc.mav.link_report()[0]["peers_signed"] == 1
    finally:
        lk.close()


def test_failure_injection_is_off_until_sys_failure_en_is_set_signed(tmp_path):
    key = passphrase_to_key("archytas-bench")
    sent: list[bytes] = []
    lk = _link(tmp_path, key=key, fault_sink=sent.append)
    try:
        op = lk.client(254, hello=False)
        op.setup_signing(key, sign_outgoing=True)
        op.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        lk.fly(1.5)
        # GIVEN SYS_FAILURE_EN at its default (0); WHEN a signed INJECT_FAILURE arrives
        assert lk.nc.params.get("SYS_FAILURE_EN") == 0.0
        args = (mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_OFF, 1)
        ack = lk.command(op, *args)
        # THEN DENIED (docs/faults.md), nothing forwarded, a STATUSTEXT says why
        assert ack.result == mav.MAV_RESULT_DENIED and sent == []
        assert any("SYS_FAILURE_EN" in m.text for m in lk.got(op, "STATUSTEXT"))
        # WHEN the operator enables it (a signed PARAM_SET) THEN the same command is ACCEPTED
        lk.mark(op)
        op.mav.param_set_send(1, 1, b"SYS_FAILURE_EN", 1.0, mav.MAV_PARAM_TYPE_UINT8)
        assert lk.wait_for(op, "PARAM_VALUE", lambda m: m.param_id == "SYS_FAILURE_EN"
                           and m.param_value == 1.0) is not None
        ack = lk.command(op, *args)
        assert ack.result == mav.MAV_RESULT_ACCEPTED and len(sent) == 1
    finally:
        lk.close()


def test_unsigned_opt_out_is_explicit():
    from archytas.mavlink_security import unsigned_opt_out

    assert unsigned_opt_out({}) is False
    assert unsigned_opt_out({"ARCHYTAS_MAVLINK_UNSIGNED": "0"}) is False
    assert unsigned_opt_out({"ARCHYTAS_MAVLINK_UNSIGNED": "1"}) is True
    assert unsigned_opt_out({"ARCHYTAS_MAVLINK_UNSIGNED": "yes"}) is True
    with pytest.raises(ValueError, match="ARCHYTAS_MAVLINK_UNSIGNED"):
        unsigned_opt_out({"ARCHYTAS_MAVLINK_UNSIGNED": "maybe"})


def test_signatures_are_compared_in_constant_time(monkeypatch):
    import hmac

    import archytas.mavlink_security as sec

    calls: list[tuple[bytes, bytes]] = []
    real = hmac.compare_digest

    def spy(a, b):
        calls.append((bytes(a), bytes(b)))
        return real(a, b)

    monkeypatch.setattr(sec.hmac, "compare_digest", spy)
    key = passphrase_to_key("k")
    rx = sec.harden(mav.MAVLink(None))
    rx.robust_parsing = True
    rx.signing.secret_key = key
    rx.signing.allow_unsigned_callback = lambda *_: False
    # WHEN a signed frame is verified THEN the 6-byte signature went through compare_digest
    assert len(_parse(rx, _signed_cmd(key, sysid=9, compid=9))) == 1
    assert calls and all(len(a) == len(b) == 6 for a, b in calls)


def test_an_unsigned_gcs_cannot_slow_or_silence_the_shared_stream(tmp_path):
    key = passphrase_to_key("archytas-bench")
    lk = _link(tmp_path, key=key)
    try:
        anon, op = lk.client(255), lk.client(254)
        op.setup_signing(key, sign_outgoing=True)
        op.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        lk.fly(1.5)
        # WHEN a keyless GCS asks HEARTBEAT off and GLOBAL_POSITION_INT at 1 Hz: DENIED
        for mid, us in ((mav.MAVLINK_MSG_ID_HEARTBEAT, -1),
                        (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e6)):
            ack = lk.command(anon, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mid, us)
            assert ack.result == mav.MAV_RESULT_DENIED
        # BUT it may ask for more (VFR_HUD at 10 Hz, default 5) and restore a default
        ack = lk.command(anon, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_VFR_HUD, 1e5)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        ack = lk.command(anon, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_VFR_HUD, 0)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        # THEN the other GCS still gets HEARTBEAT at 1 Hz and GLOBAL_POSITION_INT at 50 Hz
        n_hb, n_gp = len(lk.got(op, "HEARTBEAT")), len(lk.got(op, "GLOBAL_POSITION_INT"))
        lk.fly(2.0)
        assert len(lk.got(op, "HEARTBEAT")) - n_hb == 2
        assert abs(len(lk.got(op, "GLOBAL_POSITION_INT")) - n_gp - 100) <= 2
        # AND the key holder may switch a message off
        ack = lk.command(op, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_VFR_HUD, -1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
    finally:
        lk.close()
