"""The MAVLink messages the ground station asked for, and the sequence numbers on each link.
References: MAVLink common.xml (SYSTEM_TIME, GPS2_RAW, NAMED_VALUE_INT, LOCAL_POSITION_NED_COV
fields and units); the GPS epoch 1980-01-06 = Unix 315 964 800 s and GPS - UTC = 18 s (IERS,
since 2017); the simulator's wires (base corrections at 1 s only -> ages 0, 1, 2 s)."""

from __future__ import annotations

import math
import os

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav2

from nav_computer.core import NavComputer
from nav_computer.output import TangentPlane
from tests.helpers.nav_wiresim import FakeEstimator, WireSim, feed, scenario
from tests.helpers.net import free_udp_port


def _drain(conn, timeout=0.0) -> list:
    out = []
    while True:
        m = conn.recv_match(blocking=timeout > 0, timeout=timeout or None)
        if m is None:
            return out
        if m.get_type() != "BAD_DATA":
            out.append(m)


@pytest.fixture(scope="module")
def received(tmp_path_factory):
    # GIVEN two GCSs on two links, 3 s of flight, base corrections only at t = 1 s
    ports = [free_udp_port(), free_udp_port()]
    gcs = [mavutil.mavlink_connection(f"udpin:127.0.0.1:{p}", source_system=255) for p in ports]
    sc = scenario()
    sim = WireSim(sc)
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    fe = FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef)
    nc = NavComputer(sc, "fake", tmp_path_factory.mktemp("mav"), estimator=fe,
                     mavlink_endpoints=[f"udpout:127.0.0.1:{p}" for p in ports])
    ev = sim.wires(3.0, base_until_s=1.0)
    got: list[list] = [[], []]
    for i in range(0, len(ev), 400):  # the GCSs read as the messages come
        feed(nc, ev[i:i + 400])
        for k in range(2):
            got[k] += _drain(gcs[k])
    nc.finish()  # the last epoch (3 s) is fused when the horizon drains
    for k in range(2):
        got[k] += _drain(gcs[k], timeout=0.3)
    links = nc.mav.link_report()
    nc.close()
    for g in gcs:
        g.close()
    return sim, got, links


def _by(msgs, name):
    return [m for m in msgs if m.get_type() == name]


def test_each_link_sees_one_counter_without_gaps(received):
    _, got, links = received
    for k in range(2):
        seqs = [m.get_seq() for m in got[k]]
        # THEN every message arrived, seq + 1 (mod 256) each time, on both links alike
        assert len(seqs) == links[k]["sent"] > 300
        assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:], strict=False))
        assert links[k]["send_errors"] == 0
        assert links[k]["sndbuf_bytes"] >= 1 << 16  # asked for 4 MiB, the kernel caps it
    assert [m.get_seq() for m in got[0]] == [m.get_seq() for m in got[1]]


def test_system_time_is_utc_from_gps_time(received):
    sim, got, _ = received
    st = _by(got[0], "SYSTEM_TIME")
    assert len(st) == 4  # 1 Hz: sim seconds 0..3
    for m in st:
        gps_s = sim.t0 + m.time_boot_ms / 1000.0
        assert m.time_unix_usec == pytest.approx((gps_s - 18 + 315_964_800) * 1e6, abs=1.0)


def test_gps2_raw_carries_the_correction_age(received):
    _, got, _ = received
    g2 = _by(got[0], "GPS2_RAW")
    g1 = _by(got[0], "GPS_RAW_INT")
    assert len(g2) == len(g1) == 3  # every GNSS epoch (1, 2, 3 s)
    # the corrections of t = 1 s, used at 1, 2, 3 s: 0, 1000, 2000 ms (stale limit 20 s)
    assert [m.dgps_age for m in g2] == [0, 1000, 2000]
    for a, b in zip(g1, g2, strict=False):
        assert (a.lat, a.lon, a.alt, a.satellites_visible, a.fix_type) == (
            b.lat, b.lon, b.alt, b.satellites_visible, b.fix_type)
        assert b.fix_type == mav2.GPS_FIX_TYPE_DGPS and b.dgps_numch == b.satellites_visible


def test_named_values_count_satellites(received):
    _, got, _ = received
    used = _by(got[0], "NAMED_VALUE_INT")
    names = [m.name for m in used]
    assert names.count("SATS_USED") == names.count("SATS_EXCL") == 3
    sats = [m.satellites_visible for m in _by(got[0], "GPS_RAW_INT")]
    # the fake estimator fuses every satellite offered, excludes none
    assert [m.value for m in used if m.name == "SATS_USED"] == sats
    assert {m.value for m in used if m.name == "SATS_EXCL"} == {0}


def test_local_position_ned_cov(received):
    _, got, _ = received
    cov = _by(got[0], "LOCAL_POSITION_NED_COV")
    lp = _by(got[0], "LOCAL_POSITION_NED")
    assert len(cov) == len(lp) >= 15  # 10 Hz once there is a solution
    m, ref = cov[-1], lp[-1]
    assert m.estimator_type == mav2.MAV_ESTIMATOR_TYPE_GPS_INS
    assert (m.x, m.y, m.z, m.vx, m.vy, m.vz) == pytest.approx(
        (ref.x, ref.y, ref.z, ref.vx, ref.vy, ref.vz), abs=1e-4)
    c = list(m.covariance)
    assert len(c) == 45
    # upper triangle, row-major: row i starts at sum_{j<i} (9 - j); the fake covariance is I
    start = [sum(9 - j for j in range(i)) for i in range(9)]
    for i in range(6):
        assert c[start[i]] == pytest.approx(1.0)  # variances x..vz
        assert all(c[start[i] + d] == 0.0 for d in range(1, 6 - i))  # no cross terms
    assert all(math.isnan(c[start[i]]) for i in range(6, 9))  # acceleration: not estimated
