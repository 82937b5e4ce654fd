"""telemetry.tlog stamped in simulated time (ground_station/tlog_clock.py), so a replay plays at
the flight's speed.  References: the nav computer's own SYSTEM_TIME (``time_unix_usec`` from the
GPS time of its newest IMU sample, minus leap seconds: an independent conversion of the same
sim clock) must equal the tlog stamp of its packet within 1 ms; pymavlink reads the stamps back
(``_timestamp``)."""

from __future__ import annotations

import threading
import time

import pytest
from pymavlink import mavutil

from ground_station.monitor import Monitor
from ground_station.telemetry import LiveState
from ground_station.tlog_clock import SimTimeStamper

mav = mavutil.mavlink


def test_stamper_rules():
    s = SimTimeStamper(1_000_000.0)
    hb = mav.MAVLink_heartbeat_message(1, 0, 0, 0, 4, 3)
    att = lambda ms: mav.MAVLink_attitude_message(ms, 0, 0, 0, 0, 0, 0)  # noqa: E731
    assert s.unix_s(hb) == 1_000_000.0  # before any timed packet: the scenario start
    assert s.unix_s(att(2500)) == pytest.approx(1_000_002.5, abs=1e-9)
    assert s.unix_s(hb) == pytest.approx(1_000_002.5, abs=1e-9)  # untimed: the newest stamp
    assert s.unix_s(att(2300)) == pytest.approx(1_000_002.5, abs=1e-9)  # never backwards
    assert s.unix_s(att(3000)) == pytest.approx(1_000_003.0, abs=1e-9)
    assert (s.timed, s.held) == (3, 1)


@pytest.mark.integration
def test_replayed_nav_computer_tlog_in_sim_time(tmp_path):
    from archytas.app.launcher import free_port
    from nav_computer.replay import replay
    from tests.helpers.nav_wiresim import WireSim, record_run_folder, scenario

    # GIVEN a run folder of 6 s of wires (the approach's 2026 date: the simulator's RXM-RAWX
    # says 18 leap seconds, which the nav computer's SYSTEM_TIME uses), and the ground station's
    # monitor with sim-time stamps
    sc = scenario("approach")
    run = tmp_path / "run"
    record_run_folder(run, WireSim(sc).wires(6.0), sc)
    port = free_port(2)
    tlog = tmp_path / "telemetry.tlog"
    epoch = sc.time.start_utc.timestamp()
    mon = Monitor(LiveState(None), port, tlog, sim_epoch_unix_s=epoch)
    stop = threading.Event()
    th = threading.Thread(target=mon.run, args=(stop,), daemon=True)
    th.start()
    # WHEN the nav computer replays them as fast as it can, sending MAVLink to the monitor
    t0 = time.monotonic()
    nc = replay(run, "ekf", tmp_path / "out", mavlink=[f"udpout:127.0.0.1:{port}"])
    nc.close()
    wall_s = time.monotonic() - t0
    time.sleep(0.5)
    stop.set()
    th.join(5)
    mon.close()
    # THEN the tlog reads back with stamps that are the packets' simulated UTC
    rd = mavutil.mavlink_connection(str(tlog))
    msgs = []
    while (m := rd.recv_match()) is not None:
        msgs.append(m)
    st = [m for m in msgs if m.get_type() == "SYSTEM_TIME"]
    assert len(st) >= 3
    for m in st:
        assert m._timestamp == pytest.approx(m.time_unix_usec / 1e6, abs=1e-3)
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps)
    span = stamps[-1] - stamps[0]
    assert 4.0 < span < 6.5  # the flight's 6 s, not the replay's wall time
    assert epoch <= stamps[0] < epoch + 1.0
    assert mon.report()["tlog_stamps"] == "sim time"
    print(f"replay wall {wall_s:.2f} s for a tlog span of {span:.2f} s")
