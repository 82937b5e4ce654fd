"""DGPS corrections a navigation engineer can trust: the reference station's time tag agrees with
its pseudoranges, the base clock is carried without wandering, corrections carry their rate and
their age in sigma, the complementary filter reports the centre of gravity.

References: RTCM 10403.3 DF004 (1004 epoch time = the receiver's measurement time); seed III.A
(DELTAS); the random-walk of a running median versus the telescoping mean is an independent
Monte Carlo computed here; RTCA DO-229 J.2.4 (airborne multipath sigma)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from archytas.contracts import rtcm3
from archytas.frames import C_MPS
from archytas.gnss.ephemeris import EphemerisSet, sat_states_for_receiver
from archytas.scenario import load_scenario
from emulators.reference_station.node import StationEmulator
from nav_computer.dgps import BaseClockCarry, CorrectionRates, DgpsSigmaModel, robust_inliers
from nav_computer.dgps.base import BaseClockSmoother


class _Truth:
    """The fields of a truth sample the station reads (its clock only)."""

    def __init__(self, t_s: float, start_gps_s: float) -> None:
        self.t_s = t_s
        g = start_gps_s + t_s
        self.gps_week = int(g // 604_800.0)
        self.gps_tow_s = g - self.gps_week * 604_800.0


def _station_frames(sc, n_epochs: int):
    """The station emulator fed 200 Hz truth for ``n_epochs`` s; (its receiver, frames)."""
    out: list[bytes] = []

    class Pub:
        def put(self, b: bytes) -> None:
            out.append(bytes(b))

    emu = StationEmulator(sc, Pub())
    epochs = []
    orig = emu.rx.epoch

    def spy(t, *a, **k):
        ep = orig(t, *a, **k)
        epochs.append(ep)
        return ep

    emu.rx.epoch = spy
    for k in range(int(n_epochs * 200) + 1):
        emu.on_truth(_Truth(k / 200.0, sc.time.start_gps.seconds))
    emu.finish()
    return emu, out, epochs


@pytest.mark.parametrize("profile", ["modern", "thesis-1994"])
def test_station_tag_equals_the_clock_offset_its_pseudoranges_imply(profile):
    # GIVEN the approach's reference station (its clock off GPS time by up to 0.5 ms)
    sc = load_scenario("approach")
    sc = replace(sc, gnss=replace(sc.gnss, profile=profile, correction_latency_s=0.0))
    emu, frames, epochs = _station_frames(sc, 5)
    dec = rtcm3.RtcmDecoder()
    obs = [m for m in (dec.feed(f) for f in frames) if isinstance(m, rtcm3.RtcmObservations)]
    ephs = {}
    for f in frames:
        m = rtcm3.RtcmDecoder().feed(f)
        if isinstance(m, rtcm3.GpsEphemerisMsg):
            ephs[m.prn] = m.to_ephemeris(sc.time.start_gps.week)
    assert len(obs) == len(epochs) >= 4
    offsets = []
    for o, ep in zip(obs, epochs, strict=False):
        tag = sc.time.start_gps.week * 604_800.0 + o.tow_s
        tag += 604_800.0 * round((ep.t_gps_s - tag) / 604_800.0)
        sats = [s for s in o.sats if s.prn in ephs]
        es = EphemerisSet([ephs[s.prn] for s in sats])
        pr = np.array([s.pr_m for s in sats])
        # WHEN the offset is estimated from the pseudoranges alone (independent of the tag):
        # satellites placed at reception time t, iterated t = tag - b
        b = 0.0
        for _ in range(3):
            ss = sat_states_for_receiver(es, tag - b, emu.pos)
            b = float(np.median(pr + C_MPS * ss.clock_s - ss.range_m)) / C_MPS
        offsets.append(b)
        # THEN the satellites placed at tag - b are where they were at the true measurement
        # time: tag - b equals the emulator's true time within 0.4 us (a double's resolution at
        # 1.5e9 s is 0.24 us; the common errors left in the median, atmosphere and in 1994 SA,
        # are < 50 m = 0.17 us) -- where tagging the true time would be off by b itself
        assert tag - b == pytest.approx(ep.t_gps_s, abs=4e-7)
    # and the offset is a real one (the control: tagging the true time would be wrong by it)
    assert max(abs(x) for x in offsets) > 1e-6 or profile == "thesis-1994"


def test_base_clock_carry_telescopes_where_a_median_random_walks():
    # GIVEN 200 Monte Carlo runs of 260 base epochs: deltas = clock + per-satellite error (1 m
    # white), 7 satellites, one set change every 40 epochs (one sets, another rises)
    rng = np.random.default_rng(12)
    n_runs, n_ep, n_sats = 200, 260, 7
    err_ours, err_median = [], []
    for _ in range(n_runs):
        prns = list(range(1, n_sats + 1))
        nxt = n_sats + 1
        clock = 0.0
        carry = BaseClockCarry()
        c_med = None
        prev: dict[int, float] = {}
        for k in range(n_ep):
            if k and k % 40 == 0:
                prns = prns[1:] + [nxt]
                nxt += 1
            clock += rng.normal(0.0, 5.0)  # the base clock moves metres per epoch
            raw = {p: clock + rng.normal(0.0, 1.0) for p in prns}
            # WHEN the clock is carried by the offsets' mean (ours) and by the median (control)
            c_ours = carry.update(raw)
            common = [p for p in raw if p in prev]
            c_med = (float(np.mean(list(raw.values()))) if c_med is None or not common
                     else c_med + float(np.median([raw[p] - prev[p] for p in common])))
            prev = raw
        err_ours.append(c_ours - clock)
        err_median.append(c_med - clock)
    # THEN ours stays near one epoch's mean noise: the first epoch's mean and the last's, 1 m
    # sqrt(2/7) = 0.53 m, plus about 1 m sqrt(2)/7 per set change (6: 0.5 m), rss ~0.75 m;
    # bound 1.0 m -- while the median's random-walks (computed here: ~5.7 m, the issue's
    # 5.7 sigma after 260 epochs)
    s_ours, s_med = float(np.std(err_ours)), float(np.std(err_median))
    assert s_ours < 1.0, s_ours
    assert s_med > 4.0 * s_ours, (s_ours, s_med)


def _crystal(n: int, seed: int) -> np.ndarray:
    """A seed crystal's phase in metres, 1 s steps (archytas.gnss.errors.ReceiverClock, seed
    eq. 2.26-2.30 with S1 4e-19 s, S2 1.58e-18 1/s), drifting from 0.3 m/s."""
    from archytas.gnss.errors import ReceiverClock

    clk = ReceiverClock(4e-19, 1.58e-18, np.random.default_rng(seed), drift=1e-9)
    out = []
    for _ in range(n):
        clk.step(1.0)
        out.append(clk.bias_s * C_MPS)
    return np.array(out)


def _steady_state_sd(s1: float, s2: float, r_m2: float) -> float:
    """The clock filter's steady-state posterior sigma of the phase (m), from the discrete
    Riccati equation iterated here (independent of the code under test)."""
    c2 = C_MPS**2
    q1, q2 = s1 * c2, s2 * c2
    q = np.array([[q1 + q2 / 3.0, q2 / 2.0], [q2 / 2.0, q2]])
    f = np.array([[1.0, 1.0], [0.0, 1.0]])
    p = np.eye(2) * 10.0
    for _ in range(500):
        pp = f @ p @ f.T + q
        k = pp[:, 0] / (pp[0, 0] + r_m2)
        p = pp - np.outer(k, pp[0, :])
    return float(np.sqrt(p[0, 0]))


def test_base_clock_smoother_removes_the_white_common_part():
    """GIVEN a carried base clock = a seed crystal + a white part common to the satellites of
    1.6 m sigma (the half-doublet's: the seed's ionospheric random factor, one value for all
    satellites, and the station's noise averaged; measured 1.65 m there) WHEN smoothed as a
    clock with the seed's densities THEN its error against the true clock is the steady-state
    Kalman sigma (1.13 m for the seed's crystal, from the Riccati equation; within 15 %), its
    second difference is under half the input's, and the adapted measurement noise is the
    white part's variance within 35 %.  (In the EKF what counts is that the removed clock now
    moves as a clock does: on the half-doublet seed 2000 the mean NIS went 1.64 -> 1.09.)"""
    rng = np.random.default_rng(5)
    truth = _crystal(300, 6)
    z = truth + rng.normal(0.0, 1.6, truth.size)
    sm = BaseClockSmoother(4e-19, 1.58e-18)
    out = np.array([sm.update(float(k), float(zk)) for k, zk in enumerate(z)])
    sd = float(np.std((out - truth)[50:]))
    assert sd == pytest.approx(_steady_state_sd(4e-19, 1.58e-18, 1.6**2), rel=0.15)
    assert np.std(np.diff(out[50:], 2)) < 0.5 * np.std(np.diff(z[50:], 2))
    assert sm.r == pytest.approx(1.6**2, rel=0.35)


def test_base_clock_smoother_follows_a_clean_clock_and_restarts_on_a_millisecond_jump():
    """GIVEN a clean carried clock (a modern station: its averaged code noise ~0.05 m) THEN the
    smoothed clock stays within 0.3 m of it after its start (the crystal's wander against the
    0.1 m noise floor); GIVEN the station's own 1 ms clock jump (299.8 km) THEN the filter
    restarts on it at once (the corrections never see a 300 km transient)."""
    rng = np.random.default_rng(7)
    truth = _crystal(200, 8)
    z = truth + rng.normal(0.0, 0.05, truth.size)
    z[120:] += C_MPS * 1e-3
    sm = BaseClockSmoother(4e-19, 1.58e-18)
    out = np.array([sm.update(float(k), float(zk)) for k, zk in enumerate(z)])
    assert np.max(np.abs(out - z)[30:]) < 0.3
    assert sm.restarts == 1 and abs(out[120] - z[120]) < 1.0


def test_one_satellite_step_does_not_leak_into_the_carried_clock():
    # GIVEN 6 satellites whose deltas move with the clock, then one of them steps by 30 m
    carry = BaseClockCarry()
    c0 = carry.update({p: 10.0 + 0.1 * p for p in range(1, 7)})
    raw = {p: 12.0 + 0.1 * p for p in range(1, 7)}
    raw[3] += 30.0
    # WHEN the clock is carried
    c1 = carry.update(raw)
    # THEN it moves by the common 2 m only (the step set aside: 5 robust sigmas), and the
    # stepped satellite re-joins with its new offset (no step at the next epoch either)
    assert c1 - c0 == pytest.approx(2.0, abs=1e-9)
    assert carry.rejoined == 1
    raw2 = {p: v + 1.0 for p, v in raw.items()}
    assert carry.update(raw2) - c1 == pytest.approx(1.0, abs=1e-9)
    assert not robust_inliers(np.array([2.0, 2.0, 32.0, 2.0, 2.0, 2.0]))[2]


def test_correction_rate_predicts_a_linear_correction_and_its_variance_grows_with_age():
    # GIVEN a correction drifting 0.4 m/s (1994 SA's typical rate) with 0.3 m white noise
    rng = np.random.default_rng(3)
    rates = CorrectionRates()
    out = {}
    for k in range(10):
        out = rates.update(100.0 + k, {5: 0.4 * k + rng.normal(0, 0.3)}, {5: 17})
    slope, var = out[5]
    # THEN the 10-epoch fit gives the rate within 4 of its own sigmas, and that sigma is the
    # least-squares one, s / sqrt(sum (t - t_mean)^2) = 0.3 / sqrt(82.5) ~ 0.033 m/s, within
    # the chi-square(8) spread of s (0.1 % .. 99.9 % quantiles: x 0.35 .. x 1.85)
    assert abs(slope - 0.4) < 4.0 * math.sqrt(var)
    assert 0.35 * 0.033 < math.sqrt(var) < 1.85 * 0.033
    # AND a new IODE restarts the series (no rate across an ephemeris change)
    assert 5 not in rates.update(110.0, {5: 4.0}, {5: 18})



def test_sigma_model_follows_do229_and_grows_with_age_and_baseline():
    m = DgpsSigmaModel()
    el = np.radians([10.0, 45.0, 85.0])
    rover = np.array([6378137.0 + 300.0, 0.0, 0.0])
    base = np.array([6378137.0, 0.0, 0.0])
    s0 = m.sigma_m(np.zeros(3), el, el, np.zeros(3), rover, None)
    # GIVEN no receiver noise, no age, no baseline: DO-229 airborne multipath (J.2.4) and the
    # GBAS GAD-B ground curve (DO-253)
    mp = 0.13 + 0.53 * np.exp(-np.degrees(el) / 10.0)
    gad = np.sqrt((0.16 + 1.07 * np.exp(-np.degrees(el) / 15.5)) ** 2 + 0.08**2)
    assert s0 == pytest.approx(np.sqrt(mp**2 + gad**2), rel=1e-12)
    # THEN age and a baseline with a height difference only add
    s_age = m.sigma_m(np.zeros(3), el, el, np.full(3, 0.2**2), rover, None)
    s_base = m.sigma_m(np.zeros(3), el, el, np.zeros(3), rover, base)
    assert np.all(s_age > s0) and np.all(s_base > s0)
    assert s_age == pytest.approx(np.sqrt(s0**2 + 0.04), rel=1e-12)
    # AND the receiver noise counts twice (rover and station alike), white; the rest correlated
    tot, corr = m.components(np.full(3, 0.3), el, el, np.zeros(3), rover, None)
    assert tot == pytest.approx(np.sqrt(s0**2 + 2 * 0.09), rel=1e-12)
    assert corr == pytest.approx(s0, rel=1e-12)
