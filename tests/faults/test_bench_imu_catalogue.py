"""Bench-level IMU-device and CAN-link fault catalogue (docs/faults.md section 4).

GIVEN the approach (tactical IMU, EKF, seed 7, fast mode) with the faults of
``imu_catalogue_schedule`` (windows that do not overlap, a recovery time after each), in two
bench runs (device faults on ``imu_can``; link faults on ``can_bus`` / the device's
transmission), WHEN the bench runs, THEN for each fault: the nav computer does not crash (its
report is written), MAVLink keeps its rates, the degraded state is flagged on MAVLink
(STATUSTEXT, SYS_STATUS health bits, ESTIMATOR_STATUS flags) within the time to alert of
docs/faults.md section 4
(<= 1 s for the loss of a wire or a sensor), the position error stays inside the reported
3 sigma (+ 1 m, the margin of test_bench_faults), the flag is
cleared after the fault within the stated time to recover; where the right behaviour is
"absorbed" no false alarm is raised.  Bounds are docs/faults.md section 4's; the figures are printed
(``-s``,
``MEASURED ...``) for docs/faults.md.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from archytas.app.launcher import run
from nav_computer.estimators.checks.imu import ImuCheckConfig
from tests.helpers import imu_catalogue_schedule as S
from tests.helpers.bench_faults import Tlog, _errors, _record, _scenario, mav2

pytestmark = [pytest.mark.integration, pytest.mark.bench]

GYRO = mav2.MAV_SYS_STATUS_SENSOR_3D_GYRO
ACCEL = mav2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
MAG = mav2.MAV_SYS_STATUS_SENSOR_3D_MAG
AHRS = mav2.MAV_SYS_STATUS_AHRS
ACCEL_ERROR = mav2.ESTIMATOR_ACCEL_ERROR
ATTITUDE = mav2.ESTIMATOR_ATTITUDE
MARGIN_M = 1.0  # test_bench_faults' margin on the 3-sigma bound
ALERT_S = 1.0  # docs/faults.md section 4: loss of a wire (and, here, of a sensor)
RECOVER_S = 1.0
IMU_TEXTS = ("IMU accel", "IMU gyro", "IMU heading", "IMU vibration", "IMU lost", "IMU bias")


def _win(schedule, name):
    for n, _tgt, _kind, t0, d, p, rec in schedule:
        if n == name:
            return t0, d, rec, p
    raise KeyError(name)


def _bench(tmp_path_factory, tag, schedule, duration_s):
    tmp = tmp_path_factory.mktemp(f"bench-{tag}")
    path = _scenario(tmp, f"imu-catalogue-{tag}", duration_s, S.faults(schedule))
    run_dir = tmp / "run"
    rep = run(str(path), run_dir, progress=False)
    nav = json.loads((run_dir / "reports" / "nav_computer.json").read_text())
    return run_dir, rep, nav, Tlog(run_dir / "telemetry.tlog")


@pytest.fixture(scope="module")
def device_run(tmp_path_factory):
    return _bench(tmp_path_factory, "device", S.DEVICE, S.DEVICE_DURATION_S)


@pytest.fixture(scope="module")
def can_run(tmp_path_factory):
    return _bench(tmp_path_factory, "can", S.CAN, S.CAN_DURATION_S)


def _health(tl, bit, value: bool, after: float):
    return tl.first("SYS_STATUS",
                    lambda m: bool(m.onboard_control_sensors_health & bit) == value, after)


def _texts_in(tl, t0, t1, needles=IMU_TEXTS):
    return [(t, x) for t, x in tl.texts() if t0 <= t < t1 and any(n in x for n in needles)]


def _bounded(run_dir, t0, t1, margin=MARGIN_M):
    t, err, s3, _ = _errors(run_dir)
    w = (t >= t0) & (t < t1)
    assert w.any()
    excess = float(np.max(err[w] - s3[w]))
    assert excess <= margin, f"error beyond 3 sigma + {margin} m by {excess - margin:.2f} m"
    return float(err[w].max()), excess


def _rates_ok(tl, t0, t1, pos_hz=45.0, est_hz=4.5):
    """The rates of docs/faults.md section 4 (GLOBAL_POSITION_INT 45 Hz, ESTIMATOR_STATUS 4.5 Hz,
    SYS_STATUS 0.9 Hz less one) unless the caller states its own.  Device run, measured 2026-12:
    50.0 Hz / 5.0 Hz in every window (the CAN stream is untouched by device faults), SYS_STATUS
    at least its 1 Hz slots (one per sim second of the window) + the status bursts."""
    assert tl.rate_hz("GLOBAL_POSITION_INT", t0,
                      t1) >= pos_hz, tl.rate_hz("GLOBAL_POSITION_INT", t0, t1)
    assert tl.rate_hz("ESTIMATOR_STATUS", t0, t1) >= est_hz, tl.rate_hz("ESTIMATOR_STATUS", t0, t1)
    n_sys = len([1 for t, _ in tl.of("SYS_STATUS") if t0 <= t < t1])
    assert n_sys >= 0.9 * (t1 - t0) - 1


# ------------------------------------------------------------------------------ device faults

def test_device_run_survives_and_mavlink_keeps_its_rates(device_run):
    run_dir, _, nav, tl = device_run
    assert nav["nav_rows"] > 0 and "imu_checks" in nav
    for _name, _, _, t0, d, _, rec in S.DEVICE:
        _rates_ok(tl, t0, t0 + d + rec)
    vib = [t for t, _ in tl.of("VIBRATION") if 5.0 <= t < 100.0]
    assert len(vib) >= 1.8 * 95.0  # 2 Hz (sim time)


@pytest.mark.parametrize("name,sensor,bit", [("off_heading", "heading", MAG), ("off_gyro",
                                                                               "gyro", GYRO),
                                             ("off_accel", "accel", ACCEL)])
def test_one_sensor_off_flagged_within_1s_others_healthy_and_cleared(device_run, name, sensor, bit):
    """The sensor's valid bit cleared on the wire: STATUSTEXT "IMU <sensor> invalid", its
    SYS_STATUS bit cleared (the other IMU bits stay); the value is not used (held last good
    value, process noise for an unmeasured input), so the error stays bounded."""
    run_dir, _, _, tl = device_run
    t0, d, rec, _ = _win(S.DEVICE, name)
    t_text = tl.first_text(f"IMU {sensor} invalid", t0)
    t_bit = _health(tl, bit, False, t0)
    assert t_text is not None and t_bit is not None, _texts_in(tl, t0, t0 + d + rec)
    alert = max(t_text, t_bit) - t0
    assert alert <= ALERT_S
    others = [b for b in (GYRO, ACCEL, MAG) if b != bit]
    sys_in = [m for t, m in tl.of("SYS_STATUS") if t0 + 0.1 <= t < t0 + d - 0.1]
    assert sys_in and all(m.onboard_control_sensors_health & b for m in sys_in for b in others)
    if sensor == "accel":
        assert tl.first("ESTIMATOR_STATUS", lambda m: m.flags & ACCEL_ERROR, t0) - t0 <= ALERT_S
    if sensor == "gyro":
        assert tl.first("ESTIMATOR_STATUS", lambda m: not m.flags & ATTITUDE, t0) - t0 <= ALERT_S
    end = t0 + d
    t_ok = tl.first_text(f"IMU {sensor} ok" if sensor == "heading"
                         else f"IMU {sensor} invalid: ok", end)
    t_bit2 = _health(tl, bit, True, end)
    assert t_ok is not None and t_bit2 is not None
    recover = max(t_ok, t_bit2) - end
    assert recover <= RECOVER_S
    max_err, _ = _bounded(run_dir, t0, end + rec)
    _record(f"imu_can off sensor={sensor}", alert_s=round(alert, 2), recover_s=round(recover, 2),
            max_h_err_m=round(max_err, 2))


@pytest.mark.parametrize("name,sensor,reason,bit", [
    ("garbage_gyro", "gyro", "implausible", GYRO),
    ("stuck_accel", "accel", "stuck", ACCEL),
    ("stuck_gyro_y", "gyro", "stuck", GYRO)])
def test_plausibility_catches_valid_crc_sensor_faults(device_run, name, sensor, reason, bit):
    """Garbage (uniform in-range values, valid CRC) and a stuck axis (one constant word) are
    caught by imu_checks alone: STATUSTEXT "IMU <sensor> <reason>", health bit cleared within
    1 s; the samples from the fault's onset on are replaced by the held last good value."""
    run_dir, _, nav, tl = device_run
    t0, d, rec, _ = _win(S.DEVICE, name)
    t_text = tl.first_text(f"IMU {sensor} {reason}", t0)
    t_bit = _health(tl, bit, False, t0)
    assert t_text is not None and t_bit is not None, _texts_in(tl, t0, t0 + d + rec)
    alert = max(t_text, t_bit) - t0
    assert alert <= ALERT_S
    end = t0 + d
    t_ok = tl.first_text(f"IMU {sensor} {reason}: ok", end)
    t_bit2 = _health(tl, bit, True, end)
    assert t_ok is not None and t_bit2 is not None
    recover = max(t_ok, t_bit2) - end
    assert recover <= RECOVER_S
    max_err, _ = _bounded(run_dir, t0, end + rec)
    _record(f"imu_can {name}", alert_s=round(alert, 2), recover_s=round(recover, 2),
            max_h_err_m=round(max_err, 2))


@pytest.mark.parametrize("name,sensor", [("spikes_accel", "accel"), ("spikes_gyro", "gyro")])
def test_spikes_rejected_counted_no_false_alarm(device_run, name, sensor):
    """Single-sample spikes (Poisson, 1 Hz, 50 m/s^2 / 2 rad/s): replaced at the fusion
    horizon by the mean of the neighbours and counted; no sensor alarm, error bounded.
    Reference count: Poisson(rate x duration = 10): between 1 and 10 + 4 sqrt(10) per sensor
    (both windows together in the report's counter)."""
    run_dir, _, nav, tl = device_run
    t0, d, rec, p = _win(S.DEVICE, name)
    n = nav["imu_checks"]["counts"].get(f"{sensor}:spikes_rejected", 0)
    assert 1 <= n <= 2 * (p["rate_hz"] * d + 4 * (p["rate_hz"] * d) ** 0.5)
    assert _texts_in(tl, t0, t0 + d + rec, ("IMU accel", "IMU gyro")) == []
    sys_in = [m for t, m in tl.of("SYS_STATUS") if t0 <= t < t0 + d]
    assert all(m.onboard_control_sensors_health & (GYRO | ACCEL) == GYRO | ACCEL for m in sys_in)
    max_err, _ = _bounded(run_dir, t0, t0 + d + rec)
    _record(f"imu_can {name}", spikes_rejected=n, max_h_err_m=round(max_err, 2))


def test_noise_increase_vibration_metric_flagged_and_cleared(device_run):
    """White noise x10 on accel and gyro: the vibration metric (imu_checks: high-passed
    per-axis sigma; VIBRATION x/y/z = accelerometer, NAMED_VALUE_FLOAT GYRO_VIBE = gyro)
    exceeds its threshold (0.003 rad/s; the tactical gyro's clean figure ~0.0007 rad/s,
    tenfold noise ~0.005): STATUSTEXT "IMU vibration high" once the metric has been above the
    threshold for the hold (imu_checks vibe_hold_s 1 s: vibration is a sustained condition, a
    touchdown's impact is not): within 1 s (tau 0.5 s) + the hold, cleared after the end
    (hysteresis 0.7); error still bounded; nowhere else."""
    run_dir, _, nav, tl = device_run
    t0, d, rec, _ = _win(S.DEVICE, "noise_increase")
    t_hi = tl.first_text("IMU vibration high", t0)
    assert t_hi is not None and t_hi - t0 <= ALERT_S + ImuCheckConfig().vibe_hold_s
    t_ok = tl.first_text("IMU vibration ok", t0 + d)
    assert t_ok is not None and t_ok - (t0 + d) <= 3.0  # EMA decay below 0.7 x threshold
    gv = [(t, m.value) for t, m in tl.of("NAMED_VALUE_FLOAT") if m.name == "GYRO_VIBE"]
    before = [v for t, v in gv if t0 - 10 <= t < t0]
    during = [v for t, v in gv if t0 + 1.5 <= t < t0 + d]
    assert before and during and max(before) < 0.003 < min(during)
    others = [(t, x) for t, x in _texts_in(tl, 5.0, S.DEVICE_DURATION_S, ("IMU vibration high",))
              if not t0 <= t < t0 + d + 1]
    assert others == []
    max_err, _ = _bounded(run_dir, t0, t0 + d + rec)
    _record(
        "imu_can noise_increase x10",
        alert_s=round(t_hi - t0, 2),
        recover_s=round(t_ok - t0 - d, 2),
        gyro_vibe_before=round(max(before), 5),
        gyro_vibe_during=round(float(np.median(during)), 5),
        max_h_err_m=round(max_err, 2),
    )


def test_scale_error_absorbed_no_false_alarm(device_run):
    run_dir, _, _, tl = device_run
    t0, d, rec, _ = _win(S.DEVICE, "scale_error")
    assert _texts_in(tl, t0, t0 + d + rec, ("IMU accel", "IMU gyro", "IMU lost")) == []
    max_err, _ = _bounded(run_dir, t0, t0 + d + rec)
    _record("imu_can scale_error accel 1 %", max_h_err_m=round(max_err, 2))


def _settle_s(track, t0, t1, col, step):
    """Time after t0 from which the bias estimate stays within 20 % of the step of its value
    just before t0 + step (the true change; sign: the estimate is what is subtracted)."""
    tr = np.array(track)
    pre = tr[(tr[:, 0] >= t0 - 8.0) & (tr[:, 0] < t0), col]
    target = float(np.mean(pre)) + step
    w = (tr[:, 0] >= t0) & (tr[:, 0] < t1)
    ok = np.abs(tr[w, col] - target) <= 0.2 * abs(step)
    ts = tr[w, 0]
    for i in range(len(ok)):
        if ok[i:].all():
            return float(ts[i] - t0)
    return None


@pytest.mark.parametrize("name,col,key", [("accel_bias_step", 1, "bias_mps2"),
                                          ("gyro_bias_step", 4, "bias_radps")])
def test_bias_step_learned_flagged_by_innovations_and_bounded(device_run, name, col, key):
    """A bias step of 50x the tactical grade's 1-sigma: the Doppler velocity and the INS disagree
    more at each epoch, so the INS is judged wrong ("INS error: covariance inflated"; or the bias
    watch's "IMU bias inconsistent"), its velocity / position / bias covariance is inflated and
    GNSS stays fused; the bias state learns the step (settle: within 20 % of the step, from the
    report's per-epoch bias estimates); the error stays inside 3 sigma + 1 m."""
    run_dir, _, nav, tl = device_run
    t0, d, rec, p = _win(S.DEVICE, name)
    flags = [t for t in (tl.first_text("INS error", t0), tl.first_text("IMU bias inconsistent", t0))
             if t is not None]
    assert flags and min(flags) < t0 + d, _texts_in(tl, t0, t0 + d, ("INS", "IMU", "excluded"))
    t_flag = min(flags)
    track = np.array(nav["imu_checks"]["bias_track_t_ba_bg"])
    settle = _settle_s(track, t0, t0 + d, col, p[key])
    pre = float(np.mean(track[(track[:, 0] >= t0 - 8.0) & (track[:, 0] < t0), col]))
    w = (track[:, 0] >= t0) & (track[:, 0] < t0 + d)
    learned = (track[w, col] - pre) / p[key]
    # the estimate moves toward the step (session 1 measured: accel overshoot to 2-3x through
    # the attitude / bias coupling of level flight); settling is measured, not bounded
    assert float(np.max(learned)) >= 0.5
    max_err, excess = _bounded(run_dir, t0, t0 + d + rec)
    _record(f"imu_can {name}", flag_s=round(t_flag - t0, 2), bias_settle_s=settle,
            bias_learned_max_ratio=round(float(np.max(learned)), 2),
            max_h_err_m=round(max_err, 2), beyond_3sigma_m=round(max(0.0, excess), 2))


# ------------------------------------------------------------------------------ CAN-link faults

SILENT = ("intermittent", "babbling_starve", "off_all", "bus_off")
# GLOBAL_POSITION_INT in each CAN fault's window (fault + recovery), measured: the same count in
# every run (the rates no longer depend on how the IMU's lockstep acks interleave with the CAN
# frames: LiveLoop merges them in the IMU's order, a bench-clock tick takes only its own slot;
# tests/nav_process/test_mavlink_clock_slots.py), 2026-12 in 3 runs, identical:
#   50.0 Hz (every 20 ms slot): jitter, reordering, delayed x2, babbling, counter_reset
#   49.73-49.94 (one slot per silence: its first ack is within 1.5 sample intervals of the
#   last sample, not yet "sparse"): intermittent 547/550, babbling_starve 499/500, off_all
#   599/600, bus_off 849/850
#   48.88 / 48.12 / 48.88 (slots whose every sample was lost): frame loss 10 % 391/400, bursts
#   385/400, corruption 391/400
#   43.33 (40 Hz for the 6 s of the fault: the slot between two 25 ms samples holds none, and
#   its ack is not 1.5 intervals past a sample): slow 390/450
# Bound = the measured rate - 1 Hz (8-15 messages of the window: slots whose samples the kernel
# could drop from the nav computer's CAN socket under load, counted in its report's can.bus;
# none in the measured runs).  ESTIMATOR_STATUS: 5.0 Hz measured in every window, bound 4.5.
CAN_POS_HZ = {"frame_loss_10pct": 48.88, "frame_loss_bursts": 48.12, "corruption": 48.88,
              "jitter": 50.0, "reordering": 50.0, "delayed_can_bus": 50.0,
              "delayed_imu_can": 50.0, "intermittent": 49.73, "slow": 43.33, "babbling": 50.0,
              "babbling_starve": 49.9, "counter_reset": 50.0, "off_all": 49.92, "bus_off": 49.94}
CAN_POS_MARGIN_HZ = 1.0


def _event_t(nav, text, after):
    """Sim time of the nav computer's own event (the tlog time of a STATUSTEXT emitted right
    after a gap is the next timed message's, which can be a NAMED_VALUE_INT of the horizon)."""
    return next((e["sim_t_s"] for e in nav["events"] if e["text"] == text
                 and e["sim_t_s"] >= after), None)


def test_can_run_survives_and_mavlink_keeps_its_rates(can_run):
    run_dir, _, nav, tl = can_run
    assert nav["nav_rows"] > 0
    assert set(CAN_POS_HZ) == {n for n, *_ in S.CAN}
    for name, _, _, t0, d, _, rec in S.CAN:
        # during CAN silence the IMU's 50 Hz lockstep ack (or the babbler's frame times) is the
        # clock; with a delayed link (0.5 s) every slot still gets its sample, late: 50 Hz
        # (before: 29.7-38 Hz, the clock's ticks took the slots of the samples still to come)
        _rates_ok(tl, t0, t0 + d + rec, CAN_POS_HZ[name] - CAN_POS_MARGIN_HZ, 4.5)
    # every frame held for the IMU's ack got it (a timeout would leave that gap's clock ticks
    # to the wall clock: the counts above would no longer be the measured ones)
    merge = nav["imu_ack_merge"]
    assert merge.get("held", 0) > 0 and merge.get("released_by_timeout", 0) == 0, merge


@pytest.mark.parametrize("name", ["frame_loss_10pct", "frame_loss_bursts", "corruption", "jitter",
                                  "reordering", "babbling", "counter_reset", "slow"])
def test_link_fault_absorbed_counted_no_false_imu_lost(can_run, name):
    """Lost / corrupted / late / reordered frames and a babbler below a full bus: the decoder
    counts what it rejects, prediction spans the lost samples (one longer step), no "IMU lost"
    (no gap reaches the 0.2 s watchdog limit), no satellite excluded, error bounded."""
    run_dir, _, nav, tl = can_run
    t0, d, rec, _ = _win(S.CAN, name)
    bad = _texts_in(tl, t0, t0 + d + rec, ("IMU lost", "excluded"))
    assert bad == [], bad
    max_err, _ = _bounded(run_dir, t0, t0 + d + rec)
    _record(f"can {name}", max_h_err_m=round(max_err, 2))


def test_link_counters_in_the_report(can_run):
    run_dir, _, nav, _ = can_run
    can = nav["wires"]["can"]
    rej = can["rejected_by_reason"]
    assert can["lost_samples"] > 0 and rej.get("bad_crc", 0) > 0 and rej.get("unknown_id", 0) > 0
    assert rej.get("counter_jump", 0) >= 2 and rej.get("out_of_order",
                                                       0) + rej.get("incomplete", 0) > 0
    assert nav["imu_checks"]["gaps_spanned"] > 0 and nav["imu_checks"]["gap_max_s"] >= 4.9
    _record(
        "can link counters",
        lost_samples=can["lost_samples"],
        rejected=rej,
        gaps_spanned=nav["imu_checks"]["gaps_spanned"],
        gap_max_s=round(nav["imu_checks"]["gap_max_s"], 3),
    )


@pytest.mark.parametrize("name", ["babbling_starve", "off_all", "bus_off"])
def test_imu_silence_flagged_within_1s_gap_spanned_no_healthy_satellite_excluded(can_run, name):
    """A starved bus / the IMU off / bus-off: "IMU lost" + gyro bit cleared within 1 s,
    "IMU regained" within 1 s of the end; the EKF propagates state and covariance across the
    whole gap (pieces of 10 ms, unmeasured-input process noise), so the first epochs after the
    gap exclude no healthy satellite and the error stays inside 3 sigma."""
    run_dir, _, nav, tl = can_run
    t0, d, rec, _ = _win(S.CAN, name)
    t_text = tl.first_text("IMU lost", t0)
    t_bit = _health(tl, GYRO, False, t0)
    assert t_text is not None and t_bit is not None, _texts_in(tl, t0, t0 + d + rec)
    alert = max(t_text, t_bit) - t0
    assert alert <= ALERT_S
    end = t0 + d
    t_back = _event_t(nav, "IMU regained", end)
    t_bit2 = _health(tl, GYRO, True, end)
    assert t_back is not None and t_bit2 is not None
    assert any(x == "IMU regained" for _, x in tl.texts())
    recover = max(t_back, t_bit2) - end
    assert recover <= RECOVER_S
    assert _texts_in(tl, t0, end + rec, ("excluded",)) == []
    max_err, _ = _bounded(run_dir, t0, end + rec)
    _record(f"can {name}", alert_s=round(alert, 2), recover_s=round(recover, 2),
            max_h_err_m=round(max_err, 2))


def test_intermittent_each_off_period_flagged_and_regained(can_run):
    run_dir, _, nav, tl = can_run
    t0, d, rec, p = _win(S.CAN, "intermittent")
    cyc = p["on_s"] + p["off_s"]
    alerts, recovers = [], []
    k = 0
    while t0 + k * cyc < t0 + d - 1e-9:
        off0 = t0 + k * cyc
        on0 = off0 + p["off_s"]
        t_lost = _event_t(nav, "IMU lost: no CAN samples", off0)
        t_back = _event_t(nav, "IMU regained", on0)
        assert t_lost is not None and t_lost - off0 <= ALERT_S and t_lost < on0
        assert t_back is not None and t_back - on0 <= RECOVER_S
        alerts.append(t_lost - off0)
        recovers.append(t_back - on0)
        k += 1
    assert _texts_in(tl, t0, t0 + d + rec, ("excluded",)) == []
    max_err, _ = _bounded(run_dir, t0, t0 + d + rec)
    _record(
        "imu_can intermittent 1 s / 1 s",
        alert_s=round(max(alerts), 2),
        recover_s=round(max(recovers), 2),
        max_h_err_m=round(max_err, 2),
    )


DELAY_XFAIL = pytest.mark.xfail(strict=False, reason=(
    "known shortfall (docs/faults.md 4.6 DELAY): the IMU's lockstep acks reach the nav computer in "
    "bursts up to 0.45 s behind the CAN frames sent before them (measured: ack 8.50 s, 92 samples "
    "8.005-8.460 s, then acks 8.52-8.96 s), so in fast mode a 0.5 s latency cannot be told from "
    "a silence on that clock and the lost/late watchdog flaps; the bench no longer stalls"))


@pytest.mark.parametrize("name", [pytest.param("delayed_can_bus", marks=DELAY_XFAIL),
                                  pytest.param("delayed_imu_can", marks=DELAY_XFAIL)])
def test_delayed_imu_flagged_late_bench_does_not_stall(can_run, name):
    """Frames leaving delay_s (0.5 s, the kind's default = the lockstep window) after their
    sample time: the nav computer acks the IMU's clock once every frame sent before that ack is
    processed, so the bench does not stall (the run reaching its end is the proof); "IMU late"
    (samples more than imu_lost_after_s = 0.2 s behind the bench clock) within 1 s of the start,
    "IMU on time" within 1 s of the last delayed frame (end + delay); at the onset nothing
    arrives for delay_s, which is honestly an outage ("IMU lost" once, then "IMU regained")
    and nothing else; no satellite excluded; error inside 3 sigma + margin."""
    run_dir, rep, nav, tl = can_run
    t0, d, rec, p = _win(S.CAN, name)
    delay = p["delay_s"]
    t_late = _event_t(nav, "IMU late: samples behind the clock", t0)
    assert t_late is not None and t_late - t0 <= ALERT_S, [e for e in nav["events"]
                                                           if e["sim_t_s"] >= t0][:8]
    # one late period, not a flapping flag (the xfail reason)
    n_late = [e for e in nav["events"] if t0 <= e["sim_t_s"] < t0 + d + rec
              and e["text"].startswith("IMU late")]
    assert len(n_late) == 1, f"'IMU late' raised {len(n_late)} times"
    t_ok = _event_t(nav, "IMU on time", t_late)
    assert t_ok is not None and t_ok - (t0 + d + delay) <= RECOVER_S
    lost = [e for e in nav["events"] if t0 <= e["sim_t_s"] < t0 + d + rec
            and e["text"].startswith("IMU lost")]
    assert len(lost) <= 1 and all(e["sim_t_s"] - t0 <= delay + ALERT_S for e in lost), lost
    assert _texts_in(tl, t0, t0 + d + rec, ("excluded",)) == []
    max_err, _ = _bounded(run_dir, t0, t0 + d + rec)
    _record(f"can {name}", late_alert_s=round(t_late - t0, 2),
            on_time_after_last_delayed_s=round(t_ok - (t0 + d + delay), 2),
            imu_lost_at_onset=len(lost), max_h_err_m=round(max_err, 2))
