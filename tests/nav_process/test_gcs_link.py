"""The navigation computer as a ground-station library finds it: a pymavlink client (``mavutil``,
MAVLink 2, no archytas code on its side) talking to the node's listening ``udpin`` endpoint.

References: MAVLink common.xml (HEARTBEAT, HOME_POSITION, EXTENDED_SYS_STATE, VFR_HUD, ALTITUDE,
AUTOPILOT_VERSION, MAV_PROTOCOL_CAPABILITY, MAV_CMD_REQUEST_MESSAGE = 512,
MAV_CMD_SET_MESSAGE_INTERVAL = 511, MAV_CMD_GET_MESSAGE_INTERVAL = 510,
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520, GPS_FIX_TYPE), the microservice pages (Message
Interval, Mission: an empty mission is MISSION_COUNT 0), pymavlink ``mavutil.mode_string_v10`` and
``mode_mapping_apm`` (how MAVProxy names a mode); heights: MSL = ellipsoid - N with N the EGM96
undulation (``archytas.geoid``, the grid the receiver's hMSL uses).  The simulator: level flight
due east at 50 m/s, 150 m above the origin (45 N 45 E), GNSS epochs each second.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink import mavutil

from tests.helpers.gcs_client import GcsLink
from tests.helpers.nav_wiresim import FakeEstimator

mav = mavutil.mavlink


@pytest.fixture()
def link(tmp_path):
    lk = GcsLink(tmp_path, allow_unsigned=True)
    yield lk
    lk.close()


def test_udpin_answers_every_gcs_that_speaks_and_nobody_else(link):
    # GIVEN the node listening on udpin and three clients, two of which say HEARTBEAT
    a, b = link.client(255), link.client(254)
    silent = link.client(253, hello=False)
    # WHEN 3 s are flown
    link.fly(3.0)
    # THEN both speakers get the stream (HEARTBEAT at 1 Hz, GLOBAL_POSITION_INT) from 1/1,
    # the silent one nothing (a udpin sends only to who spoke)
    for c in (a, b):
        hb = link.got(c, "HEARTBEAT")
        assert len(hb) >= 3 and all(m.get_srcSystem() == 1 for m in hb)
        assert len(link.got(c, "GLOBAL_POSITION_INT")) >= 50
    assert link.received[id(silent)] == []
    rep = link.nc.mav.link_report()[0]
    assert rep["peers"] == 2 and rep["send_errors"] == 0


def test_zero_config_connect_sequence_finishes(link):
    gcs = link.client()
    link.fly(2.5)
    # WHEN the GCS asks what a library asks on connecting
    # THEN AUTOPILOT_VERSION on REQUEST_MESSAGE: ACCEPTED, then the message, capabilities honest
    ack = link.command(gcs, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED
    assert ack.target_system == 255 and ack.target_component == 190
    av = link.wait_for(gcs, "AUTOPILOT_VERSION")
    assert av is not None
    caps = av.capabilities
    assert caps & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert caps & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST  # INT32 params as float casts
    assert not caps & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert not caps & mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT  # no mission items taken
    # AND the deprecated capabilities request (older GCSs) gives the same message
    ack = link.command(gcs, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert link.wait_for(gcs, "AUTOPILOT_VERSION") is not None
    # AND HOME_POSITION on request: the first GNSS fix (GPS_RAW_INT with a 3D/DGPS fix)
    ack = link.command(gcs, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    home = link.wait_for(gcs, "HOME_POSITION")
    first_fix = next(m for m in link.got(gcs, "GPS_RAW_INT")
                     if m.fix_type >= mav.GPS_FIX_TYPE_3D_FIX)
    assert (home.latitude, home.longitude, home.altitude) == (
        first_fix.lat, first_fix.lon, first_fix.alt)  # same degE7 / mm quantisation
    assert home.z == pytest.approx(-150.0, abs=1.0)  # NED down from the origin: 150 m above
    # AND the empty mission: MISSION_REQUEST_LIST -> MISSION_COUNT 0 addressed to the asker
    link.mark(gcs)
    gcs.mav.mission_request_list_send(1, 1, mav.MAV_MISSION_TYPE_MISSION)
    mc = link.wait_for(gcs, "MISSION_COUNT")
    assert mc is not None and mc.count == 0 and (mc.target_system, mc.target_component) == (
        255, 190)
    # AND what is truly not there: BATTERY_STATUS UNSUPPORTED, a message id that does not exist
    # DENIED (invalid parameter)
    ack = link.command(gcs, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_BATTERY_STATUS)
    assert ack.result == mav.MAV_RESULT_UNSUPPORTED
    ack = link.command(gcs, mav.MAV_CMD_REQUEST_MESSAGE, 65000)
    assert ack.result == mav.MAV_RESULT_DENIED
    # AND the periodic set a GCS library's health check needs is on the link unasked
    for t in ("HOME_POSITION", "EXTENDED_SYS_STATE", "VFR_HUD", "ALTITUDE", "SYS_STATUS"):
        assert link.got(gcs, t), f"{t} never sent"


def test_set_message_interval_is_applied_in_sim_time(link):
    gcs = link.client()
    link.fly(1.5)
    # WHEN VFR_HUD is asked at 10 Hz (100 000 us) and ATTITUDE switched off (-1)
    ack = link.command(gcs, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_VFR_HUD, 100000)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    ack = link.command(gcs, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    n_hud, n_att = len(link.got(gcs, "VFR_HUD")), len(link.got(gcs, "ATTITUDE"))
    link.fly(3.0)
    # THEN 3 sim seconds carry 30 VFR_HUD (+-1 for the slot edges) and no ATTITUDE
    assert abs(len(link.got(gcs, "VFR_HUD")) - n_hud - 30) <= 1
    assert len(link.got(gcs, "ATTITUDE")) == n_att
    # AND GET_MESSAGE_INTERVAL reports what is in force (-1 = off)
    link.command(gcs, mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE)
    mi = link.wait_for(gcs, "MESSAGE_INTERVAL",
                       lambda m: m.message_id == mav.MAVLINK_MSG_ID_ATTITUDE)
    assert mi.interval_us == -1
    # WHEN 0 restores the default (50 Hz)
    link.command(gcs, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 0)
    n_att = len(link.got(gcs, "ATTITUDE"))
    link.fly(2.0)
    assert abs(len(link.got(gcs, "ATTITUDE")) - n_att - 100) <= 2
    # AND a message sent per GNSS epoch has no interval to set: UNSUPPORTED
    ack = link.command(gcs, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_GPS_RAW_INT,
                       100000)
    assert ack.result == mav.MAV_RESULT_UNSUPPORTED


def test_heartbeat_mode_is_ours_and_heights_are_msl(link):
    from archytas.geoid import load_default
    from nav_computer.mavlink.gcs import mode_name

    gcs = link.client()
    link.fly(3.0)
    hb = link.got(gcs, "HEARTBEAT")[-1]
    # THEN the mode decodes with our table (DGPS), never as an ArduPlane mode
    assert hb.type == mav.MAV_TYPE_FIXED_WING and hb.autopilot == mav.MAV_AUTOPILOT_GENERIC
    assert mode_name(hb.custom_mode) == "dgps"
    assert mavutil.mode_string_v10(hb) not in mavutil.mode_mapping_apm.values()
    assert hb.custom_mode not in mavutil.mode_mapping_apm
    # AND GLOBAL_POSITION_INT alt = ellipsoid height - N (EGM96), within 2 mm (1 mm
    # quantisation each side); the ellipsoid height from LOCAL_POSITION_NED of the same tick
    plane = link.nc.plane
    grid = load_default()
    gp = {m.time_boot_ms: m for m in link.got(gcs, "GLOBAL_POSITION_INT")}
    pairs = [(gp[m.time_boot_ms], m) for m in link.got(gcs, "LOCAL_POSITION_NED")
             if m.time_boot_ms in gp]
    assert len(pairs) >= 10
    from archytas.frames import ecef_to_geodetic

    for g, lp in pairs:
        ecef = plane.pos_ecef(np.array([lp.y, lp.x, -lp.z]))
        lat, lon, h = (float(v) for v in ecef_to_geodetic(ecef))
        n = grid.undulation_m(math.degrees(lat), math.degrees(lon))
        assert abs(n) > 0.3  # the test can tell MSL from ellipsoid here (N = 0.57 m at 45N 45E)
        assert g.alt / 1000.0 == pytest.approx(h - n, abs=0.002)
    # AND VFR_HUD / ALTITUDE carry the same MSL height (float m; GLOBAL_POSITION_INT mm)
    last_gp = link.got(gcs, "GLOBAL_POSITION_INT")[-1]
    hud = link.got(gcs, "VFR_HUD")[-1]
    alt = link.got(gcs, "ALTITUDE")[-1]
    assert hud.alt == pytest.approx(last_gp.alt / 1000.0, abs=0.6)  # 50 m/s, tilted 0: same h
    assert alt.altitude_amsl == pytest.approx(hud.alt, abs=0.6)
    assert hud.groundspeed == pytest.approx(50.0, abs=0.01) and hud.heading == 90
    assert math.isnan(hud.airspeed)  # no air data on board
    # AND GPS_RAW_INT alt is MSL too, alt_ellipsoid the ellipsoid height (the pair differ by N)
    gr = [m for m in link.got(gcs, "GPS_RAW_INT") if m.fix_type >= mav.GPS_FIX_TYPE_3D_FIX][-1]
    n = grid.undulation_m(gr.lat / 1e7, gr.lon / 1e7)
    assert (gr.alt_ellipsoid - gr.alt) / 1000.0 == pytest.approx(n, abs=0.002)


class _SlowFake(FakeEstimator):
    """Initialising until its third epoch (a filter that needs several fixes to converge)."""

    def fuse_gnss(self, epoch):
        recs = super().fuse_gnss(epoch)
        if len(self.epochs) < 3:
            self.flags = frozenset({"initialising"})
        return recs


def test_no_fix_is_reported_before_the_first_solution(tmp_path):
    from nav_computer.output import TangentPlane
    from tests.helpers.nav_wiresim import scenario

    sc = scenario()
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    lk = GcsLink(tmp_path, allow_unsigned=True,
                 estimator=_SlowFake(pl.origin_ecef_m, pl.r_enu_ecef))
    try:
        gcs = lk.client()
        lk.fly(4.0)
        raw = lk.got(gcs, "GPS_RAW_INT")
        # THEN the first two epochs say NO_FIX with no position and unknown DOPs
        assert len(raw) >= 3
        for m in raw[:2]:
            assert m.fix_type == mav.GPS_FIX_TYPE_NO_FIX
            assert (m.lat, m.lon, m.alt) == (0, 0, 0) and (m.eph, m.epv) == (65535, 65535)
        assert raw[2].fix_type == mav.GPS_FIX_TYPE_DGPS
        # AND no GLOBAL_POSITION_INT before the first real solution; each one is the flight
        # (150 m above the origin), never the origin itself
        gp = lk.got(gcs, "GLOBAL_POSITION_INT")
        assert gp and gp[0].time_boot_ms >= raw[2].time_usec / 1000 - 1
        assert all(abs(m.relative_alt / 1000.0 - 150.0) < 1.0 for m in gp)
        # AND HOME_POSITION is the first real fix, not an initialising one
        home = lk.got(gcs, "HOME_POSITION")[0]
        assert (home.latitude, home.longitude) == (raw[2].lat, raw[2].lon)
        # AND ATTITUDE flows all along (the IMU's attitude does not wait for GNSS)
        assert lk.got(gcs, "ATTITUDE")[0].time_boot_ms < gp[0].time_boot_ms
    finally:
        lk.close()


def test_no_datagram_and_no_handler_failure_stops_the_node(link):
    import socket

    gcs = link.client()
    link.fly(1.5)
    # WHEN garbage datagrams arrive and a handler raises
    rng = np.random.default_rng(7)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(200):
            s.sendto(rng.bytes(int(rng.integers(1, 300))), ("127.0.0.1", link.port))
        s.sendto(b"\xfd" * 280, ("127.0.0.1", link.port))

    def broken():
        raise RuntimeError("parameter store unavailable")

    link.nc.mav.params.ids = broken
    gcs.mav.param_request_list_send(1, 1)
    link.fly(1.0)
    # THEN the node goes on (HEARTBEAT keeps coming), the failure is counted with its reason
    n_hb = len(link.got(gcs, "HEARTBEAT"))
    link.fly(2.0)
    assert len(link.got(gcs, "HEARTBEAT")) >= n_hb + 2
    rep = link.nc.mav.gcs_report()
    assert rep["handler_errors"].get("PARAM_REQUEST_LIST") == 1
    assert "parameter store unavailable" in rep["last_handler_error"]


def test_enu_to_ned_is_the_frames_conversion():
    from archytas.frames import enu_to_ned as frames_enu_to_ned
    from nav_computer.mavlink_out import enu_to_ned

    for v in ((1.0, 2.0, 3.0), (-4.5, 0.0, 7.25)):
        assert enu_to_ned(v) == tuple(frames_enu_to_ned(v).tolist())


def test_every_requestable_message_is_sent_on_request(link):
    from nav_computer.mavlink.gcs import REQUESTABLE, message_id

    gcs = link.client()
    link.fly(2.5)
    # WHEN each message the node says it can send is requested (after the first fix)
    # THEN each is ACCEPTED and then arrives (pymavlink parses it)
    for name in sorted(REQUESTABLE):
        ack = link.command(gcs, mav.MAV_CMD_REQUEST_MESSAGE, message_id(name))
        assert ack is not None and ack.result == mav.MAV_RESULT_ACCEPTED, name
        assert link.wait_for(gcs, name) is not None, name
    assert link.nc.mav.gcs_report()["handler_errors"] == {}


def test_tcp_server_endpoint_serves_each_connection_and_reassembles_split_frames(tmp_path):
    import socket
    import time

    # GIVEN the node with a TCP server endpoint besides its udpin (ArduPilot SITL's 5760 habit)
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        tcp_port = probe.getsockname()[1]
    lk = GcsLink(tmp_path, allow_unsigned=True, extra_endpoints=[f"tcpin:127.0.0.1:{tcp_port}"])
    try:
        lk.fly(0.5)
        # WHEN a pymavlink TCP client connects, and a raw socket sends one frame in two pieces
        c = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp_port}", source_system=250,
                                       source_component=190)
        lk.clients.append(c)
        lk.received[id(c)] = []
        raw = socket.create_connection(("127.0.0.1", tcp_port))
        enc = mav.MAVLink(None, srcSystem=251, srcComponent=190)
        frame = enc.param_request_read_encode(1, 1, b"NAV_DGPS_MAXAGE", -1).pack(enc)
        raw.sendall(frame[:7])
        lk.fly(0.3)
        raw.sendall(frame[7:])
        lk.fly(2.0)
        # THEN the pymavlink client gets the stream (HEARTBEAT, GLOBAL_POSITION_INT)
        assert len(lk.got(c, "HEARTBEAT")) >= 2 and lk.got(c, "GLOBAL_POSITION_INT")
        # AND the split frame was parsed: its PARAM_VALUE arrived on the raw connection
        raw.settimeout(2.0)
        dec = mav.MAVLink(None)
        got = []
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and not any(
                m.get_type() == "PARAM_VALUE" and m.param_id == "NAV_DGPS_MAXAGE" for m in got):
            got += dec.parse_buffer(raw.recv(65536)) or []
        assert any(m.get_type() == "PARAM_VALUE" and m.param_id == "NAV_DGPS_MAXAGE"
                   for m in got)
        rep = [r for r in lk.nc.mav.link_report() if r["endpoint"].startswith("tcpin")][0]
        assert rep["peers"] == 2 and rep["send_errors"] == 0
        # AND a closed connection is dropped, not an error
        raw.close()
        lk.fly(1.0)
        rep = [r for r in lk.nc.mav.link_report() if r["endpoint"].startswith("tcpin")][0]
        assert rep["peers"] == 1
    finally:
        lk.close()
