"""A CAN delay is either held in full or refused when the fault is validated: never a silent
loss.  References: the IMU wire (contracts.imu_can: 7 frames per sample) and its decoder (a
sample is decoded only when all 7 frames arrive in order); the shim's capacity CAN_MAX_HOLD_S at
the scenario's fastest IMU rate (400 Hz)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from archytas.contracts.faults import CAN_MAX_DELAY_S, FaultError, validate_fault
from archytas.contracts.imu_can import (
    FRAMES_PER_SAMPLE,
    ImuCanDecoder,
    ImuWireSample,
    encode_sample,
)
from archytas.faults import FaultBoard, rng_for
from archytas.faults.can_link import MAX_HELD, FaultyCanSender
from archytas.scenario import Fault, load_scenario


class _Bus:
    def __init__(self):
        self.frames = []

    def send(self, msg):
        self.frames.append(msg)


def _run(faults, seconds, rate_hz, max_held=None):
    sc = replace(load_scenario("half-doublet"), faults=tuple(faults), seed=3)
    board = FaultBoard("imu_can", sc)
    bus = _Bus()
    kw = {} if max_held is None else {"max_held": max_held}
    s = FaultyCanSender(bus, board, rng_for(sc, "imu_can", "can_link"), **kw)
    t0 = sc.time.start_gps.seconds
    n = int(round(seconds * rate_hz))
    for k in range(n):
        t = k / rate_hz
        sample = ImuWireSample(t0 + t, (0.1, -0.2, -9.8), (0.01, 0.0, -0.01), 0.0, 0.0, 1.0)
        for m in encode_sample(sample, k):
            s.send(m, t)
    s.flush()
    d = ImuCanDecoder()
    decoded = sum(1 for m in bus.frames if d.feed(m) is not None)
    return s, n, decoded


def test_a_5_s_can_delay_loses_no_sample():
    # GIVEN the review's case: 200 Hz, a 5 s delay on the bus from 1 s for 5 s, 8 s of samples
    s, n, decoded = _run([Fault("can_bus", "delayed", 1.0, 5.0, {"delay_s": 5.0})], 8.0, 200)
    # THEN every one of the 1600 samples is decoded (before: 1184), none dropped by the hold
    assert n == 1600 and decoded == n
    assert s.stats["dropped_hold_full"] == 0 and s.stats["delayed"] > 4096


def test_the_largest_accepted_delay_plus_jitter_at_400_hz_fits():
    faults = [Fault("can_bus", "delayed", 0.5, 12.0, {"delay_s": CAN_MAX_DELAY_S}),
              Fault("can_bus", "jitter", 0.5, 12.0, {"max_delay_s": CAN_MAX_DELAY_S})]
    for f in faults:  # both pass validation
        validate_fault(f.target, f.type, f.start_s, f.duration_s, f.params)
    s, n, _ = _run(faults, 13.0, 400)
    assert s.stats["dropped_hold_full"] == 0
    assert s.stats["sent"] == n * FRAMES_PER_SAMPLE  # jitter reorders, nothing is lost
    assert MAX_HELD >= (2 * CAN_MAX_DELAY_S) * 400 * FRAMES_PER_SAMPLE


@pytest.mark.parametrize(("target", "kind", "params"), [
    ("can_bus", "delayed", {"delay_s": CAN_MAX_DELAY_S + 0.5}),
    ("imu_can", "delayed", {"delay_s": 60.0}),
])
def test_a_can_delay_beyond_what_the_link_holds_is_refused_at_validation(target, kind, params):
    with pytest.raises(FaultError, match=r"delay_s = .* is above 10 s for target .*holds"):
        validate_fault(target, kind, 1.0, 1.0, params)


def test_other_links_keep_their_long_delays():
    f = validate_fault("gps_receiver", "delayed", 1.0, 1.0, {"delay_s": 60.0})
    assert f.params["delay_s"] == 60.0


def test_stacked_delays_beyond_the_hold_are_counted_and_said(capsys):
    s, n, decoded = _run([Fault("can_bus", "delayed", 0.0, 2.0, {"delay_s": 1.0})], 2.0, 200,
                         max_held=700)
    assert s.stats["dropped_hold_full"] > 0 and decoded < n
    assert capsys.readouterr().err.count("700 frames held") == 1
