"""GNSS integrity under faults the bench catalogue injects, at estimator level over the
seeded simulator: receiver clock jump, GNSS/INS position jump (reset to GNSS), frozen data,
the innovation-trend (spoofing) test.  GIVEN / WHEN / THEN; references stated per test."""

import dataclasses

import numpy as np

from nav_computer.estimators import EstimatorConfig, make_estimator
from nav_computer.estimators.checks import StuckDetector, TrendMonitor, chi2_threshold
from tests.helpers.estsim import ORIGIN, SimConfig, run_estimator, simulate

C_MS_M = 299_792.458  # 1 ms of light travel (c, IS-GPS-200)


def _at(res, t0, t1):
    return (res.t_rel_s >= t0) & (res.t_rel_s < t1)


def _shift(run, t_from, fn):
    """Epochs at or after ``t_from`` (sim s) with every observation passed through ``fn(k,
    obs)``."""
    out = {}
    for k, ep in run.gnss.items():
        if run.t_rel_s[k] >= t_from:
            ep = dataclasses.replace(ep, sats=tuple(fn(k, s) for s in ep.sats))
        out[k] = ep
    run.gnss = out
    return run


def test_receiver_clock_jump_1ms_is_a_clock_reset_not_an_exclusion():
    # GIVEN 8 satellites, WHEN at 20 s every pseudorange grows by 1 ms x c (an unannounced
    # receiver clock jump: 300 km common mode)
    run = _shift(simulate(SimConfig(seed=5, duration_s=35, imu_rate_hz=100)), 20.0,
                 lambda k, s: dataclasses.replace(s, pseudorange_m=s.pseudorange_m + C_MS_M))
    est = make_estimator("ekf", EstimatorConfig(), *ORIGIN)
    res = run_estimator(est, run, every=10)
    # THEN the clock state is reset once, at the jump, nothing is excluded ...
    assert est.control.clock_resets == 1
    assert abs(est.control.last_clock_jump_m - C_MS_M) < 5.0  # the snapshot clock, +-5 m
    assert not any(res.excluded)
    assert any("clock_reset" in f for f in np.array(res.flags, dtype=object)[_at(res, 20.0, 22.0)])
    # ... and the position does not jump: every axis within 3 sigma after it (99.7 %, Gaussian)
    m = _at(res, 20.0, 35.0)
    sig = np.sqrt(np.diagonal(res.cov_enu_m2[m], axis1=1, axis2=2))
    assert np.all(np.abs(res.err_enu_m[m]) <= 3.0 * sig + 0.1)


def test_position_jump_flagged_not_blamed_on_satellites_then_reset_to_gnss():
    # GIVEN a clean run, WHEN from 20 s on every range is measured from the antenna + 15 m north
    # (a consistent GNSS position step: wrong corrections, a spoofer switching)
    off = np.array([0.0, 15.0, 0.0])
    base = simulate(SimConfig(seed=6, duration_s=40, imu_rate_hz=100))

    def jumped(k, s):
        sat = base.tangent.pos_enu(s.sat_pos_ecef_m)
        ant = base.pos_enu_m[k]
        d = np.linalg.norm(sat - (ant + off)) - np.linalg.norm(sat - ant)
        return dataclasses.replace(s, pseudorange_m=s.pseudorange_m + float(d))

    run = _shift(base, 20.0, jumped)
    cfg = EstimatorConfig()
    est = make_estimator("ekf", cfg, *ORIGIN)
    res = run_estimator(est, run, every=10)
    flags = np.array(res.flags, dtype=object)
    # THEN the epoch at 20 s is flagged inconsistent and not fused, no satellite is excluded ...
    assert any("gnss_inconsistent" in f for f in flags[_at(res, 20.0, 21.0)])
    assert not any(res.excluded)
    # ... the INS holds the true position meanwhile (error < 1 m before the reset) ...
    assert np.max(np.abs(res.err_enu_m[_at(res, 20.0,
                                           20.0 + cfg.gnss_reset_after_s - 0.5), 1])) < 1.0
    # ... after gnss_reset_after_s the state is reset to GNSS once, and then follows it: north
    # error = the step (+-1.5 m), velocity unharmed (Doppler-free sim: reset keeps the INS
    # velocity, its uncertainty raised; < 0.5 m/s)
    assert est.control.gnss_resets == 1
    late = _at(res, 20.0 + cfg.gnss_reset_after_s + 2.0, 40.0)
    assert np.all(np.abs(res.err_enu_m[late, 1] - off[1]) < 1.5)
    assert np.max(np.abs(res.vel_err_enu_mps[late])) < 0.5


def test_stuck_detector_needs_identical_ranges_and_an_advancing_tag():
    d = StuckDetector()
    prs = {3: 2.1e7, 5: 2.2e7, 7: 2.3e7, 9: 2.4e7}
    assert not d.offer(10.0, prs)  # the first epoch: nothing to compare
    assert d.offer(11.0, dict(prs)) and d.stuck  # same ranges, tag advanced: frozen
    assert not d.offer(11.0, dict(prs))  # tag not advanced: a duplicate, not frozen data
    moved = dict(prs)
    moved[9] += 1e-3  # one range moved 1 mm: live
    assert not d.offer(12.0, moved) and not d.stuck
    assert not d.offer(13.0, {3: 1.0, 5: 2.0, 7: 3.0}) and not d.offer(14.0, {3: 1.0,
                                                                              5: 2.0, 7: 3.0})
    assert d.epochs_stuck == 1  # three satellites are not an epoch one could fuse anyway


def test_trend_monitor_false_alarm_rate_and_detection():
    # GIVEN white zero-mean innovations with their covariance, the windowed mean test is
    # chi-square(3): at the 1e-4 quantile, 20 000 windows give ~2 alarms (Poisson: <= 8 at 1e-3)
    rng = np.random.default_rng(42)
    c = np.diag([1.0, 1.5, 4.0])
    thr = chi2_threshold(3, 1e-4)
    tm = TrendMonitor(5)
    alarms = 0
    for _ in range(20_000):
        if tm.add(rng.multivariate_normal(np.zeros(3), c), c) > thr:
            alarms += 1
    assert alarms <= 8
    # WHEN the innovations carry a constant east offset of 2.5 sigma_e (each epoch alone passes
    # a 5-sigma gate), THEN the window of 5 sees it: T ~ 5 x 2.5^2 = 31 > 21.1
    tm = TrendMonitor(5)
    hits = sum(tm.add(rng.multivariate_normal([2.5, 0.0, 0.0], c), c) > thr for _ in range(200))
    assert hits >= 0.7 * 196
