"""PARAM_SET of an estimator parameter reaches the estimator: GATE_SIGMA set over MAVLink
changes the gate of the following fusions.  Reference: the innovation test ratio's definition
(nu^2 / (gate^2 S), estimators/checks/raim.py), read back from the innovation records."""

from __future__ import annotations

import csv
import math
import os

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav2

from nav_computer.core import NavComputer
from tests.helpers.nav_wiresim import WireSim, feed, scenario
from tests.helpers.net import free_udp_port


@pytest.mark.parametrize("estimator", ["ekf", "complementary"])
def test_gate_sigma_over_mavlink_changes_gating(tmp_path, estimator):
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    sc = scenario()
    sim = WireSim(sc, code_noise_m=0.5, noise_seed=3)  # innovations of ~0.5 m
    nc = NavComputer(sc, estimator, tmp_path, mavlink_endpoints=[f"udpout:127.0.0.1:{port}"],
                     mavlink_allow_unsigned=True)  # the explicit opt-out: no key in this test
    ev = sim.wires(14.0, imu_rate_hz=100.0)
    t_set = sim.t0 + 8.5
    # GIVEN 8.5 s of flight with the default 5-sigma gate
    feed(nc, [e for e in ev if e[0] <= t_set])
    while gcs.recv_match(blocking=True, timeout=0.2) is not None:
        pass  # the GCS has heard the autopilot
    # WHEN the GCS sets GATE_SIGMA = 0.05
    gcs.mav.param_set_send(1, 1, b"GATE_SIGMA", 0.05, mav2.MAV_PARAM_TYPE_REAL32)
    reply = None
    for _ in range(100):
        nc.mav.poll()
        reply = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.05)
        if reply is not None and reply.param_id == "GATE_SIGMA":
            break
    assert reply is not None and reply.param_value == pytest.approx(0.05)
    assert nc.estimator.cfg.gate_sigma == pytest.approx(0.05)
    feed(nc, [e for e in ev if e[0] > t_set])
    nc.finish()
    nc.close()
    gcs.close()
    # THEN the innovations before used gate 5 and were fused; after, gate 0.05
    with open(nc.files.innov_path, newline="") as f:
        rows = list(csv.DictReader(f))
    before = [r for r in rows if float(r["gps_s"]) <= t_set]
    after = [r for r in rows if float(r["gps_s"]) > t_set + 0.6]  # epochs fused at the horizon

    def gate(r):
        nu, s = float(r["innovation"]), float(r["innovation_variance"])
        ratio = float(r["test_ratio"])
        return math.sqrt(nu * nu / (ratio * s))

    assert len(before) > 20 and len(after) >= 8  # (rejected twice: excluded, no record)
    # (the CSV keeps the innovation to 0.1 mm: gates read back from |nu| >= 1 cm, to 1 %)
    big_b = [gate(r) for r in before if abs(float(r["innovation"])) >= 0.01]
    big_a = [gate(r) for r in after if abs(float(r["innovation"])) >= 0.01]
    assert len(big_b) >= 5 and len(big_a) >= 5
    assert big_b == pytest.approx([5.0] * len(big_b), rel=1e-2)
    assert big_a == pytest.approx([0.05] * len(big_a), rel=1e-2)
    # and the outcome follows the gate: nothing rejected before; after, measurements that the
    # 5-sigma gate would have fused (ratio x (0.05 / 5)^2 <= 1) are rejected
    assert not any(r["rejected"] == "1" for r in before)
    newly = [r for r in after if r["rejected"] == "1" and float(r["test_ratio"]) * 1e-4 <= 1.0]
    assert len(newly) >= 3
    assert all((r["rejected"] == "1") == (float(r["test_ratio"]) > 1.0) for r in after)
    assert nc.report()["param_changes"][0][1:] == ["GATE_SIGMA", pytest.approx(0.05)]
