"""The nav computer notices a ground station going silent (issue 17: loss of the GCS link seen
from both ends).  Reference: PX4's datalink-loss rule (COM_DL_LOSS_T, default 10 s: no GCS
HEARTBEAT for that long after one) and MAVLink common.xml (HEARTBEAT.type MAV_TYPE_GCS = 6).
The GCS is a real pymavlink connection on 127.0.0.1; the nav computer's wall clock is a fake
(``time.monotonic`` patched where the link is judged), so the test never waits on the clock."""

from __future__ import annotations

import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mav2  # noqa: E402

from archytas.mavlink_security import mavlink2_connection  # noqa: E402
from nav_computer.core import NavComputer  # noqa: E402
from nav_computer.mavlink.gcs_link import GcsLink  # noqa: E402
from tests.helpers.nav_wiresim import FakeEstimator, WireSim, feed, scenario  # noqa: E402
from tests.helpers.net import free_udp_port  # noqa: E402


def test_gcs_link_lost_after_the_timeout_and_regained_at_the_next_heartbeat():
    link = GcsLink()
    assert link.judge(100.0, 10.0) is None  # no GCS ever heard: nothing to lose
    link.heard(100.0)
    assert link.judge(110.0, 10.0) is None  # 10 s exactly: not yet
    assert link.judge(110.001, 10.0) is True and link.lost
    assert link.judge(111.0, 10.0) is None  # said once
    link.heard(112.0)
    assert link.judge(112.0, 10.0) is False and not link.lost
    assert link.report() == {"gcs_heartbeats": 2, "gcs_link_losses": 1, "gcs_link_lost": False}


def test_given_a_gcs_that_falls_silent_when_polled_then_lost_then_regained(tmp_path, monkeypatch):
    # GIVEN the nav computer with a GCS (MAV_TYPE_GCS heartbeats) on UDP and COM_DL_LOSS_T 3 s
    now = [1000.0]
    monkeypatch.setattr("nav_computer.core.time.monotonic", lambda: now[0])
    monkeypatch.setattr("nav_computer.mavlink.inbound.time.monotonic", lambda: now[0])
    port = free_udp_port()
    gcs = mavlink2_connection(f"udpin:127.0.0.1:{port}", 255, 190)
    sc = scenario()
    from nav_computer.output import TangentPlane

    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    nc = NavComputer(sc, "fake", tmp_path, estimator=FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef),
                     mavlink_endpoints=[f"udpout:127.0.0.1:{port}"], mavlink_allow_unsigned=True)
    try:
        nc.params.set("COM_DL_LOSS_T", 3.0)
        feed(nc, WireSim(sc).wires(1.2))  # it speaks first, so the GCS knows where to answer
        assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3) is not None

        def beat_and_poll():
            gcs.mav.heartbeat_send(mav2.MAV_TYPE_GCS, mav2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            deadline = time.monotonic_ns() + 3_000_000_000  # the real clock: the datagram's way
            before = nc.mav.gcs.heartbeats
            while nc.mav.gcs.heartbeats == before and time.monotonic_ns() < deadline:
                nc.poll_mavlink()
            assert nc.mav.gcs.heartbeats == before + 1

        def texts():
            return [e["text"] for e in nc.events if e["kind"].startswith("gcs_link")]

        beat_and_poll()
        # WHEN it stays silent 3 s (the fake clock), THEN nothing; past 3 s, "GCS link lost" once
        now[0] += 3.0
        nc.poll_mavlink()
        assert texts() == []
        now[0] += 0.5
        nc.poll_mavlink()
        nc.poll_mavlink()
        assert texts() == ["GCS link lost: no GCS HEARTBEAT"]
        # AND a HEARTBEAT of another autopilot (not a GCS) does not bring it back
        gcs.mav.srcSystem = 2
        gcs.mav.heartbeat_send(mav2.MAV_TYPE_FIXED_WING, mav2.MAV_AUTOPILOT_PX4, 0, 0, 0)
        deadline = time.monotonic_ns() + 1_000_000_000
        while nc.mav.rx_counts["HEARTBEAT"] < 2 and time.monotonic_ns() < deadline:
            nc.poll_mavlink()
        assert nc.mav.rx_counts["HEARTBEAT"] == 2 and texts() == [
            "GCS link lost: no GCS HEARTBEAT"]
        # WHEN the GCS beats again, THEN "GCS link regained"; the report counts one loss
        gcs.mav.srcSystem = 255
        beat_and_poll()
        assert texts() == ["GCS link lost: no GCS HEARTBEAT", "GCS link regained"]
        rep = nc.report()["mavlink_gcs"]
        assert rep["gcs_link_losses"] == 1 and rep["gcs_heartbeats"] == 2
    finally:
        nc.close()
        gcs.close()


@pytest.mark.parametrize("bad", [0.0, 1000.0])
def test_the_timeout_parameter_refuses_values_out_of_range(tmp_path, bad):
    sc = scenario()
    nc = NavComputer(sc, "ekf", tmp_path)
    try:
        with pytest.raises(ValueError, match="COM_DL_LOSS_T|gcs_loss_s"):
            nc.params.set("COM_DL_LOSS_T", bad)
    finally:
        nc.close()
