"""MAVLink 2 output as a GCS sees it: a pymavlink ``udpin`` listener on a free loopback port
receives the message set with sane values; ENU -> NED at the boundary; the parameter protocol.
References: MAVLink common.xml (message fields, units, MAV_* enums); the simulator's truth
(level flight due east at 50 m/s, 150 m above the origin)."""

from __future__ import annotations

import math
import os

import pytest

os.environ.setdefault("MAVLINK20", "1")  # the listener speaks MAVLink 2 (pymavlink's switch)
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav2

from nav_computer.core import NavComputer
from nav_computer.output import TangentPlane
from tests.helpers.nav_wiresim import FakeEstimator, WireSim, feed, scenario
from tests.helpers.net import free_udp_port


def _drain(conn, timeout=0.5) -> list:
    out = []
    while True:
        m = conn.recv_match(blocking=timeout > 0, timeout=timeout or None)
        if m is None:
            return out
        if m.get_type() != "BAD_DATA":
            out.append(m)


@pytest.fixture()
def link(tmp_path):
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    sc = scenario()
    sim = WireSim(sc)
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    fe = FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef)
    nc = NavComputer(sc, "fake", tmp_path, estimator=fe,
                     mavlink_endpoints=[f"udpout:127.0.0.1:{port}"],
                     mavlink_allow_unsigned=True)  # the explicit opt-out: no key in this test
    yield nc, sim, gcs
    nc.close()
    gcs.close()


def test_gcs_receives_the_message_set_with_sane_values(link):
    nc, sim, gcs = link
    # GIVEN 3 s of flight through the wires, WHEN the GCS reads as it goes (as a GCS does; its
    # socket buffer would not hold 3 s of fast-mode output)
    ev = sim.wires(3.0)
    msgs = []
    for i in range(0, len(ev), 500):
        feed(nc, ev[i:i + 500])
        msgs += _drain(gcs, timeout=0.0)
    msgs += _drain(gcs, timeout=0.3)
    by = {}
    for m in msgs:
        by.setdefault(m.get_type(), []).append(m)
    # THEN the whole set is there, from system 1 component 1
    for t in ("HEARTBEAT", "SYS_STATUS", "GPS_RAW_INT", "GLOBAL_POSITION_INT", "ATTITUDE",
              "LOCAL_POSITION_NED", "ESTIMATOR_STATUS", "STATUSTEXT"):
        assert t in by, f"{t} missing; got {sorted(by)}"
    assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 1 for m in msgs)
    hb = by["HEARTBEAT"][-1]
    assert hb.type == mav2.MAV_TYPE_FIXED_WING and hb.autopilot == mav2.MAV_AUTOPILOT_GENERIC
    assert all(m.get_msgbuf()[0] == 0xFD for m in msgs)  # MAVLink 2 start-of-frame
    # rates in sim time: 1 Hz heartbeat (the sim seconds 0, 1, 2, 3 of 0.005..3.000 s),
    # GLOBAL_POSITION_INT at 50 Hz once there is a solution
    assert len(by["HEARTBEAT"]) == 4
    gp = by["GLOBAL_POSITION_INT"]
    assert len(gp) >= 25 * 1.5  # >= 25 Hz over the 1.8 s since the first fix
    # NED at the boundary: flying east at 50 m/s -> vx (north) 0, vy (east) 5000 cm/s, vz 0
    last = gp[-1]
    assert last.vx == 0 and last.vy == 5000 and last.vz == 0
    assert abs(last.time_boot_ms - 3000) <= 20  # sim time since start, predicted to newest IMU
    assert last.hdg == 9000  # yaw 90 deg
    lp = by["LOCAL_POSITION_NED"][-1]
    t_lp = lp.time_boot_ms / 1000.0
    assert lp.x == pytest.approx(0.0, abs=0.5)  # north
    assert lp.y == pytest.approx(50.0 * t_lp, abs=0.5)  # east
    assert lp.z == pytest.approx(-150.0, abs=0.5)  # down: 150 m above the origin
    att = by["ATTITUDE"][-1]
    assert att.yaw == pytest.approx(math.pi / 2, abs=1e-3)
    gps = by["GPS_RAW_INT"][-1]
    assert gps.fix_type == mav2.GPS_FIX_TYPE_DGPS
    assert gps.satellites_visible >= 6
    assert 50 <= gps.eph <= 500 and 50 <= gps.epv <= 1000  # HDOP/VDOP x 100 of a good sky
    sys_ = by["SYS_STATUS"][-1]
    bits = (mav2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mav2.MAV_SYS_STATUS_SENSOR_GPS | mav2.MAV_SYS_STATUS_AHRS)
    assert sys_.onboard_control_sensors_present & bits == bits
    assert sys_.onboard_control_sensors_health & bits == bits
    est = by["ESTIMATOR_STATUS"][-1]
    assert est.flags & mav2.ESTIMATOR_POS_HORIZ_ABS and est.flags & mav2.ESTIMATOR_ATTITUDE
    assert est.pos_horiz_accuracy == pytest.approx(math.sqrt(2.0), rel=1e-6)  # fake cov = I
    texts = [m.text for m in by["STATUSTEXT"]]
    assert "DGPS fix" in texts


def test_parameter_protocol_lists_reads_and_sets(link):
    nc, sim, gcs = link
    feed(nc, sim.wires(1.0))
    _drain(gcs, timeout=0.2)  # the GCS has learnt the autopilot's address
    n = len(nc.params)
    # WHEN the GCS asks for the list
    gcs.mav.param_request_list_send(1, 1)
    got = {}
    for _ in range(200):
        nc.mav.poll()
        m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.05)
        while m is not None:
            got[m.param_id] = m
            m = gcs.recv_match(type="PARAM_VALUE", blocking=False)
        if len(got) == n:
            break
    # THEN every parameter arrives, with its count and index
    assert len(got) == n and n > 20
    assert {m.param_count for m in got.values()} == {n}
    assert sorted(m.param_index for m in got.values()) == list(range(n))
    assert got["NAV_DGPS_MAXAGE"].param_value == pytest.approx(20.0)  # scenario nav default
    assert "GATE_SIGMA" in got and got["GATE_SIGMA"].param_value == pytest.approx(5.0)

    def set_and_wait(pid, value):
        gcs.mav.param_set_send(1, 1, pid.encode(), value, mav2.MAV_PARAM_TYPE_REAL32)
        for _ in range(200):
            nc.mav.poll()
            m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.05)
            if m is not None and m.param_id == pid:
                return m
        raise AssertionError(f"no PARAM_VALUE for {pid}")

    # WHEN one is set
    m = set_and_wait("NAV_DGPS_MAXAGE", 15.0)
    # THEN the reply carries it and the DGPS corrector uses it
    assert m.param_value == pytest.approx(15.0)
    assert nc.dgps.max_age_s == pytest.approx(15.0)
    # an out-of-range value is refused: the reply carries the value still in force
    m = set_and_wait("NAV_DGPS_MAXAGE", 5000.0)
    assert m.param_value == pytest.approx(15.0)
    # PARAM_REQUEST_READ by name
    gcs.mav.param_request_read_send(1, 1, b"GATE_SIGMA", -1)
    for _ in range(200):
        nc.mav.poll()
        r = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.05)
        if r is not None and r.param_id == "GATE_SIGMA":
            break
    assert r.param_value == pytest.approx(5.0)
    assert nc.report()["param_changes"][0][1:] == ["NAV_DGPS_MAXAGE", 15.0]
