"""MAVLink rates in sim time do not depend on how the bench clock interleaves with the CAN stream.

In fast mode the nav computer's bench clock while CAN is silent is the IMU's lockstep ack (Zenoh,
every 20 ms of sim time), and the order in which those acks and the CAN frames reach it is the
wall clock's (docs/faults.md 4.6: acks up to 0.45 s behind the frames sent after them).  GIVEN
one CAN stream with a 0.5 s link delay (the catalogue's ``delayed``: frames leave 0.5 s after
their sample time, FIFO) and the ack grid, fed to one ``NavComputer`` in the exact bench order,
with the acks late in seeded random bursts, or early, WHEN the GCS counts what it receives,
THEN every ordering gives the same GLOBAL_POSITION_INT / ESTIMATOR_STATUS slots, and all of them:
50 Hz / 5 Hz (``MavlinkOut`` defaults), since every 20 ms slot of the window holds a sample.
Before the fix a clock tick ahead of the delayed samples took every slot up to it."""

from __future__ import annotations

import math
import os

import numpy as np

os.environ.setdefault("MAVLINK20", "1")  # the listener speaks MAVLink 2 (pymavlink's switch)
from pymavlink import mavutil  # noqa: E402

from nav_computer.core import NavComputer  # noqa: E402
from nav_computer.live import LiveLoop  # noqa: E402
from nav_computer.output import TangentPlane  # noqa: E402
from tests.helpers.nav_wiresim import FakeEstimator, WireSim, play_into_loop, scenario  # noqa: E402
from tests.helpers.net import free_udp_port  # noqa: E402

DURATION_S = 8.0
DELAY_S = 0.5  # the catalogue's delayed default (tests/helpers/imu_catalogue_schedule.py)
FAULT = (3.0, 5.0)  # sim s: samples with their time in here leave DELAY_S late
ACK_PERIOD_S = 0.02  # the IMU node's ack period (emulators/imu_can/node.py)
WINDOW = (2.0, 7.5)  # counted: after the first fix (1 s epochs), fault and recovery inside
POS_HZ, EST_HZ = 50.0, 5.0  # MavlinkOut's GLOBAL_POSITION_INT / ESTIMATOR_STATUS rates


def _bench_stream(sc, delay_s: float = DELAY_S):
    """(bench s, order, wire, payload) of the wires as the link shim sends them: a frame
    of a sample inside FAULT at its sample time + DELAY_S, never before a frame sent before it
    (archytas/faults/can_link.py's FIFO); GNSS at its own time."""
    sim = WireSim(sc)
    out, fifo = [], -math.inf
    for t, wire, payload in sim.wires(DURATION_S):
        rel = t - sim.t0
        bench = rel
        if wire == "can":
            bench = max(rel + (delay_s if FAULT[0] <= rel < FAULT[1] else 0.0), fifo)
            fifo = bench
        out.append((bench, 0, wire, payload))
    return out


def _with_acks(stream, lag_s):
    """The stream with the ack of every ACK_PERIOD_S at bench time ``T + lag_s(T)`` (kept in
    order: an ack never overtakes the one before it), after the frames of the same bench time."""
    acks, prev = [], -math.inf
    for k in range(1, int(DURATION_S / ACK_PERIOD_S) + 1):
        t = k * ACK_PERIOD_S
        prev = max(prev, t + lag_s(t))
        acks.append((prev, 1, "ack", t))
    return sorted(stream + acks, key=lambda e: (e[0], e[1]))


def _run(tmp_path, events, live: bool = False) -> dict[str, list[int]]:
    """What a GCS receives when ``events`` reach one NavComputer: directly (``live`` False: each
    ack an ``on_clock``), or through a lockstep ``LiveLoop`` (``live``: queued in chunks of 0.1 s
    of bench time, so frames are pending when an ack is taken, then processed)."""
    sc = scenario()
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    nc = NavComputer(sc, "fake", tmp_path, estimator=FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef),
                     mavlink_endpoints=[f"udpout:127.0.0.1:{port}"], mavlink_allow_unsigned=True)
    got: dict[str, list[int]] = {"GLOBAL_POSITION_INT": [], "ESTIMATOR_STATUS": []}
    loop = LiveLoop(nc, object(), gnss_sources=("gps_receiver", "reference_station"))

    def drain(timeout: float) -> None:
        while (m := gcs.recv_match(blocking=timeout > 0, timeout=timeout or None)) is not None:
            if m.get_type() in got:  # ESTIMATOR_STATUS: time_usec (the same sim time)
                got[m.get_type()].append(getattr(m, "time_boot_ms", None)
                                         or round(m.time_usec / 1000))

    try:
        if live:
            play_into_loop(loop, events, on_chunk=lambda: drain(0.0))
            assert loop.hold["released_by_timeout"] == 0
        for i, (_, _, wire, payload) in enumerate(events if not live else ()):
            if wire == "can":
                nc.on_can(payload)
            elif wire == "ubx":
                nc.on_ubx(payload)
            elif wire == "rtcm":
                nc.on_rtcm(payload)
            else:
                nc.on_clock(nc.start_gps_s + payload)
            if i % 100 == 0:  # read as it goes: the socket buffer holds ~270 datagrams
                drain(0.0)
        drain(0.3)
        assert nc.mav is not None
        sent = dict(nc.mav.counts)
    finally:
        nc.close()
        gcs.close()
    for name, ms in got.items():  # nothing lost between the sockets: the count is the sender's
        assert len(ms) == sent[name], (name, len(ms), sent[name])
    return got


def _slots(ms: list[int], rate_hz: float) -> list[int]:
    lo, hi = WINDOW
    return sorted(math.floor(m / 1000.0 * rate_hz + 1e-6) for m in ms
                  if lo <= m / 1000.0 < hi)


def test_rates_in_a_delayed_window_do_not_depend_on_the_ack_interleaving(tmp_path):
    stream = _bench_stream(scenario())
    rng = np.random.default_rng(20261217)
    burst = {k: float(rng.uniform(0.0, 0.45)) for k in range(int(DURATION_S / 0.25) + 1)}
    orders = {
        "exact": lambda t: 0.0,
        # late in bursts: each 0.25 s block of acks up to 0.45 s behind (the diagnosis)
        "late": lambda t: burst[int(t / 0.25)],
        # early: before the frames of the last three samples (a reader thread behind)
        "early": lambda t: -0.015,
    }
    res = {}
    for name, lag in orders.items():
        d = tmp_path / name
        d.mkdir()
        got = _run(d, _with_acks(stream, lag))
        res[name] = (_slots(got["GLOBAL_POSITION_INT"], POS_HZ),
                     _slots(got["ESTIMATOR_STATUS"], EST_HZ))
    n = WINDOW[1] - WINDOW[0]
    for name, (pos, est) in res.items():
        # every slot once: no slot twice, none missing
        assert pos == list(range(round(WINDOW[0] * POS_HZ), round(WINDOW[1] * POS_HZ))), (
            name, len(pos), round(n * POS_HZ))
        assert est == list(range(round(WINDOW[0] * EST_HZ), round(WINDOW[1] * EST_HZ))), (
            name, len(est), round(n * EST_HZ))


SILENCE = (3.0, 4.0)  # sim s: no CAN frame (the catalogue's off / bus_off / intermittent)


def test_rates_in_a_can_silence_do_not_depend_on_ack_lateness_in_the_live_loop(tmp_path):
    """GIVEN 1 s without CAN frames, the acks arriving in the bench order or up to 0.45 s late
    (seeded bursts, as measured), WHEN they go through the lockstep LiveLoop, THEN the GCS gets
    the same slots: the frame after the silence waits for the IMU's ack of its time, so every ack
    of the silence ticks MAVLink first.  Reference count: every 20 ms slot of the window but the
    silence's first one (its ack is within 1.5 sample intervals of the last sample: not yet
    sparse, core.on_clock); every ESTIMATOR_STATUS slot (the next ack, 20 ms on, fills it)."""
    stream = [e for e in _bench_stream(scenario(), delay_s=0.0)
              if not (e[2] == "can" and SILENCE[0] <= e[0] < SILENCE[1])]
    rng = np.random.default_rng(20261218)
    burst = {k: float(rng.uniform(0.0, 0.45)) for k in range(int(DURATION_S / 0.25) + 1)}
    res = {}
    for name, lag in {"exact": lambda t: 0.0, "late": lambda t: burst[int(t / 0.25)]}.items():
        d = tmp_path / name
        d.mkdir()
        got = _run(d, _with_acks(stream, lag), live=True)
        res[name] = (_slots(got["GLOBAL_POSITION_INT"], POS_HZ),
                     _slots(got["ESTIMATOR_STATUS"], EST_HZ))
    first_silent = round(SILENCE[0] * POS_HZ)
    want_pos = [k for k in range(round(WINDOW[0] * POS_HZ), round(WINDOW[1] * POS_HZ))
                if k != first_silent]
    want_est = list(range(round(WINDOW[0] * EST_HZ), round(WINDOW[1] * EST_HZ)))
    for name, (pos, est) in res.items():
        assert pos == want_pos, (name, sorted(set(want_pos) - set(pos)), len(pos))
        assert est == want_est, (name, sorted(set(want_est) - set(est)))
