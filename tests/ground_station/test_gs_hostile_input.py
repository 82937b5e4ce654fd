"""The ground station survives any value a MAVLink message can carry, and its dashboard serves
strict JSON.

References: MAVLink common.xml (NAMED_VALUE_FLOAT.value is a float32, so NaN and +-inf are
encodable; SYSTEM_TIME.time_unix_usec is a uint64, so 2^63 is); RFC 8259 (JSON has no NaN or
Infinity), which the page's JSON.parse enforces: the tests parse with a ``parse_constant`` that
refuses them."""

from __future__ import annotations

import json
import math
import os
import socket
import time
import urllib.request

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from ground_station.dashboard import DashboardServer, state_json
from ground_station.monitor import Monitor
from ground_station.telemetry import LiveState


def _strict_loads(body: bytes):
    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(body, parse_constant=refuse)


def _wire(*msgs) -> list:
    """Pack and parse back (the real bytes a GCS would receive)."""
    enc = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    dec = mav.MAVLink(None)
    out = []
    for m in msgs:
        out.extend(dec.parse_buffer(m.pack(enc)) or [])
    return out


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 3.5, -1.0, 1e9])
def test_named_value_float_sats_used_not_a_count_is_dropped_and_counted(value):
    # GIVEN a picture that knows 7 satellites are used
    st = LiveState(None)
    for m in _wire(mav.MAVLink_named_value_float_message(0, b"SATS_USED", 7.0)):
        st.on_mavlink(m, 0.0)
    assert st.sats_used == 7
    # WHEN SATS_USED arrives as NaN / inf / a fraction / negative / absurd
    msgs = _wire(mav.MAVLink_named_value_float_message(10, b"SATS_USED", value))
    assert len(msgs) == 1
    st.on_mavlink(msgs[0], 0.1)
    # THEN nothing raised, the count in force stays, the value is counted as rejected
    assert st.sats_used == 7
    assert st.health()["rejected"] == {"NAMED_VALUE_FLOAT:SATS_USED": 1}
    assert _strict_loads(state_json(st.snapshot()))["sats_used"] == 7


def test_system_time_2_pow_63_is_dropped_and_counted_and_a_good_one_still_used():
    st = LiveState(None)
    # WHEN SYSTEM_TIME says 2^63 us (beyond what datetime holds)
    for m in _wire(mav.MAVLink_system_time_message(2**63, 1000)):
        st.on_mavlink(m, 0.0)
    # THEN no offset was learnt and the value is counted
    assert st.boot_to_gps_s is None
    assert st.health()["rejected"] == {"SYSTEM_TIME:time_unix_usec": 1}
    # AND a plausible one afterwards is used (2026-12-17 00:00:00 UTC, boot 1 s)
    for m in _wire(mav.MAVLink_system_time_message(1_797_465_600 * 10**6, 1000)):
        st.on_mavlink(m, 0.0)
    assert st.boot_to_gps_s is not None and math.isfinite(st.boot_to_gps_s)
    assert st.health()["handler_errors"] == {}


def test_an_exception_in_any_handler_is_counted_not_raised(monkeypatch, capsys):
    st = LiveState(None)

    def boom(m, now_s):
        raise ZeroDivisionError("handler bug")

    monkeypatch.setattr(st, "_m_attitude", boom)
    msgs = _wire(*[mav.MAVLink_attitude_message(k, 0.1, 0.2, 0.3, 0, 0, 0) for k in range(3)])
    for m in msgs:
        st.on_mavlink(m, 0.0)
    assert st.health()["handler_errors"] == {"ATTITUDE:ZeroDivisionError": 3}
    assert st.counts["ATTITUDE"] == 3
    # printed once per kind, not once per message
    assert capsys.readouterr().err.count("ATTITUDE not handled") == 1


def test_snapshot_with_non_finite_numbers_is_strict_json():
    st = LiveState(None)
    nan_est = mav.MAVLink_estimator_status_message(0, 0, math.nan, math.inf, 0.0, 0.0, math.nan,
                                                   -math.inf, 0.0, 0.0)
    for m in _wire(nan_est, mav.MAVLink_named_value_float_message(0, b"HPL", math.inf),
                   mav.MAVLink_named_value_float_message(0, b"DGPS_AGE", math.inf)):
        st.on_mavlink(m, 0.0)
    doc = _strict_loads(state_json(st.snapshot()))
    assert doc["est"]["vel_ratio"] is None and doc["est"]["pos_horiz_ratio"] is None
    assert doc["hpl_m"] is None and doc["dgps_age_s"] is None
    # numpy numbers and tuples too
    assert _strict_loads(state_json({"a": np.float64("nan"), "b": (1, np.float32(2.5)),
                                     "c": np.array([1.0, np.inf])})) == {
        "a": None, "b": [1, 2.5], "c": [1.0, None]}


def test_dashboard_serves_strict_json_over_http():
    snap = {"x": math.nan, "y": [math.inf, 1.0], "z": {"w": -math.inf}}
    server = DashboardServer(lambda: snap, 0).start()
    try:
        with urllib.request.urlopen(f"{server.url}state.json", timeout=5) as r:  # noqa: S310
            body = r.read()
    finally:
        server.stop()
    assert _strict_loads(body) == {"x": None, "y": [None, 1.0], "z": {"w": None}}


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_monitor_keeps_running_through_hostile_datagrams(tmp_path):
    # GIVEN a monitor on UDP and a sender
    port = _free_udp_port()
    mon = Monitor(LiveState(None), port, tmp_path / "telemetry.tlog")
    tx = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                    source_component=1)
    try:
        # WHEN NaN / inf satellite counts, a 2^63 UNIX time and then a good position arrive
        tx.mav.named_value_float_send(0, b"SATS_USED", math.nan)
        tx.mav.named_value_float_send(0, b"SATS_EXCL", math.inf)
        tx.mav.system_time_send(2**63, 0)
        tx.mav.global_position_int_send(1000, 365_000_000, -1_218_000_000, 50_000, 8_000,
                                        0, 0, 0, 0)
        deadline = time.monotonic() + 5.0
        while mon.link.received < 4:
            assert time.monotonic() < deadline, "monitor did not receive in time"
            mon.poll(0.05)
        # THEN every message was recorded in the tlog, the position is shown, the bad values
        # are in the report, and the dashboard JSON is strict
        rep = mon.report()
        assert rep["tlog_packets"] == 4
        assert mon.state.pos["lat_deg"] == pytest.approx(36.5, abs=1e-7)
        assert rep["values_rejected"] == {"NAMED_VALUE_FLOAT:SATS_USED": 1,
                                          "NAMED_VALUE_FLOAT:SATS_EXCL": 1,
                                          "SYSTEM_TIME:time_unix_usec": 1}
        assert rep["handler_errors"] == {}
        _strict_loads(state_json(mon.state.snapshot()))
    finally:
        mon.close()
        tx.close()
