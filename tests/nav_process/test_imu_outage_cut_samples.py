"""A CAN outage that begins and ends inside a sample: the nav computer's wire watchdog says "IMU
lost" once and "IMU regained" at the first whole sample after, never at a sample made of the
frames of two.

The IMU's rolling counter has 4 bits (16 samples, 80 ms at 200 Hz).  GIVEN the link down from
inside sample 2.0 s (its IMU_TIME and ``cut_in - 1`` more frames through) to inside the sample
D later (its first ``cut_out`` frames refused), D a whole number of counter periods or one sample
short of one (the counter after the outage equal to the cut sample's, or one behind it), and the
IMU's lockstep ack every 20 ms of sim (the nav computer's clock while CAN is silent), WHEN the
frames reach one NavComputer, THEN its IMU events are exactly "IMU lost" within one ack period
after its 0.2 s watchdog and "IMU regained" at the first whole sample after the outage, and the
estimator is fed no sample out of time.  Before the fix (``ImuCanDecoder.drop_partial`` on "IMU
lost", and a later IMU_TIME of the same counter starting its own sample) these outages decoded a
sample with the
cut sample's time and the later sample's data: "IMU regained" 0.4 s back in time, then "IMU late"
(found analysing the vcan0 link-flap test, docs/socketcan.md).

Through the lockstep ``LiveLoop``, with the frames stamped as the SocketCAN bus stamps them (the
newest IMU_TIME received: the frames after the outage but before the next IMU_TIME carry the cut
sample's time, so they are not held for an ack) and the acks up to 0.3 s late, that sample
cleared the flag before the outage's acks were applied, and they raised it again: "IMU lost"
twice in one outage (the unexplained double flag of the 3.25 s outage, docs/socketcan.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from archytas.bus.can_bus import SampleClock
from nav_computer.core import NavComputer
from nav_computer.output import TangentPlane
from nav_computer.watchdog import IMU_LOST_AFTER_S
from tests.helpers.nav_wiresim import (
    FakeEstimator,
    WireSim,
    lockstep_fake_loop,
    play_into_loop,
    scenario,
)

RATE_HZ = 200
ACK_PERIOD_S = 0.02  # the IMU node's ack period (emulators/imu_can/node.py)
DOWN_S = 2.0  # sim s: the sample the link goes down in


def _imu_events(tmp_path, outage_samples: int, cut_in: int, cut_out: int):
    sc = scenario()
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    nc = NavComputer(sc, "fake", tmp_path, estimator=FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef),
                     mavlink_endpoints=[], mavlink_allow_unsigned=True)
    sim = WireSim(sc)
    k_down, k_up = round(DOWN_S * RATE_HZ), round(DOWN_S * RATE_HZ) + outage_samples
    frame_of: dict[int, int] = {}
    fed_times = []
    next_ack = ACK_PERIOD_S
    try:
        for t, wire, payload in sim.wires(DOWN_S + outage_samples / RATE_HZ + 0.3):
            rel = t - sim.t0
            while next_ack <= rel - 1e-9:  # the IMU acks after the frames up to its ack
                nc.on_clock(sim.t0 + next_ack)
                next_ack += ACK_PERIOD_S
            if wire == "can":
                k = round(rel * RATE_HZ)
                i = frame_of[k] = frame_of.get(k, -1) + 1
                if (k_down, cut_in) <= (k, i) < (k_up, cut_out):
                    continue  # refused by the link
                s = nc.on_can(payload)
                if s is not None:
                    fed_times.append(round(s.t_s - sim.t0, 3))
            elif wire == "ubx":
                nc.on_ubx(payload)
            else:
                nc.on_rtcm(payload)
        return ([(round(e["gps_s"] - sim.t0, 3), e["text"]) for e in nc.events
                 if "IMU" in e["text"]], fed_times)
    finally:
        nc.close()


@pytest.mark.parametrize(("outage_samples", "cut_in", "cut_out"), [
    (80, 3, 0),  # 5 counter periods: the later IMU_TIME meets the cut sample's three frames
    (80, 1, 1),  # ... its IMU_TIME refused: frames 1-6 would complete the cut sample
    (95, 1, 1),  # one short: the behind-counter path, then the counter of the cut sample
    (95, 4, 2),
])
def test_outage_inside_samples_lost_once_regained_at_the_first_whole_sample(
        tmp_path, outage_samples, cut_in, cut_out):
    events, fed = _imu_events(tmp_path, outage_samples, cut_in, cut_out)
    last = round(DOWN_S - 1 / RATE_HZ, 3)  # the cut sample is incomplete: the one before
    first = round(DOWN_S + (outage_samples + (1 if cut_out else 0)) / RATE_HZ, 3)  # whole
    assert [text for _, text in events] == ["IMU lost: no CAN samples", "IMU regained"], events
    assert IMU_LOST_AFTER_S < events[0][0] - last <= IMU_LOST_AFTER_S + ACK_PERIOD_S, events
    assert events[1][0] == pytest.approx(first, abs=1e-6), events
    assert fed == sorted(fed) and last in fed and first in fed
    assert not [t for t in fed if last < t < first], fed  # nothing decoded inside the outage


def test_outage_inside_samples_through_the_live_loop_flags_lost_once(tmp_path):
    """An outage of 40 counter periods (cut after IMU_TIME and before it) through the lockstep
    LiveLoop, the IMU's acks late by up to 0.3 s in seeded draws (the bench's Zenoh-vs-CAN
    order), the frames stamped with the newest IMU_TIME received (``SampleClock``, as
    ``BenchSocketcanBus`` does): one "IMU lost", one "IMU regained" at the first whole sample."""
    sc, nc, loop = lockstep_fake_loop(tmp_path)
    sim = WireSim(sc)
    outage = 640  # 3.2 s: 40 counter periods (the long outage of the failed CI run)
    k_down, k_up = round(DOWN_S * RATE_HZ), round(DOWN_S * RATE_HZ) + outage
    duration = DOWN_S + outage / RATE_HZ + 0.5
    frame_of: dict[int, int] = {}
    clock = SampleClock()
    stream = []
    for t, wire, payload in sim.wires(duration):
        rel = t - sim.t0
        if wire == "can":
            k = round(rel * RATE_HZ)
            i = frame_of[k] = frame_of.get(k, -1) + 1
            if (k_down, 1) <= (k, i) < (k_up, 1):
                continue
            payload.timestamp = clock.update(payload)  # the receiving bus's stamp
        stream.append((rel, 0, wire, payload))
    rng = np.random.default_rng(20261219)
    prev = -1.0
    for k in range(1, int(duration / ACK_PERIOD_S) + 1):  # in order, each up to 0.3 s late
        prev = max(prev, k * ACK_PERIOD_S + float(rng.uniform(0.0, 0.3)))
        stream.append((prev, 1, "ack", k * ACK_PERIOD_S))
    stream.sort(key=lambda e: (e[0], e[1]))
    try:
        play_into_loop(loop, stream)  # taken in chunks of 0.1 s of bench time
        events = [(round(e["gps_s"] - sim.t0, 3), e["text"]) for e in nc.events
                  if "IMU" in e["text"]]
    finally:
        nc.close()
    first = round(DOWN_S + (outage + 1) / RATE_HZ, 3)
    assert [text for _, text in events] == ["IMU lost: no CAN samples", "IMU regained"], events
    assert events[1][0] == pytest.approx(first, abs=1e-6), events
    assert loop.hold["released_by_timeout"] == 0
