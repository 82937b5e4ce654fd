"""The IMU's lockstep acks carry how many IMU frames it has sent (``contracts.clock.Ack.frames``),
and the lockstep ``LiveLoop`` applies an ack only once that many frames have arrived.

Why: at host load ~12 (two campaign workers) 3 of 20 nominal ``approach`` runs said "IMU lost"
for a moment with every frame received (bench/results/accuracy.md, session 8: seeds 9, 12, 20;
``lost_samples`` 0, 364,007 of 364,007 frames): the nav computer took an IMU ack 0.2 s of bench
time ahead of frames that were not yet readable on its socket, and the ack is its clock.

GIVEN a steady 200 Hz IMU stream and its acks every 20 ms, a stretch of frames held back (in the
kernel, as measured) until after the ack of the stretch's end, WHEN the stream reaches a lockstep
LiveLoop, THEN with the acks' counts there is no IMU event at all and every frame is taken; the
same stream with acks that carry no count (the old wire) says "IMU lost" (the failure measured).
Frames that never arrive (a kernel drop) hold the acks only until FRAMES_WAIT_WALL_S passes
without a frame, then are counted ``frames_unseen``, exactly as many as were dropped.
"""

from __future__ import annotations

import pytest

from archytas.contracts.clock import Ack
from nav_computer import live
from nav_computer.watchdog import IMU_LOST_AFTER_S
from tests.helpers.nav_wiresim import WireSim, lockstep_fake_loop, play_into_loop

ACK_PERIOD_S = 0.02  # the IMU node's ack period (emulators/imu_can/node.py)
HELD_FROM_S, HELD_TO_S = 1.2, 1.5  # sim s: frames of these samples wait in "the kernel"
DURATION_S = 2.5


def _run(tmp_path, *, counts: bool, drop: bool = False, wall_stamped: int = 0):
    """The IMU events and the loop's merge counters; ``drop``: the held frames never arrive;
    ``wall_stamped``: that many first frames carry a wall-clock stamp (SocketCAN's kernel stamp
    before the first IMU_TIME, ``BenchSocketcanBus``)."""
    sc, nc, loop = lockstep_fake_loop(tmp_path)
    sim = WireSim(sc)
    stream, sent, held = [], 0, []
    next_ack = ACK_PERIOD_S
    for t, wire, payload in sim.wires(DURATION_S):
        rel = t - sim.t0
        while next_ack <= rel - 1e-9:  # the IMU acks after the frames up to its ack
            stream.append((next_ack, 1, "ack", (next_ack, sent) if counts else next_ack))
            next_ack += ACK_PERIOD_S
        if wire != "can":
            stream.append((rel, 0, wire, payload))
            continue
        sent += 1
        if sent <= wall_stamped:
            payload.timestamp = 1.7e9 + rel  # Unix time: ~10 years off GPS seconds
        if HELD_FROM_S <= rel < HELD_TO_S:
            held.append(payload)
            continue
        if held and rel >= HELD_TO_S:  # the backlog drained after the ack of HELD_TO_S
            if not drop:
                stream.extend((rel, 0, "can", m) for m in held)
            n_held, held = len(held), []
        stream.append((rel, 0, wire, payload))
    try:
        play_into_loop(loop, stream)
        events = [(round(e["gps_s"] - sim.t0, 3), e["text"]) for e in nc.events
                  if "IMU" in e["text"]]
        samples = nc.imu_drv.samples
    finally:
        nc.close()
    return events, dict(loop.hold), samples, n_held


def test_acks_with_frame_counts_wait_for_frames_behind_them(tmp_path, monkeypatch):
    monkeypatch.setattr(live, "FRAMES_WAIT_WALL_S", 3600.0)  # never gives up in this test
    events, hold, samples, n_held = _run(tmp_path, counts=True)
    assert events == []
    assert hold.get("waits_for_frames", 0) >= 1 and hold.get("frames_unseen", 0) == 0, hold
    # every sample taken, the 0.3 s held among them (7 frames a sample, imu_can.dbc)
    assert samples == round(DURATION_S * 200)
    assert n_held % 7 == 0 and 59 <= n_held // 7 <= 60, n_held


def test_a_wall_clock_stamp_before_the_first_imu_time_does_not_end_the_waits(tmp_path,
                                                                             monkeypatch):
    """Frames stamped off the bench clock (the kernel's Unix-time stamp of the frames before the
    first IMU_TIME on SocketCAN) are counted but never taken for "a frame after the ack"."""
    monkeypatch.setattr(live, "FRAMES_WAIT_WALL_S", 3600.0)
    events, hold, _, _ = _run(tmp_path, counts=True, wall_stamped=3)
    assert events == [] and hold.get("frames_unseen", 0) == 0, (events, hold)


def test_acks_without_counts_overtake_the_frames_imu_lost(tmp_path):
    """The old wire (no count): the ack of 1.5 s applied before the held frames: the watchdog's
    clock 0.3 s past the newest sample, more than IMU_LOST_AFTER_S."""
    events, _, _, _ = _run(tmp_path, counts=False)
    assert events and events[0][1] == "IMU lost: no CAN samples", events
    assert HELD_FROM_S + IMU_LOST_AFTER_S < events[0][0] <= HELD_TO_S + ACK_PERIOD_S, events


def test_frames_that_never_arrive_counted_unseen_and_the_acks_go_on(tmp_path, monkeypatch):
    """A drop (the frames never come): the wait ends when a frame stamped after the waiting ack
    arrives (not on the wall clock: FRAMES_WAIT_WALL_S out of reach here), every dropped frame
    counted once, and the 0.3 s gap is a real outage for the watchdog ("IMU lost", then "IMU
    regained")."""
    monkeypatch.setattr(live, "FRAMES_WAIT_WALL_S", 3600.0)
    events, hold, _, n_held = _run(tmp_path, counts=True, drop=True)
    assert hold.get("frames_unseen") == n_held, hold
    assert [text for _, text in events] == ["IMU lost: no CAN samples", "IMU regained"], events
    assert events[1][0] == pytest.approx(HELD_TO_S, abs=1e-6), events


def test_ack_frames_on_the_wire():
    """The count is an optional JSON field: acks without it (every node but the IMU) decode as
    before; a count that is not a non-negative integer is refused (the callers count it)."""
    a = Ack("imu_can", 1.25, 8757)
    assert Ack.decode(a.encode()) == a
    assert Ack.decode(b'{"node": "gps_receiver", "sim_time_s": 3.0}') == Ack("gps_receiver", 3.0)
    assert b"frames" not in Ack("recorder", 2.0).encode()
    for bad in (b'-1', b'1.5', b'true', b'"7"'):
        with pytest.raises(ValueError):
            Ack.decode(b'{"node": "imu_can", "sim_time_s": 1.0, "frames": ' + bad + b"}")
