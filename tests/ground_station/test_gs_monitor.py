"""Monitor: link loss from sequence numbers, heartbeat timeout, the UDP link, tlog, live errors.

Reference for the loss count: the MAVLink 2 packet's 8-bit ``seq`` increments by one per packet
per component (mavlink.io serialization spec), so a jump of k+1 means k packets lost."""

from __future__ import annotations

import math
import os
import socket
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from archytas import frames
from archytas.gpstime import GPSTime
from archytas.scenario import load_scenario
from ground_station.link import LinkTracker
from ground_station.monitor import Monitor
from ground_station.runio import Geometry
from ground_station.telemetry import LiveState


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _crafted(seqs: list[int]) -> list:
    """Pack heartbeats with the given sequence numbers and parse them back (real headers)."""
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    enc.robust_parsing = True
    dec = mav.MAVLink(None)
    out = []
    for s in seqs:
        enc.seq = s
        buf = mav.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(enc)
        out.extend(dec.parse_buffer(buf) or [])
    return out


def test_link_tracker_counts_gaps_and_wraparound():
    seqs = list(range(10)) + list(range(13, 256)) + list(range(5))  # 10, 11, 12 lost
    msgs = _crafted(seqs)
    assert [m.get_seq() for m in msgs] == seqs
    lt = LinkTracker()
    for k, m in enumerate(msgs):
        lt.on_message(m, now_s=0.01 * k)
    assert lt.lost == 3 and lt.received == len(seqs)
    assert lt.loss_pct == pytest.approx(100 * 3 / (len(seqs) + 3), rel=1e-12)
    assert lt.heartbeats == len(seqs)


def test_link_tracker_per_component_and_heartbeat_timeout():
    lt = LinkTracker(heartbeat_timeout_s=3.0)
    for k in range(5):
        lt.packet(1, 1, k, "HEARTBEAT", float(k))
        lt.packet(1, 2, 100 + 2 * k, "ATTITUDE", float(k))  # every other one lost on comp 2
    assert lt.components[(1, 1)].lost == 0 and lt.components[(1, 2)].lost == 4
    assert lt.alive(4.0 + 2.9)
    assert not lt.alive(4.0 + 3.1)
    assert lt.heartbeat_timeouts == 1


def _pump(mon: Monitor, until, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not until():
        assert time.monotonic() < deadline, "monitor did not receive in time"
        mon.poll(0.05)


def test_udp_link_loss_heartbeat_and_tlog(tmp_path):
    port = _free_udp_port()
    tlog = tmp_path / "telemetry.tlog"
    mon = Monitor(LiveState(None), port, tlog)
    tx = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
    sent, skipped = 0, 0
    lats = []
    for k in range(60):
        if k in (20, 40):
            tx.mav.seq = (tx.mav.seq + 2) % 256  # the sender skips two sequence numbers
            skipped += 2
        if k % 10 == 0:
            tx.mav.heartbeat_send(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_GENERIC, 0, 0, 4)
        else:
            lat = int((36.5 + 1e-5 * k) * 1e7)
            lats.append(lat)
            tx.mav.global_position_int_send(10 * k, lat, int(-121.8e7), 50_000, 8_000, 0, 0, 0, 0)
        sent += 1
        if k % 10 == 9:
            _pump(mon, lambda: mon.link.received >= sent)  # noqa: B023 -- no loss between bursts
    assert mon.link.received == sent
    assert mon.link.lost == skipped
    assert mon.report()["link_loss_pct"] == pytest.approx(100 * skipped / (sent + skipped))
    # the monitor answers as a GCS: its HEARTBEAT reaches the sender
    mon.poll(0.05)
    hb = tx.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0)
    assert hb is not None and hb.type == mav.MAV_TYPE_GCS and hb.get_srcSystem() == 255
    mon.close()
    # tlog readable by pymavlink, same messages in the same order
    rd = mavutil.mavlink_connection(str(tlog))
    got = []
    while (m := rd.recv_match()) is not None:
        got.append(m)
    assert len(got) == sent
    assert [m.lat for m in got if m.get_type() == "GLOBAL_POSITION_INT"] == lats
    assert all(abs(m._timestamp - time.time()) < 600 for m in got)  # tlog usec stamps read back


def test_live_error_against_truth_uses_system_time():
    sc = load_scenario("approach")
    geo = Geometry.from_scenario(sc)
    st = LiveState(geo)
    start = sc.time.start_gps.seconds
    o = sc.origin
    # truth: 3000 m before the 28L threshold (the origin) on the extended centreline, then
    # 10 m/s east; 200 Hz over 2 s
    hdg = math.radians(sc.flight_plan.runway.heading_true_deg)
    e0, n0 = -3000.0 * math.sin(hdg), -3000.0 * math.cos(hdg)
    for k in range(400):
        t = start + 0.005 * k
        enu = (e0 + 10.0 * 0.005 * k, n0, 150.0)
        st.on_truth(t, frames.enu_to_ecef(enu, o.lat_rad, o.lon_rad, o.alt_m))
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    dec = mav.MAVLink(None)
    # nav time: boot 0 ms == start + 0.3 s; estimate at boot 1000 ms -> truth at start + 1.3 s
    unix_s = GPSTime.from_seconds(start + 0.3).to_utc().timestamp()
    msgs = [mav.MAVLink_system_time_message(int(unix_s * 1e6), 0)]
    true_enu = (e0 + 13.0, n0, 150.0)
    est_enu = (true_enu[0] + 1.5, true_enu[1] - 0.7, true_enu[2] + 2.0)
    lat, lon, alt = frames.ecef_to_geodetic(frames.enu_to_ecef(est_enu, o.lat_rad,
                                                               o.lon_rad, o.alt_m))
    # GLOBAL_POSITION_INT.alt is above MSL (MAVLink common.xml), as the nav computer sends it:
    # ellipsoid height - N (EGM96, archytas.geoid; N ~ -33 m here, so an ellipsoid height read as
    # MSL would put the estimate 33 m off)
    from archytas.geoid import load_default

    n_m = load_default().undulation_m(math.degrees(lat), math.degrees(lon))
    msgs.append(mav.MAVLink_global_position_int_message(
        1000, int(round(math.degrees(lat) * 1e7)), int(round(math.degrees(lon) * 1e7)),
        int(round((alt - n_m) * 1e3)), 0, 0, 0, 0, 0))
    for m in msgs:
        for p in dec.parse_buffer(m.pack(enc)):
            st.on_mavlink(p, 0.0)
    snap = st.snapshot()
    assert snap["error_approx"] is False
    # tolerance: degE7 quantisation (1.1 cm north, 0.9 cm east) and mm altitude
    assert snap["error_enu_m"] == pytest.approx([1.5, -0.7, 2.0], abs=0.02)
    # runway frame: 3000 m out, then displaced (+14.5 E, -0.7 N) (13 m truth motion + error);
    # its component along the 292 deg landing course is 14.5 sin(292) - 0.7 cos(292) = -13.7 m,
    # i.e. further out
    d_expected = 3000.0 - (14.5 * math.sin(hdg) - 0.7 * math.cos(hdg))
    assert snap["pos"]["dist_to_threshold_m"] == pytest.approx(d_expected, abs=0.05)


def test_geometry_ecef_to_enu_equals_the_frames_function_bit_for_bit():
    """The cached origin and rotation give exactly ``frames.ecef_to_enu``'s numbers."""
    import numpy as np

    geo = Geometry.from_scenario(load_scenario("approach"))
    rng = np.random.default_rng(5)
    for _ in range(200):
        p = frames.geodetic_to_ecef(geo.origin_lat_rad + 1e-3 * rng.normal(),
                                    geo.origin_lon_rad + 1e-3 * rng.normal(), rng.uniform(0, 600))
        want = frames.ecef_to_enu(p, geo.origin_lat_rad, geo.origin_lon_rad, geo.origin_alt_m)
        assert np.array_equal(geo.ecef_to_enu(p), want)
        assert np.array_equal(geo.ecef_to_enu(tuple(p)), want)


def test_runway_frame_with_the_cached_threshold_equals_a_fresh_one():
    import math as m

    import numpy as np

    geo = Geometry.from_scenario(load_scenario("approach"))
    rw = geo.runway
    thr = frames.ecef_to_enu(
        frames.geodetic_to_ecef(m.radians(rw.threshold_lat_deg), m.radians(rw.threshold_lon_deg),
                                rw.threshold_alt_m),
        geo.origin_lat_rad, geo.origin_lon_rad, geo.origin_alt_m)
    enu = np.random.default_rng(2).normal(0.0, 3000.0, (50, 3))
    hdg = m.radians(rw.heading_true_deg)
    d = enu - thr
    want = (-(d[:, 0] * m.sin(hdg) + d[:, 1] * m.cos(hdg)),
            d[:, 0] * m.cos(hdg) - d[:, 1] * m.sin(hdg), d[:, 2])
    for _ in range(2):  # the second call uses the cached threshold
        got = geo.runway_frame(enu)
        assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))
