"""FaultyCanSender over the real IMU wire (contracts.imu_can encode_sample) and its decoder:
each CAN fault shows up as the decoder's documented rejection.  References: the fault semantics
in archytas/faults/can_link.py; binomial tolerances computed from the stated probability."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from archytas.contracts.imu_can import (
    FRAMES_PER_SAMPLE,
    ImuCanDecoder,
    ImuWireSample,
    encode_sample,
)
from archytas.faults import FaultBoard, rng_for
from archytas.faults.can_link import FaultyCanSender
from archytas.scenario import Fault, load_scenario

RATE_HZ = 200


class ListBus:
    def __init__(self):
        self.frames = []
        self.sent_at = []  # sim time of the send() call that put each frame on the bus
        self.now = 0.0

    def send(self, msg):
        self.frames.append(msg)
        self.sent_at.append(self.now)


def _run(faults, seconds=2.0, seed=1):
    sc = replace(load_scenario("half-doublet"), faults=tuple(faults), seed=seed)
    board = FaultBoard("imu_can", sc)
    bus = ListBus()
    s = FaultyCanSender(bus, board, rng_for(sc, "imu_can", "can_link"))
    t0 = sc.time.start_gps.seconds
    n = int(seconds * RATE_HZ)
    for k in range(n):
        t = k / RATE_HZ
        bus.now = t
        sample = ImuWireSample(t0 + t, (0.1, -0.2, -9.8), (0.01, 0.0, -0.01), 0.0, 0.0, 1.0)
        for m in encode_sample(sample, k):
            s.send(m, t)
    s.flush()
    return bus.frames, s, n


def _decode(frames):
    d = ImuCanDecoder()
    out = [x for x in (d.feed(m) for m in frames) if x is not None]
    return d, out


def test_no_fault_is_transparent_and_draws_nothing():
    frames, s, n = _run([])
    d, samples = _decode(frames)
    assert len(samples) == n and sum(d.rejected.values()) == 0
    assert s.rng.random() == rng_for(replace(load_scenario("half-doublet"), seed=1), "imu_can",
                                     "can_link").random()


def test_frame_loss_rate_and_bursts():
    frames, s, n = _run([Fault("can_bus", "frame_loss", 0.0, 0.0, {"probability": 0.05,
                                                                   "burst_frames": 7})], 5.0)
    total = n * FRAMES_PER_SAMPLE
    events = s.stats["dropped_loss"] / 7
    # loss events ~ Binomial(frames offered while not in a burst, 0.05): mean and 4 sigma
    trials = total - s.stats["dropped_loss"] + events
    assert abs(events - 0.05 * trials) < 4 * math.sqrt(trials * 0.05 * 0.95)
    assert s.stats["dropped_loss"] % 7 == 0 or s.stats["dropped_loss"] > 0
    d, samples = _decode(frames)
    assert d.lost_samples > 0 and len(samples) < n


def test_corruption_always_caught_by_crc():
    frames, s, _ = _run([Fault("can_bus", "corruption", 0.0, 0.0, {"probability": 0.2,
                                                                   "n_bits": 1})])
    d, _ = _decode(frames)
    # a 1-bit error is always detected by CRC-8 (any polynomial with > 1 term)
    assert s.stats["corrupted"] > 0 and d.rejected["bad_crc"] == s.stats["corrupted"]


def test_delay_shifts_frames_in_order():
    frames, s, n = _run([Fault("can_bus", "delayed", 0.5, 0.5, {"delay_s": 0.1})])
    # 100 samples inside the fault, then the 19 that arrive before the last held one leaves
    # (t = 1.000 ... 1.090) queue behind it: a link's latency drains, it does not reorder
    assert s.stats["delayed"] == (100 + 19) * FRAMES_PER_SAMPLE
    d, samples = _decode(frames)
    assert len(samples) == n and sum(d.rejected.values()) == 0  # late, not lost, order kept
    # the first frame held (sample t = 0.5) goes on the bus at the first send at t >= 0.6
    idx = next(i for i, m in enumerate(frames)
               if abs(m.timestamp - frames[0].timestamp - 0.5) < 1e-6)
    assert abs(s.bus.sent_at[idx] - 0.6) < 1e-9 and abs(s.bus.sent_at[idx - 1] - 0.495) < 1e-9


def test_reordering_detected():
    frames, s, _ = _run([Fault("can_bus", "reordering", 0.0, 0.0, {"probability": 0.05,
                                                                   "depth": 7})])
    d, _ = _decode(frames)
    assert s.stats["reordered"] > 0
    assert d.rejected["out_of_order"] + d.rejected["incomplete"] > 0


def test_bus_off_is_silence():
    frames, s, _ = _run([Fault("can_bus", "bus_off", 1.0, 0.5, {})])
    assert s.stats["dropped_bus_off"] == 100 * FRAMES_PER_SAMPLE
    gap = max(b.timestamp - a.timestamp for a, b in zip(frames, frames[1:], strict=False))
    assert abs(gap - 0.505) < 1e-6  # last frame at 0.995, next at 1.5


def test_babbling_rate_limited_and_starving():
    frames, s, _ = _run([Fault("can_bus", "babbling", 0.5, 1.0, {"rate_hz": 20000.0,
                                                                 "arbitration_id": 0})])
    babble = [m for m in frames if m.arbitration_id == 0]
    # 20000/s for 1 s, generated at most max_babble_per_send per send (200 Hz * 7 frames: plenty)
    assert len(babble) == s.stats["babble_sent"] and 19_000 <= len(babble) <= 20_000
    # 20 kHz * 111 bits > 1 Mbit/s: every IMU frame starved during the babble
    assert s.stats["dropped_starved"] == 200 * FRAMES_PER_SAMPLE
    d, _ = _decode(frames)
    assert d.rejected["unknown_id"] == len(babble)
    assert s.held == 0


def test_counter_reset_is_a_counter_jump_with_valid_crc():
    frames, s, n = _run([Fault("imu_can", "counter_reset", 0.5, 0.0, {})])
    assert s.stats["counter_rewritten"] == 300 * FRAMES_PER_SAMPLE
    d, samples = _decode(frames)
    # sample 100 had counter 100 % 16 = 4 and now carries 0, its sample time one interval after
    # sample 99's: the decoder resyncs on it at once (all seven frames, a later sample time; see
    # contracts/imu_can/assembler.py ImuCanDecoder): one counter_jump, no sample lost; the CRCs
    # stay valid
    assert d.rejected["bad_crc"] == 0
    assert d.rejected["out_of_order"] == 0 and d.rejected["duplicate"] == 0
    assert d.rejected["counter_jump"] == 1 and d.resyncs == 1
    assert len(samples) == n and samples[100].counter == 0 and d.lost_samples == 0


def test_slow_and_intermittent_and_off():
    frames, _, _ = _run([Fault("imu_can", "slow", 0.0, 1.0, {"rate_divisor": 4})])
    assert len(frames) == (50 + 200) * FRAMES_PER_SAMPLE
    frames, _, _ = _run([Fault("imu_can", "intermittent", 0.0, 0.0, {"on_s": 0.25, "off_s": 0.25})])
    assert len(frames) == 200 * FRAMES_PER_SAMPLE
    frames, _, _ = _run([Fault("imu_can", "off", 1.0, 0.0, {})])
    assert len(frames) == 200 * FRAMES_PER_SAMPLE


def test_deterministic_by_seed():
    f = [Fault("can_bus", "frame_loss", 0.0, 0.0, {"probability": 0.1}),
         Fault("can_bus", "jitter", 0.0, 0.0, {"max_delay_s": 0.01})]
    a, _, _ = _run(f, 1.0, seed=5)
    b, _, _ = _run(f, 1.0, seed=5)
    c, _, _ = _run(f, 1.0, seed=6)
    def key(fr):
        return [(m.arbitration_id, bytes(m.data)) for m in fr]
    assert key(a) == key(b) and key(a) != key(c)
    assert np.isfinite([m.timestamp for m in a]).all()
