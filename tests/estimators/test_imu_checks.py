"""Unit tests of the IMU plausibility checks (nav_computer/estimators/checks/imu.py) and of the
unmeasured-input covariance growth across an IMU gap (ekf_predict.CovariancePredictor).

Reference values: the white-noise statistics of a seeded numpy Generator (independent of the
code under test) and the closed forms stated in the modules' docstrings."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from nav_computer.estimators.checks.imu import ImuCheckConfig, ImuChecks
from nav_computer.estimators.config import EstimatorConfig
from nav_computer.estimators.ekf.predict import (
    UNMEASURED_ACCEL_SIGMA_MPS2,
    UNMEASURED_GYRO_SIGMA_RADPS,
    CovariancePredictor,
    N,
)
from nav_computer.types import ImuSample

RATE = 200.0
DT = 1.0 / RATE
SIG_A = 0.014  # tactical per-sample accel noise (1e-3 m/s/rt s x sqrt(200))
SIG_G = 4.2e-4


@dataclass
class Wire:
    accel_valid: bool = True
    gyro_valid: bool = True
    heading_valid: bool = True
    accel_saturated: bool = False
    gyro_saturated: bool = False


def _stream(n: int, seed: int = 1, sig_a: float = SIG_A, sig_g: float = SIG_G, t0: float = 1000.0):
    rng = np.random.default_rng(seed)
    a = np.array([0.0, 0.0, -9.8]) + rng.normal(0.0, sig_a, (n, 3))
    g = rng.normal(0.0, sig_g, (n, 3))
    a = np.round(a / 2e-5) * 2e-5  # the wire LSBs (contracts/imu_can)
    g = np.round(g / 1e-6) * 1e-6
    return [ImuSample(t0 + i * DT, DT, a[i].copy(), g[i].copy(), 0.0, 0.0, 0.0) for i in range(n)]


def _feed(chk: ImuChecks, samples, wire=None):
    ev = []
    for s in samples:
        ev += chk.on_newest(wire or Wire(), s)
    return ev


def test_clean_tactical_stream_raises_nothing():
    chk = ImuChecks(RATE)
    assert _feed(chk, _stream(4000)) == []
    assert not chk.bad("accel") and not chk.bad("gyro") and not chk.vibration_high


def test_stuck_axis_detected_after_stuck_samples_and_onset_backdated():
    """GIVEN an armed stream, WHEN the gyro y axis repeats one word, THEN "gyro stuck" after
    exactly ``stuck_samples`` identical samples, the bad interval starting at the first one."""
    cfg = ImuCheckConfig()
    chk = ImuChecks(RATE, cfg)
    ss = _stream(600)
    _feed(chk, ss[:400])
    held = ss[399].gyro_body_radps[1]
    stuck = []
    for s in ss[400:]:
        g = s.gyro_body_radps.copy()
        g[1] = held
        stuck.append(ImuSample(s.t_s, s.dt_s, s.accel_body_mps2, g, 0.0, 0.0, 0.0))
    ev = _feed(chk, stuck)
    on = [e for e in ev if e.key == "gyro:stuck" and e.on]
    assert len(on) == 1
    # sample 399 is the first of the identical run: the 20th identical one is sample 418
    assert on[0].t_s == pytest.approx(ss[399 + cfg.stuck_samples - 1].t_s, abs=1e-9)
    assert chk.held_at("gyro", ss[400].t_s) and not chk.held_at("gyro", ss[390].t_s)
    assert not chk.bad("accel")


def test_noiseless_stream_never_arms_the_stuck_test():
    chk = ImuChecks(RATE)
    ss = [ImuSample(1000.0 + i * DT, DT, np.array([0.0, 0.0, -9.8]), np.zeros(3), 0.0, 0.0, 0.0)
          for i in range(1000)]
    assert _feed(chk, ss) == []


def test_garbage_is_implausible_and_held_at_the_horizon():
    rng = np.random.default_rng(3)
    chk = ImuChecks(RATE)
    ss = _stream(500)
    _feed(chk, ss[:300])
    garbage = [ImuSample(s.t_s, DT, s.accel_body_mps2, rng.uniform(-8, 8, 3), 0.0, 0.0, 0.0)
               for s in ss[300:340]]
    ev = _feed(chk, garbage)
    assert any(e.key == "gyro:implausible" and e.on for e in ev)
    first = next(e for e in ev if e.key == "gyro:implausible")
    assert first.t_s - ss[300].t_s <= 10 * DT  # 6 jumps in the window: a few samples
    chk.at_horizon(ss[299], ss[298], garbage[0])  # the last good sample fused
    out, un_a, un_g = chk.at_horizon(garbage[5], garbage[4], garbage[6])
    assert un_g and not un_a
    np.testing.assert_allclose(out.gyro_body_radps, ss[299].gyro_body_radps, atol=0)  # held
    ev2 = _feed(chk, ss[340:500])
    assert any(e.key == "gyro:implausible" and not e.on for e in ev2)


def test_single_spike_replaced_by_neighbour_mean_and_counted():
    chk = ImuChecks(RATE)
    ss = _stream(300)
    _feed(chk, ss)
    s = ss[100]
    a = s.accel_body_mps2.copy()
    a[2] += 50.0
    spk = ImuSample(s.t_s, DT, a, s.gyro_body_radps, 0.0, 0.0, 0.0)
    out, un_a, un_g = chk.at_horizon(spk, ss[99], ss[101])
    assert not un_a and not un_g
    assert out.accel_body_mps2[2] == pytest.approx(
        0.5 * (ss[99].accel_body_mps2[2] + ss[101].accel_body_mps2[2]))
    assert out.accel_body_mps2[0] == s.accel_body_mps2[0]  # the untouched axes stay
    assert chk.counts["accel:spikes_rejected"] == 1
    # a genuine step (the next sample stays up) is not a spike
    nxt = ImuSample(ss[101].t_s, DT, a + 0.001, s.gyro_body_radps, 0.0, 0.0, 0.0)
    out2, _, _ = chk.at_horizon(spk, ss[99], nxt)
    assert out2.accel_body_mps2[2] == a[2]


def test_vibration_metric_reads_the_per_sample_sigma_and_flags_tenfold_noise():
    """For white noise the metric sqrt(EMA(d^2)/2) is the per-sample sigma (within 15 % for an
    EMA of tau 0.5 s = 100 samples: relative sd ~ 1/sqrt(100)); tenfold gyro noise crosses the
    0.003 rad/s threshold after ~0.36 s (the EMA of tau 0.5 s reaching (0.003 / 0.0042)^2 = 51 %
    of its new level: 0.5 ln(1 / 0.49)) and is flagged once it has held for vibe_hold_s; bound
    hold + 0.6 s (the EMA's own spread, ~10 %, moves the crossing by ~0.1 s)."""
    chk = ImuChecks(RATE)
    _feed(chk, _stream(1000))
    va, vg = chk.vibration_metrics()
    assert np.allclose(vg, SIG_G, rtol=0.3) and np.allclose(va, SIG_A, rtol=0.3)
    ev = _feed(chk, _stream(600, seed=2, sig_g=10 * SIG_G, t0=1000.0 + 1000 * DT))
    on = [e for e in ev if e.key == "vibration" and e.on]
    hold = ImuCheckConfig().vibe_hold_s
    assert on and hold <= on[0].t_s - (1000.0 + 1000 * DT) <= hold + 0.6
    ev = _feed(chk, _stream(1000, seed=4, t0=1000.0 + 1600 * DT))
    assert any(e.key == "vibration" and not e.on for e in ev)


def test_a_vibration_transient_shorter_than_the_hold_is_not_flagged():
    """GIVEN tenfold gyro noise for 0.7 s (a touchdown's impact: the gyro metric above the
    threshold for up to 0.71 s on the approach seeds 7-26) THEN no "vibration high"; GIVEN it for
    2 s THEN flagged.  Reference: the hold rule, vibe_hold_s = 1 s above the threshold."""
    chk = ImuChecks(RATE)
    _feed(chk, _stream(1000))
    t = 1000.0 + 1000 * DT
    ev = _feed(chk, _stream(140, seed=2, sig_g=10 * SIG_G, t0=t))
    ev += _feed(chk, _stream(1000, seed=3, t0=t + 140 * DT))
    assert not [e for e in ev if e.key == "vibration"]
    t += 1140 * DT
    ev = _feed(chk, _stream(400, seed=5, sig_g=10 * SIG_G, t0=t))
    assert [e.key for e in ev if e.on] == ["vibration"]


def test_invalid_bit_flags_at_once_and_clears_with_the_first_valid_sample():
    chk = ImuChecks(RATE)
    ss = _stream(300)
    _feed(chk, ss[:200])
    ev = _feed(chk, ss[200:210], Wire(accel_valid=False))
    assert [e.key for e in ev if e.on] == ["accel:invalid"] and ev[0].t_s == ss[200].t_s
    ev = _feed(chk, ss[210:211])
    assert any(e.key == "accel:invalid" and not e.on for e in ev)
    ev = _feed(chk, ss[211:220], Wire(heading_valid=False))
    assert [e.key for e in ev] == ["heading:invalid"] and not chk.heading_ok


def test_unmeasured_input_grows_the_covariance_as_stated():
    """GIVEN P = 0 and a 2 s gap propagated in 10 ms pieces with hold age = time since the
    gap began, THEN the velocity variance grows by sigma_a^2 T^2 / 2 and the attitude variance
    by sigma_g^2 T^2 / 2 (ekf_predict docstring), beyond the IMU's own noise (computed with
    the same propagation without the unmeasured input, subtracted) -- to 5 % (the attitude-to-
    velocity coupling of a zero specific force is zero here)."""
    cfg = EstimatorConfig()
    gap_s, h = 2.0, 0.01

    def run(unmeasured: bool):
        cp = CovariancePredictor(cfg, (0.0, 0.0, 0.0))
        p = np.zeros((N, N))
        t = 0.0
        for _ in range(int(round(gap_s / h))):
            t += h
            if unmeasured:
                cp.unmeasured(h, t, t)
            if cp.accumulate(h, (0.0, 0.0, 0.0)):
                p = cp.step(p, np.eye(3))
        return cp.step(p, np.eye(3))

    extra = run(True) - run(False)
    assert extra[3, 3] == pytest.approx(UNMEASURED_ACCEL_SIGMA_MPS2**2 * gap_s**2 / 2, rel=0.05)
    assert extra[6, 6] == pytest.approx(UNMEASURED_GYRO_SIGMA_RADPS**2 * gap_s**2 / 2, rel=0.05)
    assert extra[0, 0] > 0.0  # position follows through the velocity


def test_bias_inflation_adds_to_the_bias_variances_once():
    cp = CovariancePredictor(EstimatorConfig(), (0.0, 0.0, 0.0))
    p = np.zeros((N, N))
    cp.inflate_biases(0.3, 5e-3)
    cp.accumulate(0.02, (0.0, 0.0, -9.8))
    p1 = cp.step(p, np.eye(3))
    cp.accumulate(0.02, (0.0, 0.0, -9.8))
    p2 = cp.step(p1, np.eye(3))
    assert p1[9, 9] == pytest.approx(0.09, rel=1e-3)
    assert p1[12, 12] == pytest.approx(2.5e-5, rel=1e-3)
    assert p2[9, 9] == pytest.approx(p1[9, 9], rel=1e-3)  # not added again
