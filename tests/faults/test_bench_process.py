"""Bench-level process and Zenoh faults: the whole bench in fast mode
(``archytas.app.launcher.run``) on the approach (tactical IMU, EKF, seed 7), two runs with
non-overlapping fault windows; the run folder is read afterwards (helpers of
test_bench_faults.py: telemetry.tlog from the ground station, nav_<est>.csv vs truth.csv).

Run P (processes): the nav computer SIGKILLed and restarted (warm start from the wires alone),
then the IMU emulator, then the rover receiver, each restarted by the launcher.
Run Z (Zenoh): the router killed and restarted, then a partition of the nav computer, of the
rover receiver and of the reference station.

Fast mode and outages: the flight node waits for every lockstep node's ack, so a dead process
or a dead router stalls the bench's clock instead of letting sim time run on.  A restarted
emulator stays silent until ``down_until_sim_s`` = its last ack + ``restart_after_s`` (the
launcher's resume rule), so the nav computer sees the outage in sim time as in realtime.

Bounds (docs/faults.md section 4: loss of a wire flagged <= 1 s, restarted nav computer valid within
a
stated time) and from the nav computer's own detection rules (GNSS lost = no rover epoch for
1.5 epoch intervals, DGPS stale = corrections older than nav.dgps_max_age_s); the measured
figures are printed (``-s``) for docs/faults.md section 4.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from archytas.app.launcher import run
from archytas.contracts.clock import LOCKSTEP_WINDOW_S
from archytas.scenario import Fault
from nav_computer.watchdog import GNSS_LOST_EPOCHS
from tests.helpers.bench_faults import ABS, GPS, GYRO, Tlog, _errors, _record, _scenario

pytestmark = [pytest.mark.integration, pytest.mark.bench]

GNSS_INTERVAL_S = 1.0  # scenarios/approach.toml gnss.rate_hz = 1
# nav_computer.watchdog: lost after GNSS_LOST_EPOCHS intervals without an epoch, judged on the GNSS
# sources' lockstep clock, which may lag the IMU's by up to the lockstep window
GNSS_LOST_AFTER_S = GNSS_LOST_EPOCHS * GNSS_INTERVAL_S + LOCKSTEP_WINDOW_S


def _pf(run_dir: Path, rep: dict) -> list[dict]:
    return (rep.get("process_faults")
            or json.loads((run_dir / "report.json").read_text())["process_faults"])


def _kill(pf: list[dict], target: str) -> tuple[dict, dict]:
    k = next(x for x in pf if x.get("target") == target and "killed_at_sim_s" in x)
    r = next(x for x in pf if x.get("target") == target and "restarted_at_sim_s" in x)
    return k, r


def _tlog(path: Path) -> Tlog:
    """Tlog whose untimed messages (STATUSTEXT, SYS_STATUS) are never dated before a timed
    message that precedes them: the nav computer's status burst on a wire change carries
    SYSTEM_TIME of the last 1 Hz slot, older than the GLOBAL_POSITION_INT before it, and the
    Tlog's "next timed message" rule would date a text before the event (seen: IMU regained at
    40.94 s dated 40.0 s).  Lower bound = the newest time_boot_ms seen before the message."""
    tl = Tlog(path)
    newest = -math.inf
    fixed = []
    for t, m in tl.msgs:
        if getattr(m, "time_boot_ms", None) is not None:
            newest = max(newest, m.time_boot_ms / 1000.0)
            fixed.append((t, m))
        else:
            fixed.append((max(t, newest), m))
    tl.msgs = fixed
    return tl


def _max_gap_s(tl: Tlog, t0: float, t1: float) -> float:
    """Longest interval (sim s) without a GLOBAL_POSITION_INT in [t0, t1]."""
    ts = sorted({m.time_boot_ms / 1000.0 for _, m in tl.of("GLOBAL_POSITION_INT")
                 if t0 <= m.time_boot_ms / 1000.0 <= t1})
    return max(np.diff([t0, *ts, t1]))


def _rawx_sim_times(run_dir: Path, rep: dict) -> list[float]:
    """Sim times of the rover's RXM-RAWX epochs as recorded on the wire (rover.ubx)."""
    from pyubx2 import UBXReader

    week = rep.get("start_gps_week")
    tow0 = rep.get("start_gps_tow_s")
    if week is None or tow0 is None:
        top = json.loads((run_dir / "report.json").read_text())
        week, tow0 = top["start_gps_week"], top["start_gps_tow_s"]
    out = []
    with open(run_dir / "rover.ubx", "rb") as f:
        for _raw, m in UBXReader(f, protfilter=2):
            if m is not None and m.identity == "RXM-RAWX":
                out.append(round((m.week - week) * 604800.0 + m.rcvTow - tow0, 3))
    return out


def _nav(run_dir: Path) -> dict:
    return json.loads((run_dir / "reports" / "nav_computer.json").read_text())


# ------------------------------------------------------------------------------ run P: processes

NAV_KILL_T = 20.0
IMU_KILL_T = 40.0
IMU_DOWN_S = 1.0
GPS_KILL_T = 52.0
GPS_DOWN_S = 3.0
P_DURATION = 66.0


@pytest.fixture(scope="module")
def process_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bench-process")
    path = _scenario(tmp, "process-faults", P_DURATION, [
        Fault("nav_computer", "process_kill", NAV_KILL_T, 0.0, {"restart_after_s": 1.0}),
        Fault("imu_can", "process_kill", IMU_KILL_T, 0.0, {"restart_after_s": IMU_DOWN_S}),
        Fault("gps_receiver", "process_kill", GPS_KILL_T, 0.0, {"restart_after_s": GPS_DOWN_S}),
    ])
    run_dir = tmp / "run"
    rep = run(str(path), run_dir, progress=False)
    return run_dir, rep, _tlog(run_dir / "telemetry.tlog")


def test_nav_killed_and_restarted_reconverges(process_run):
    """GIVEN the nav computer SIGKILLed mid-approach and restarted 1 s (wall) later, THEN the bench
    resumes (the launcher hands the new process the resume ack) and the new process warm-starts
    from the wires alone: ephemerides come with the station's next 1005/1019 (every 10 s), then
    two snapshot fixes; stated bound: valid navigation within 15 s of the kill."""
    run_dir, rep, tl = process_run
    killed, restarted = _kill(_pf(run_dir, rep), "nav_computer")
    nav = _nav(run_dir)
    assert nav["restart"] == 1 and nav["reproducible_by_replay"] is False
    assert any("restarted" in r for r in nav["not_reproducible_because"])
    t_kill = killed["killed_at_sim_s"]
    t, err, s3, _ = _errors(run_dir)
    assert np.all(np.diff(t) > 0)  # one table (no second header), times increasing
    after = t > t_kill
    assert after.any()
    t_valid = float(t[after][0])  # first row of the new process (rows are written once initialised)
    w = (t >= t_valid) & (t < IMU_KILL_T)
    assert np.all(err[w] <= s3[w] + 1.0) and float(err[w].max()) <= 10.0
    t_fix = tl.first("ESTIMATOR_STATUS", lambda m: m.flags & ABS, t_valid)
    assert t_fix is not None and t_fix - t_kill <= 15.0
    # MAVLink from the new process at its rates once it is valid (50 Hz, 10 % for the socket)
    assert tl.rate_hz("GLOBAL_POSITION_INT", t_fix + 1.0, IMU_KILL_T) >= 45.0
    _record("nav_computer process_kill", valid_after_kill_s=round(t_valid - t_kill, 2),
            mavlink_abs_fix_after_kill_s=round(t_fix - t_kill, 2),
            resume_ack_sim_s=killed.get("resume_ack_sim_s"),
            restarted_at_sim_s=restarted["restarted_at_sim_s"])


def test_imu_emulator_killed_flagged_within_1s_and_recovers(process_run):
    """GIVEN the IMU emulator killed and restarted (silent for IMU_DOWN_S of sim time after its
    last ack), THEN the bench does not stall, the nav computer flags IMU lost within 1 s of the
    last sample (sim), MAVLink keeps its position rate on the IMU's ack clock, and IMU regained
    is flagged within 1 s of the emulator's return."""
    run_dir, rep, tl = process_run
    killed, _ = _kill(_pf(run_dir, rep), "imu_can")
    t_last = killed["last_ack_sim_s"]
    back = killed["down_until_sim_s"]
    assert back == pytest.approx(t_last + IMU_DOWN_S, abs=1e-3)
    t_text = tl.first_text("IMU lost", t_last)
    t_health = tl.first("SYS_STATUS", lambda m: not m.onboard_control_sensors_health & GYRO, t_last)
    assert t_text is not None and t_health is not None, tl.texts()
    alert = max(t_text, t_health) - t_last
    assert alert <= 1.0
    # MAVLink on the IMU's ack clock while CAN is silent; the restarted emulator skips its dead
    # truth at once, so its acks and its first frames arrive together and the nav computer does
    # not use an ack as its clock while CAN frames are pending (LiveLoop.can_pending): stated
    # bound, no output gap beyond the lockstep window (0.5 s) in sim time
    gap = _max_gap_s(tl, t_last - 0.5, back + 1.0)
    assert gap <= 0.5 + 0.02
    # regained with the emulator's first sample at ``back`` (ms rounding of time_boot_ms: search
    # from the lost flag, there is no other IMU fault in this run)
    t_back = tl.first_text("IMU regained", t_text)
    t_h2 = tl.first("SYS_STATUS", lambda m: m.onboard_control_sensors_health & GYRO, t_text)
    assert t_back is not None and t_h2 is not None and max(t_back, t_h2) - back <= 1.0
    t, err, s3, _ = _errors(run_dir)
    w = (t >= t_last) & (t < back + 5.0)
    assert np.all(err[w] <= s3[w] + 1.0)
    imu = json.loads((run_dir / "reports" / "imu_can.json").read_text())
    assert imu["restart"]["truth_skipped"] > 0  # the restarted emulator was silent, then sent
    _record("imu_can process_kill", alert_after_last_sample_s=round(alert, 2),
            mavlink_max_gap_s=round(gap, 3),
            mavlink_rate_hz_while_lost=round(tl.rate_hz("GLOBAL_POSITION_INT", t_text, back), 1),
            recover_after_return_s=round(max(t_back, t_h2) - back, 2), down_sim_s=IMU_DOWN_S)


def test_rover_emulator_killed_gnss_lost_flagged_and_recovers(process_run):
    """GIVEN the rover receiver killed and restarted (silent for GPS_DOWN_S of sim time), THEN
    GNSS lost is flagged 0.5 epoch interval after the first missing epoch (<= 1 s; so at most
    1.5 intervals after the last epoch), the nav computer coasts inside its 3 sigma, and GNSS is
    regained within 2 epochs of the receiver's return (a restarted receiver: new lock, new
    clock).

    The last epoch is read from the recorded wire (rover.ubx): the receiver may publish the
    epoch at its last ack's next step and be killed before acking it (seen: last ack 51.95 s,
    epoch 52.0 s on the wire, GNSS lost at 53.34 s = 52.0 + 1.3 intervals + IMU step)."""
    run_dir, rep, tl = process_run
    killed, _ = _kill(_pf(run_dir, rep), "gps_receiver")
    t_ack = killed["last_ack_sim_s"]
    back = killed["down_until_sim_s"]
    epochs = _rawx_sim_times(run_dir, rep)
    t_last = max(t for t in epochs if t <= t_ack + GNSS_INTERVAL_S)
    assert t_last >= t_ack - GNSS_INTERVAL_S  # the receiver published up to its kill
    assert not any(t_last < t < back for t in epochs)  # silent while dead
    first_missing = t_last + GNSS_INTERVAL_S
    t_lost = tl.first_text("GNSS lost", t_last)
    t_health = tl.first("SYS_STATUS", lambda m: not m.onboard_control_sensors_health & GPS, t_last)
    assert t_lost is not None and t_health is not None, tl.texts()
    alert = max(t_lost, t_health)
    assert alert - first_missing <= 1.0
    assert alert - t_last <= GNSS_LOST_AFTER_S + 0.1  # + 0.1: IMU sample and tlog resolution
    t_back = tl.first_text("GNSS regained", t_lost)
    t_h2 = tl.first("SYS_STATUS", lambda m: m.onboard_control_sensors_health & GPS, t_lost)
    assert t_back is not None and t_h2 is not None, tl.texts()
    assert max(t_back, t_h2) - back <= 2.0 * GNSS_INTERVAL_S + 0.5
    # MAVLink keeps its rate through the outage; at the receiver's return (a fresh receiver
    # clock: the nav computer's clock-reset path, seen "GNSS clock jump 8245 m") the position
    # output was seen to pause 0.66 s of sim time: stated bound 1 s, measured gap recorded
    gap = _max_gap_s(tl, t_last, back + 3.0)
    assert gap <= 1.0
    assert tl.rate_hz("GLOBAL_POSITION_INT", t_last, back) >= 45.0
    t, err, s3, _ = _errors(run_dir)
    w = (t >= t_last) & (t < P_DURATION)
    assert np.all(err[w] <= s3[w] + 1.0)
    _record(
        "gps_receiver process_kill",
        alert_after_first_missing_epoch_s=round(alert - first_missing, 2),
        alert_after_last_epoch_s=round(alert - t_last, 2),
        recover_after_return_s=round(max(t_back, t_h2) - back, 2),
        down_sim_s=GPS_DOWN_S,
        mavlink_max_gap_s=round(gap, 3),
        max_h_err_m=round(float(err[w].max()), 2),
    )


# ------------------------------------------------------------------------------ run Z: Zenoh

ROUTER_T, ROUTER_DOWN_S = 8.0, 2.0
ROVER_PART_T, ROVER_PART_D = 15.9, 4.0
BASE_PART_T, BASE_PART_D = 22.9, 23.0  # longer than nav.dgps_max_age_s (20 s): DGPS stale
NAV_PART_T, NAV_PART_D = 52.9, 23.0  # late: the EKF's biases have converged (coasting 23 s)
Z_DURATION = 82.0


@pytest.fixture(scope="module")
def zenoh_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bench-zenoh")
    path = _scenario(tmp, "zenoh-faults", Z_DURATION, [
        Fault("zenoh", "router_restart", ROUTER_T, 0.0, {"down_s": ROUTER_DOWN_S}),
        Fault("zenoh", "partition", NAV_PART_T, NAV_PART_D, {"node": "nav_computer"}),
        Fault("zenoh", "partition", ROVER_PART_T, ROVER_PART_D, {"node": "gps_receiver"}),
        Fault("zenoh", "partition", BASE_PART_T, BASE_PART_D, {"node": "reference_station"}),
    ])
    run_dir = tmp / "run"
    rep = run(str(path), run_dir, progress=False)
    return run_dir, rep, _tlog(run_dir / "telemetry.tlog")


def test_router_restart_bench_resumes_and_mavlink_continues(zenoh_run):
    """GIVEN the Zenoh router SIGKILLed and restarted ROUTER_DOWN_S (wall) later, THEN every client
    reconnects by itself (its subscribers and publishers re-declared), the acks lost meanwhile
    are repeated (LockstepClient heartbeat) and the bench finishes: no node crashed, the nav
    computer's MAVLink (UDP, not Zenoh) keeps its rate across the restart in sim time, and
    whatever wire the nav computer flagged lost (samples in flight died with the router) is
    regained within 2 s."""
    run_dir, rep, tl = zenoh_run
    pf = _pf(run_dir, rep)
    k = next(x for x in pf if x.get("target") == "router" and "killed_at_sim_s" in x)
    assert k.get("resumed_after_kill_wall_s") is not None, pf  # the clock moved again
    t_kill = k["killed_at_sim_s"]
    assert tl.rate_hz("GLOBAL_POSITION_INT", t_kill - 2.0, t_kill + 3.0) >= 45.0
    nav = _nav(run_dir)
    assert nav["nav_rows"] > 0
    lost = [(t, x) for t, x in tl.texts() if t_kill - 1.0 <= t < ROVER_PART_T and "lost" in x]
    for t, _x in lost:
        assert tl.first_text("regained", t) is not None and tl.first_text("regained", t) - t <= 2.0
    t, err, s3, _ = _errors(run_dir)
    w = (t >= t_kill - 1.0) & (t < ROVER_PART_T)
    assert np.all(err[w] <= s3[w] + 1.0)
    _record("router_restart", down_wall_s=ROUTER_DOWN_S,
            resumed_after_kill_wall_s=k["resumed_after_kill_wall_s"],
            sim_flags=[x for _, x in lost] or "none")


def test_nav_partition_gnss_lost_coasts_dgps_stale_and_recovers(zenoh_run):
    """GIVEN the nav computer partitioned (UBX and RTCM dropped, acks flowing) for 23 s, THEN GNSS
    lost within 1 s (the cut is 0.1 s before an epoch: flagged 0.5 interval after the first
    missing one), coasting within 3 sigma, DGPS stale once the last correction is older than
    nav.dgps_max_age_s (+ 1 s), and after the partition GNSS and DGPS regained within 2 epochs."""
    run_dir, _, tl = zenoh_run
    t_lost = tl.first_text("GNSS lost", NAV_PART_T)
    t_health = tl.first("SYS_STATUS",
                        lambda m: not m.onboard_control_sensors_health & GPS, NAV_PART_T)
    t_abs = tl.first("ESTIMATOR_STATUS", lambda m: not m.flags & ABS, NAV_PART_T)
    assert None not in (t_lost, t_health, t_abs), tl.texts()
    alert = max(t_lost, t_health, t_abs) - NAV_PART_T
    assert alert <= 1.0
    max_age = json.loads((run_dir / "report.json").read_text()).get("dgps_max_age_s", 20.0)
    t_stale = tl.first_text("DGPS corrections stale", NAV_PART_T)
    last_corr = math.floor(NAV_PART_T)  # the last base epoch before the cut
    assert t_stale is not None and t_stale - (last_corr + max_age) <= 1.0
    end = NAV_PART_T + NAV_PART_D
    t_back = tl.first_text("GNSS regained", end)
    t_fresh = tl.first_text("DGPS corrections fresh", end)
    assert t_back is not None and t_fresh is not None, tl.texts()
    recover = max(t_back, t_fresh) - end
    assert recover <= 2.0 * GNSS_INTERVAL_S + 0.5
    t, err, s3, flags = _errors(run_dir)
    # the estimator's own coasting flag follows its fix timeout (seen 2.5 s after the last fix)
    w = (t >= NAV_PART_T + 3.0) & (t < end)
    assert w.any() and all("coasting" in f for f in np.array(flags, dtype=object)[w])
    assert np.all(err[w] <= s3[w] + 1.0)
    dropped = _nav(run_dir)["partition_dropped"]  # rover / base items dropped by measurement time
    assert dropped.get("rover", 0) > 0 and dropped.get("base", 0) > 0, dropped
    _record("partition nav_computer 23 s", gnss_lost_alert_s=round(alert, 2),
            dgps_stale_after_age_limit_s=round(t_stale - last_corr - max_age, 2),
            recover_s=round(recover, 2), max_h_err_m=round(float(err[w].max()), 2))


def test_rover_partition_wire_lost_flagged_and_recovers(zenoh_run):
    """GIVEN the rover receiver partitioned (its UBX not published) for 4 s, THEN GNSS lost within
    1 s of the cut and regained within 2 epochs of its end."""
    run_dir, _, tl = zenoh_run
    t_lost = tl.first_text("GNSS lost", ROVER_PART_T)
    t_health = tl.first("SYS_STATUS", lambda m: not m.onboard_control_sensors_health & GPS,
                        ROVER_PART_T)
    assert t_lost is not None and t_health is not None, tl.texts()
    alert = max(t_lost, t_health) - ROVER_PART_T
    assert alert <= 1.0
    end = ROVER_PART_T + ROVER_PART_D
    t_back = tl.first_text("GNSS regained", end)
    assert t_back is not None and t_back - end <= 2.0 * GNSS_INTERVAL_S + 0.5
    rover = json.loads((run_dir / "reports" / "gps_receiver.json").read_text())
    assert rover["link"]["dropped_partition"] >= 4 * 4  # >= 4 epochs x (RAWX, CLOCK, SAT, PVT)
    _record("partition gps_receiver 4 s", alert_s=round(alert, 2), recover_s=round(t_back - end, 2))


def test_station_partition_dgps_stale_flagged_and_recovers(zenoh_run):
    """GIVEN the reference station partitioned (its RTCM not published) for 23 s, THEN DGPS
    stale once the last correction is older than nav.dgps_max_age_s (+ 1 s), standalone, and
    DGPS regained within 2 epochs of the end."""
    run_dir, _, tl = zenoh_run
    max_age = json.loads((run_dir / "report.json").read_text()).get("dgps_max_age_s", 20.0)
    last_corr = math.floor(BASE_PART_T)
    t_stale = tl.first_text("DGPS corrections stale", BASE_PART_T)
    t_mode = tl.first_text("DGPS lost", BASE_PART_T)
    assert t_stale is not None and t_mode is not None, tl.texts()
    assert t_stale - (last_corr + max_age) <= 1.0
    end = BASE_PART_T + BASE_PART_D
    t_fresh = tl.first_text("DGPS corrections fresh", end)
    t_dgps = tl.first_text("DGPS regained", end)
    assert t_fresh is not None and t_dgps is not None
    recover = max(t_fresh, t_dgps) - end
    assert recover <= 2.0 * GNSS_INTERVAL_S + 1.0
    t, err, s3, _ = _errors(run_dir)
    w = (t >= BASE_PART_T) & (t < end + 3.0)
    assert np.all(err[w] <= s3[w] + 1.0)
    base = json.loads((run_dir / "reports" / "reference_station.json").read_text())
    assert base["link"]["dropped_partition"] >= BASE_PART_D - 1
    _record("partition reference_station 23 s",
            stale_after_age_limit_s=round(t_stale - last_corr - max_age, 2),
            recover_s=round(recover, 2))
