"""The carrier phase as a receiver reports it (archytas.gnss.receiver, modern profile): the
half-cycle ambiguity and its resolution at the navigation preamble (IS-GPS-200 subframe timing),
slips of each kind restarting the lock time, the phase wind-up (Wu et al. 1993) and the Sun it
needs, a Doppler consistent with the phase, and what the wires carry (RXM-RAWX trkStat through
pyubx2, the station's 1004 / MSM)."""

import datetime as dt
import math

import numpy as np
import pytest

from archytas.contracts import rtcm3, ubx
from archytas.gnss.ephemeris import L1_WAVELENGTH_M as LAM
from archytas.gnss.receiver import Receiver, station_ecef
from archytas.gnss.windup import PhaseWindup, sun_ecef_m
from archytas.gpstime import GPSTime
from archytas.scenario import load_scenario
from emulators.reference_station.node import BaseRtcmEncoder

SC = load_scenario("approach")
ST = SC.reference_station
POS = station_ecef(ST.lat_deg, ST.lon_deg, ST.alt_m)
T0 = SC.time.start_gps.seconds


def _run(n_epochs: int, seed: int = 7, **over):
    sc = SC if seed == SC.seed else SC.__class__(**{**SC.__dict__, "seed": seed})
    rx = Receiver.from_scenario("reference", sc, **over)
    eps = [rx.epoch(T0 + i, POS, (0, 0, 0), math.radians(ST.lat_deg), math.radians(ST.lon_deg),
                    ST.alt_m) for i in range(n_epochs)]
    return rx, eps


def _offsets(ep) -> dict[int, float]:
    """cp minus the true phase (cycles): the ambiguity + half cycle + PLL noise and carrier
    multipath (< 0.02 cycles here)."""
    tr = ep.truth
    ph = (tr.range_m + tr.rx_clock_m - tr.sat_clock_m + tr.tropo_m + tr.sa_m - tr.iono_m
          + 0.01 * tr.multipath_m) / LAM
    return {m.prn: m.cp_cycles - ph[j] for j, m in enumerate(ep.meas)}


def _frac(x: float) -> float:
    return x - math.floor(x + 0.5)  # in [-0.5, 0.5)


def test_half_cycle_open_until_the_first_preamble():
    """halfCyc clear until the first subframe start (whole 6 s of GPS time) after bit sync (1 s),
    plus TLM and HOW (1.2 s): 2.2-8.2 s after lock; before it the phase is off by 0 or 1/2 cycle,
    after it by a whole number of cycles, subHalfCyc saying whether 1/2 was subtracted.
    Tolerance 0.06 cycles: 4 sigma of the PLL jitter at the lowest C/N0 here."""
    n_half = n_tracks = 0
    for seed in range(20):
        _, eps = _run(12, seed=seed, slip_rate_per_s=0.0, windup_on=False)
        resolve = math.ceil((T0 + 1.0) / 6.0) * 6.0 + 1.2
        assert 2.2 <= resolve - T0 <= 8.2
        first = _offsets(eps[0])
        for ep in eps:
            off = _offsets(ep)
            for m in ep.meas:
                assert m.half_cyc == (ep.t_gps_s >= resolve)
                f = _frac(off[m.prn])
                if not m.half_cyc:
                    assert not m.sub_half_cyc
                    assert min(abs(f), 0.5 - abs(f)) < 0.06
                else:
                    assert abs(f) < 0.06
                    h = abs(_frac(first[m.prn])) > 0.25  # the loop locked on the other half
                    assert m.sub_half_cyc == h
        n_tracks += len(first)
        n_half += sum(abs(_frac(v)) > 0.25 for v in first.values())
    # each half is equally likely: binomial 3 sigma
    assert abs(n_half / n_tracks - 0.5) < 3 * math.sqrt(0.25 / n_tracks)


def test_slips_restart_the_lock_time_and_have_their_size():
    """With slips made frequent (2 %/s per satellite): every change of the phase offset comes
    with a lock-time restart (an honest loss-of-lock indicator), and is +-1/2 cycle (halfCyc
    cleared), 1-5 whole cycles, or a new ambiguity; every restart is one of them."""
    rx, eps = _run(900, slip_rate_per_s=0.02, windup_on=False)
    seen = {"half": 0, "cycles": 0, "loss": 0}
    prev_off, prev = _offsets(eps[0]), eps[0]
    for ep in eps[1:]:
        off = _offsets(ep)
        pm = {m.prn: m for m in prev.meas}
        for m in ep.meas:
            if m.prn not in pm:
                continue
            d = off[m.prn] - prev_off[m.prn]
            q = pm[m.prn]
            restarted = m.locktime_ms < q.locktime_ms
            # a half-cycle resolution moves the phase by what it subtracts anew, without a slip
            if m.half_cyc and not q.half_cyc:
                d += 0.5 * (int(m.sub_half_cyc) - int(q.sub_half_cyc))
            if not restarted:
                assert abs(d) < 0.06, (m.prn, ep.t_gps_s, d)
                continue
            if abs(_frac(d)) > 0.44 and abs(d) < 0.6:
                seen["half"] += 1
                assert not m.half_cyc
            elif abs(_frac(d)) < 0.06 and 0.9 < abs(d) < 5.1:
                seen["cycles"] += 1
                assert m.half_cyc == q.half_cyc
            else:
                seen["loss"] += 1
        prev_off, prev = off, ep
    assert seen == rx.slips_by_kind
    assert sum(seen.values()) == rx.slips > 20
    assert seen["half"] > 0 and seen["cycles"] > 0 and seen["loss"] > 0


def test_doppler_consistent_with_the_phase():
    """Phase change over 1 s vs the mean of the two Dopplers: per satellite (the epoch's common
    part removed: the receiver clock's white frequency noise, TCXO, is common to all) within the
    Doppler noise, 0.05 Hz / sqrt(2) x 4 sigma; the common part below 0.8 cycles (TCXO, S1 =
    1e-20 s: 1e-10 s of white-frequency clock noise per second = 0.16 cycles sigma, 5 sigma)."""
    _, eps = _run(300, slip_rate_per_s=0.0)
    res, common = [], []
    for a, b in zip(eps, eps[1:], strict=False):
        if b.clk_reset:
            continue
        pa = {m.prn: m for m in a.meas}
        r = np.array([(m.cp_cycles - pa[m.prn].cp_cycles) + (m.do_hz + pa[m.prn].do_hz) / 2
                      for m in b.meas if m.prn in pa and m.half_cyc == pa[m.prn].half_cyc])
        if len(r) < 2:
            continue  # the epoch the half cycles are resolved: every phase moved
        common.append(r.mean())
        res.extend(r - r.mean())
        # sign: the phase grows with the range, the Doppler is minus the range rate
        rr = b.truth.range_m - np.array([a.truth.range_m[[m.prn for m in a.meas].index(p)]
                                         if p in pa else np.nan for p in [m.prn for m in b.meas]])
        for m, d in zip(b.meas, rr, strict=True):
            if m.prn in pa and abs(d) > 100:
                assert np.sign(m.cp_cycles - pa[m.prn].cp_cycles) == np.sign(d)
                assert np.sign(m.do_hz) == -np.sign(d)
    res = np.asarray(res)
    assert np.abs(res).max() < 4 * 0.05
    assert res.std() < 0.05
    assert np.abs(common).max() < 0.8


def test_windup_one_cycle_per_turn_of_the_antenna():
    """A satellite at the zenith: turning the receiving antenna about its boresight by an angle
    changes the wind-up by angle / 360 deg (Wu et al. 1993: one cycle per turn), to 1e-9."""
    lat, lon = math.radians(ST.lat_deg), math.radians(ST.lon_deg)
    up = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
    sat = POS + 2.02e7 * up
    w = PhaseWindup()
    vals = [w.cycles(T0, np.array([5]), sat[None, :], POS, lat, lon,
                     (0.0, 0.0, math.radians(yaw)))[0] for yaw in range(0, 721, 10)]
    d = np.abs(np.array(vals) - vals[0])
    assert d == pytest.approx(np.arange(0, 721, 10) / 360.0, abs=1e-9)


def test_station_windup_is_smooth_and_small():
    """A fixed antenna: wind-up follows the satellite's motion, continuous from epoch to epoch
    (< 0.01 cycle per second here) and bounded by a fraction of a cycle over 10 minutes."""
    _, eps = _run(600, slip_rate_per_s=0.0)
    _, eps0 = _run(600, slip_rate_per_s=0.0, windup_on=False)
    for j, m in enumerate(eps[0].meas):
        w = np.array([ep.meas[j].cp_cycles - ep0.meas[j].cp_cycles
                      for ep, ep0 in zip(eps, eps0, strict=True)
                      if len(ep.meas) > j and ep.meas[j].prn == m.prn])
        assert np.abs(np.diff(w)).max() < 0.01
        assert np.ptp(w) < 0.5


@pytest.mark.parametrize("utc, decl_deg, subsolar_lon_deg", [
    # USNO: June solstice 2026-06-21 08:24 UTC, March equinox 2026-03-20 14:46 UTC; subsolar
    # longitude = (12 h - UT - E) x 15 deg/h, E the equation of time (-1.6 min, -7.5 min)
    (dt.datetime(2026, 6, 21, 8, 24, tzinfo=dt.UTC), 23.436, 54.0 + 0.4),
    (dt.datetime(2026, 3, 20, 14, 46, tzinfo=dt.UTC), 0.0, -41.5 + 1.9),
])
def test_sun_position(utc, decl_deg, subsolar_lon_deg):
    """Montenbruck & Gill's low-precision Sun to 0.05 deg in declination, 0.3 deg in longitude."""
    s = sun_ecef_m(GPSTime.from_utc(utc).seconds)
    assert math.degrees(math.asin(s[2] / np.linalg.norm(s))) == pytest.approx(decl_deg, abs=0.05)
    assert math.degrees(math.atan2(s[1], s[0])) == pytest.approx(subsolar_lon_deg, abs=0.3)
    assert np.linalg.norm(s) == pytest.approx(1.496e11, rel=0.02)


def test_rawx_trkstat_bits_through_pyubx2():
    """u-blox M8/F9 interface description, RXM-RAWX trkStat: bit 0 prValid, 1 cpValid, 2
    halfCyc (half cycle valid), 3 subHalfCyc (half cycle subtracted from phase)."""
    from pyubx2 import UBXReader

    for half, sub in ((False, False), (True, False), (True, True)):
        m = ubx.RawxMeasurement(0, 7, 2.1e7, 1.1e8, -1000.0, 45, 5000, True, True, half, sub)
        f = ubx.encode_rawx(ubx.RawxEpoch(100.0, 2423, 18, False, (m,)))
        p = UBXReader.parse(f)
        assert (p.prValid_01, p.cpValid_01, p.halfCyc_01, p.subHalfCyc_01) == (1, 1, half, sub)
        got = ubx.UbxDecoder().feed(f).meas[0]
        assert (got.half_cyc, got.sub_half_cyc) == (half, sub)


def test_station_messages_carry_the_half_cycle_honestly():
    """1004 has no half-cycle indicator: an unresolved phase goes out invalid; MSM7 sends it with
    DF420 set and the receiver's own lock time; both resolved after the first preamble."""
    rx = Receiver.from_scenario("reference", SC)
    rx2 = Receiver.from_scenario("reference", SC)
    e1004 = BaseRtcmEncoder(rx, ST, observations="1004")
    emsm = BaseRtcmEncoder(rx2, ST, observations="msm7")
    resolve = math.ceil((T0 + 1.0) / 6.0) * 6.0 + 1.2
    for i in range(12):
        t = T0 + i
        args = (POS, (0, 0, 0), math.radians(ST.lat_deg), math.radians(ST.lon_deg), ST.alt_m)
        f1 = e1004.frames(rx.epoch(t, *args))
        f2 = emsm.frames(rx2.epoch(t, *args))
        types2 = [rtcm3.message_type(f) for f in f2]
        if i == 0:
            assert types2[:2] == [1006, 1033] and 1005 not in types2
            assert rtcm3.message_type(f1[0]) == 1005
        o1 = rtcm3.RtcmDecoder().feed(f1[-1])
        o2 = rtcm3.RtcmDecoder().feed(f2[-1])
        assert o2.msg_type == 1077
        for s1, s2 in zip(o1.sats, o2.sats, strict=True):
            open_half = t < resolve
            assert (s1.phaserange_m is None) == open_half
            assert s2.phaserange_m is not None and s2.half_cycle == open_half
            assert s2.lock_time_s <= i + 1e-9 and s2.phaserange_rate_mps is not None
