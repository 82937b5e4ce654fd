"""Nav computer fault handling without the bench: MAV_CMD_INJECT_FAILURE from a GCS
(two pymavlink connections on 127.0.0.1), MAVLink 2 signing (unsigned / wrongly signed commands
refused and counted), the wire watchdog flags on MAVLink, the restart's CSV append.
References: MAVLink common.xml (MAV_CMD_INJECT_FAILURE = 420, FAILURE_UNIT/TYPE, MAV_RESULT,
SYS_STATUS / ESTIMATOR_STATUS bits), archytas.contracts.faults (the mapping) (wire
timeouts: no CAN > 0.2 s, no rover epoch > 1.5 intervals)."""

from __future__ import annotations

import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav2  # noqa: E402

from archytas.contracts.faults import decode_command  # noqa: E402
from archytas.mavlink_security import mavlink2_connection, passphrase_to_key  # noqa: E402
from nav_computer.core import NavComputer  # noqa: E402
from nav_computer.mavlink_out import NavStatus, estimator_flags  # noqa: E402
from nav_computer.output import NAV_COLUMNS, NavOutputFiles, TangentPlane  # noqa: E402
from nav_computer.watchdog import GNSS_LOST_EPOCHS  # noqa: E402
from tests.helpers.nav_wiresim import FakeEstimator, WireSim, feed, scenario  # noqa: E402
from tests.helpers.net import free_udp_port  # noqa: E402


def _nc(tmp_path, port, key=None, sink=None):
    sc = scenario()
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    fe = FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef)
    # without a key the explicit unsigned opt-out; fault injection enabled (SYS_FAILURE_EN)
    nc = NavComputer(sc, "fake", tmp_path, estimator=fe, signing_key=key, fault_sink=sink,
                     mavlink_endpoints=[f"udpout:127.0.0.1:{port}"],
                     mavlink_allow_unsigned=key is None)
    nc.params.set("SYS_FAILURE_EN", 1.0)
    return sc, nc


def _exchange(nc, gcs, send, want: str, timeout_s: float = 3.0):
    """Send from the GCS, let the nav computer poll, return the first ``want`` reply (or None)."""
    send()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        nc.mav.poll()
        m = gcs.recv_match(type=want, blocking=True, timeout=0.05)
        if m is not None:
            return m
    return None


@pytest.fixture()
def gcs_pair(tmp_path):
    port = free_udp_port()
    gcs = mavlink2_connection(f"udpin:127.0.0.1:{port}", 255, 190)
    made = []

    def make(key=None, sink=None):
        sc, nc = _nc(tmp_path, port, key, sink)
        made.append(nc)
        # the nav computer speaks first (HEARTBEAT) so the GCS's udpin knows where to answer
        feed(nc, WireSim(sc).wires(1.2))
        assert gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3) is not None
        return nc

    yield make, gcs
    for nc in made:
        nc.close()
    gcs.close()


def test_inject_failure_accepted_forwarded_and_acked(gcs_pair):
    make, gcs = gcs_pair
    sent: list[bytes] = []
    nc = make(sink=sent.append)
    # GIVEN a GCS; WHEN it sends INJECT_FAILURE(GPS, OFF, instance 1)
    ack = _exchange(nc, gcs, lambda: gcs.mav.command_long_send(
        1, 1, mav2.MAV_CMD_INJECT_FAILURE, 0, mav2.FAILURE_UNIT_SENSOR_GPS, mav2.FAILURE_TYPE_OFF,
        1, 0, 0, 0, 0), "COMMAND_ACK")
    # THEN COMMAND_ACK(420, ACCEPTED) and the fault command on FAULT_CMD: gps_receiver off, now
    assert ack is not None and ack.command == 420 and ack.result == mav2.MAV_RESULT_ACCEPTED
    assert len(sent) == 1
    cmd = decode_command(sent[0])
    assert cmd.action == "inject" and cmd.fault.target == "gps_receiver" and cmd.fault.kind == "off"
    assert cmd.fault.start_s == pytest.approx(1.2, abs=0.01)  # the nav computer's sim time
    # AND an unsupported unit (baro) -> UNSUPPORTED, a missing instance -> DENIED, nothing sent
    ack = _exchange(nc, gcs, lambda: gcs.mav.command_long_send(
        1, 1, 420, 0, mav2.FAILURE_UNIT_SENSOR_BARO, 1, 0, 0, 0, 0, 0), "COMMAND_ACK")
    assert ack.result == mav2.MAV_RESULT_UNSUPPORTED
    ack = _exchange(nc, gcs, lambda: gcs.mav.command_long_send(
        1, 1, 420, 0, mav2.FAILURE_UNIT_SENSOR_GPS, 1, 7, 0, 0, 0, 0), "COMMAND_ACK")
    assert ack.result == mav2.MAV_RESULT_DENIED
    # AND another command is UNSUPPORTED (only fault injection is handled)
    ack = _exchange(nc, gcs, lambda: gcs.mav.command_long_send(
        1, 1, mav2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0), "COMMAND_ACK")
    assert ack.result == mav2.MAV_RESULT_UNSUPPORTED
    assert len(sent) == 1
    rep = nc.report()
    assert rep["fault_commands"]["result_0"] == 1 and rep["mavlink_auth"]["signing"] is False


def test_signing_denies_unsigned_and_wrongly_signed_commands(gcs_pair):
    make, gcs = gcs_pair
    key = passphrase_to_key("archytas-test")
    sent: list[bytes] = []
    nc = make(key=key, sink=sent.append)
    # GIVEN signing on; WHEN an unsigned INJECT_FAILURE and an unsigned PARAM_SET arrive
    pid = nc.params.ids()[0]
    before = nc.params.get(pid)
    def inj():
        return (gcs.mav.command_long_send(1, 1, 420, 0, mav2.FAILURE_UNIT_SENSOR_GPS,
                                                 mav2.FAILURE_TYPE_OFF, 1, 0, 0, 0, 0))
    # THEN each is answered COMMAND_ACK DENIED (MAVLink common.xml: MAV_RESULT_DENIED) and not run
    ack = _exchange(nc, gcs, inj, "COMMAND_ACK")
    assert ack is not None and ack.result == mav2.MAV_RESULT_DENIED
    gcs.mav.param_set_send(1, 1, pid.encode(), before + 1.0, mav2.MAV_PARAM_TYPE_REAL32)
    # AND a command signed with the wrong key
    # (answered DENIED too, but signed with the real key the rogue cannot verify: counted here)
    gcs.setup_signing(passphrase_to_key("not-the-key"), sign_outgoing=True)
    acks_before = nc.mav.counts.get("COMMAND_ACK", 0)
    _exchange(nc, gcs, inj, "COMMAND_ACK", timeout_s=0.5)
    assert nc.mav.counts.get("COMMAND_ACK", 0) == acks_before + 1
    # THEN nothing was done, each refusal counted by reason
    assert nc.params.get(pid) == before and sent == []
    refused = nc.report()["mavlink_auth"]["refused"]
    assert refused.get("unsigned:COMMAND_LONG") == 1 and refused.get("unsigned:PARAM_SET") == 1
    assert refused.get("bad_signature:COMMAND_LONG") == 1
    # AND with the right key the command is accepted, and the answer is signed
    gcs.setup_signing(key, sign_outgoing=True)
    ack = _exchange(nc, gcs, inj, "COMMAND_ACK")
    assert ack is not None and ack.result == mav2.MAV_RESULT_ACCEPTED and ack.get_signed()
    assert len(sent) == 1


def test_wire_watchdog_flags_imu_and_gnss_loss_and_clears(tmp_path):
    sc, nc = _nc(tmp_path, free_udp_port())
    sim = WireSim(sc)
    ev = sim.wires(4.0)
    feed(nc, ev)
    assert not nc.status().imu_lost and nc.status().gps_healthy
    t_last = nc.horizon.newest_imu_s
    # GIVEN the CAN stream stops; WHEN the bench clock moves 0.19 s then 0.21 s on
    nc.on_clock(t_last + 0.19)
    assert not nc.status().imu_lost  # 0.2 s bound
    nc.on_clock(t_last + 0.21)
    st = nc.status()
    assert st.imu_lost
    assert [e["text"] for e in nc.events][-1] == "IMU lost: no CAN samples"
    assert estimator_flags(st) & mav2.ESTIMATOR_ACCEL_ERROR
    assert not estimator_flags(st) & mav2.ESTIMATOR_ATTITUDE
    # AND the rover's last epoch at 4 s: GNSS lost after GNSS_LOST_EPOCHS (1.3) intervals
    # (1 Hz: 5.3 s)
    nc.on_clock(sim.t0 + 4.0 + GNSS_LOST_EPOCHS - 0.05)
    assert not nc.status().gnss_lost
    nc.on_clock(sim.t0 + 4.0 + GNSS_LOST_EPOCHS + 0.05)
    assert nc.status().gnss_lost and not nc.status().gps_healthy
    # WHEN the wires come back, THEN both flags clear with a STATUSTEXT each
    feed(nc, [e for e in WireSim(sc).wires(8.0) if e[0] > sim.t0 + 6.0])
    st = nc.status()
    assert not st.imu_lost and not st.gnss_lost
    texts = [e["text"] for e in nc.events]
    assert "IMU regained" in texts and "GNSS rover epochs regained" in texts
    nc.close()


def test_estimator_flags_per_state():
    ok = NavStatus("dgps", True, True, True)
    f = estimator_flags(ok)
    assert f & mav2.ESTIMATOR_POS_HORIZ_ABS and f & mav2.ESTIMATOR_PRED_POS_HORIZ_REL
    assert not f & (mav2.ESTIMATOR_GPS_GLITCH | mav2.ESTIMATOR_ACCEL_ERROR)
    coast = estimator_flags(NavStatus("coasting", True, False, True))
    assert coast & mav2.ESTIMATOR_PRED_POS_HORIZ_REL and not coast & mav2.ESTIMATOR_POS_HORIZ_ABS
    assert estimator_flags(NavStatus("dgps", True, True, True,
                                     sat_excluded=True)) & mav2.ESTIMATOR_GPS_GLITCH
    lost = estimator_flags(NavStatus("dgps", True, True, True, gnss_lost=True))
    assert not lost & mav2.ESTIMATOR_POS_HORIZ_ABS


def test_restart_appends_after_dropping_a_cut_line(tmp_path):
    sc = scenario()
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    f = NavOutputFiles(tmp_path, "ekf", pl)
    f.close()
    path = tmp_path / "nav_ekf.csv"
    # GIVEN a file the killed process left with a last line cut mid-write
    path.write_text(",".join(NAV_COLUMNS) + "\n1.0,2.0,3\n4.0,5.0")
    # WHEN the restarted process opens it (append)
    g = NavOutputFiles(tmp_path, "ekf", pl, append=True)
    g._nav.write("9.0\n")
    g.close()
    # THEN one header, the complete rows kept, the cut one gone, the new row after
    assert path.read_text().splitlines() == [",".join(NAV_COLUMNS), "1.0,2.0,3", "9.0"]
    _ = mavutil  # (the GCS side of the other tests)


def test_a_full_disk_stops_the_rows_not_the_navigation(tmp_path):
    """A write that fails with ENOSPC (a full disk) is reported by file and reason, the rows stop
    there, and navigation goes on (the MAVLink output does not depend on the files).  Reference:
    errno ENOSPC, "No space left on device" (POSIX)."""
    import errno

    sc = scenario()
    nc = NavComputer(sc, "ekf", tmp_path / "out")
    sim = WireSim(sc)
    ev = sim.wires(6.0)
    feed(nc, ev[: len(ev) // 2])
    rows_before = nc.files.nav_rows
    assert rows_before > 0

    class FullDisk:
        closed = False

        def write(self, _text=None):
            raise OSError(errno.ENOSPC, "No space left on device")

        flush = write

        def close(self):
            self.closed = True

    # WHEN the disk fills up half way
    nc.files._nav = FullDisk()
    feed(nc, ev[len(ev) // 2:])
    nc.finish()
    rep = nc.report()
    nc.close()
    # THEN the report names the file and the reason, no row was counted after it, and the
    # estimator kept fusing epochs
    assert rep["write_error"] is not None and rep["write_error"].startswith("nav_ekf.csv")
    assert "ENOSPC" in rep["write_error"] or "No space" in rep["write_error"]
    assert rep["nav_rows"] == rows_before
    assert rep["fusions"]["gnss_epochs_fused"] >= 5


def test_an_item_that_raises_is_counted_not_fatal(tmp_path):
    """The live loop drops an item whose processing raises, counts it by wire and exception, and
    goes on with the next (the launcher aborts a run whose node dies)."""
    from nav_computer.live import LiveLoop

    sc = scenario()
    nc = NavComputer(sc, "ekf", tmp_path / "out")

    class NoBus:
        def recv(self, timeout=None):
            return None

    loop = LiveLoop(nc, NoBus())

    def broken(chunk, sent_after_s=None):
        raise ZeroDivisionError("a decoder bug")

    nc.on_ubx = broken
    ev = WireSim(sc).wires(2.0)
    # GIVEN a UBX item that makes the node raise, then the CAN samples
    loop.enqueue("ubx", b"\xb5\x62")
    for _, wire, payload in ev:
        if wire == "can":
            loop.enqueue("can", payload)
    # WHEN the loop processes them all
    samples = sum(loop.step(timeout=0.0) is not None for _ in range(loop.q.qsize()))
    # THEN the bad item is counted and every IMU sample after it was still processed
    assert loop.item_errors == {"ubx:ZeroDivisionError": 1}
    assert samples == 400
    nc.close()
