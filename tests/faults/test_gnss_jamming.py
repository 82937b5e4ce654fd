"""The ``jamming`` fault inside the receiver: C/N0, tracking-loop noise and loss of lock.

References (archytas/gnss/tracking.py docstring):
- effective C/N0 under interference, (C/N0)_eff = 1 / (1/(C/N0) + (J/S)/(Q Rc)), Rc 1.023e6 chip/s
  (Kaplan & Hegarty, Understanding GPS 2nd ed., ch. 9), evaluated here by hand for one case and
  recomputed independently in numpy for the receiver's satellites;
- the carrier loop's lock threshold, 1-sigma thermal jitter 15 deg (3 sigma <= 45 deg, Kaplan &
  Hegarty ch. 5), recomputed here by bisection of the PLL jitter formula;
- reacquisition 7 dB above the threshold (u-blox NEO-M8 data sheet: -160 vs -167 dBm).

Method as tests/faults/test_gnss_faults.py: twin receivers, one with the fault; the jammer draws
nothing, so while no satellite is lost the twins' random draws are the same and the measured
C/N0 differs by exactly the jammer's drop (tolerance: float rounding, 1e-9 dB)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from archytas.gnss.errors import cn0_dbhz
from archytas.gnss.tracking import (
    CA_CHIP_RATE_HZ,
    dll_sigma_m,
    jammed_cn0_dbhz,
    pll_lock_threshold_dbhz,
    pll_sigma_m,
)
from archytas.scenario import Fault
from tests.faults.test_gnss_faults import by_prn, run, twin

DB_TOL = 1e-9


def _jam(start_s, dur_s, js_db, ramp=0.0, q=2.0, target="gps_receiver"):
    return Fault(target, "jamming", start_s, dur_s, {"js_db": js_db, "ramp_db_per_s": ramp, "q": q})


def test_effective_cn0_by_hand_and_the_lock_threshold_by_bisection():
    # 45 dB-Hz, broadband jammer (Q = 2) at J/S 40 dB:
    # 1 / (10^-4.5 + 10^4 / (2 x 1.023e6)) = 1 / (3.1623e-5 + 4.8876e-3) = 203.28 Hz = 23.081 dB-Hz
    assert jammed_cn0_dbhz(45.0, 1e4 / 2.0) == pytest.approx(23.081, abs=5e-4)
    assert jammed_cn0_dbhz(45.0, 0.0) == 45.0
    # a jammer 10 dB below the thermal floor (J/S such that (J/S)/(Q Rc) = 0.1 / (C/N0)): -0.41 dB
    term = 0.1 * CA_CHIP_RATE_HZ / 10 ** 4.5
    assert jammed_cn0_dbhz(45.0, term) == pytest.approx(45.0 - 10 * math.log10(1.1), abs=1e-9)
    # the threshold: where the PLL jitter (tracking.pll_sigma_m) is 15 deg, B 15 Hz, T 20 ms
    lo, hi = 10.0, 40.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        deg = math.degrees(float(pll_sigma_m(mid, 15.0, 0.02)) / 0.19029367 * 2 * math.pi)
        lo, hi = (mid, hi) if deg > 15.0 else (lo, mid)
    assert pll_lock_threshold_dbhz(15.0, 0.02) == pytest.approx(lo, abs=1e-6)
    assert 23.0 < lo < 25.0  # the textbook's "about 25 dB-Hz" for a 15 Hz PLL


@pytest.mark.parametrize("profile", ["modern", "thesis-1994"])
def test_given_a_mild_jammer_when_measured_then_cn0_falls_and_noise_grows_by_the_loops(profile):
    # GIVEN a broadband jammer at J/S 25 dB from t = 3 s for 3 s on the rover (no satellite lost:
    # 37.3 dB-Hz left of 45); WHEN the twins measure; THEN every satellite's C/N0 falls by
    # exactly its own drop, the code noise grows by the DLL jitter's ratio, and nothing after
    clean, bad, _ = twin("rover", _jam(3.0, 3.0, 25.0), profile=profile)
    p = bad.profile
    term = 10 ** 2.5 / 2.0
    for t, a, b in zip(range(9), run(clean, range(9)), run(bad, range(9)), strict=True):
        ma, mb = by_prn(a), by_prn(b)
        assert set(ma) == set(mb), t
        on = 3 <= t < 6
        for k in ma:
            nominal = float(cn0_dbhz(np.array([ma[k].elevation_rad]), p.cn0_zenith_dbhz,
                                     p.cn0_horizon_drop_db)[0])
            c_eff = -10 * math.log10(10 ** (-nominal / 10) + term / 1.023e6) if on else nominal
            assert mb[k].cno_dbhz - ma[k].cno_dbhz == pytest.approx(c_eff - nominal, abs=DB_TOL)
            args = (p.dll_bandwidth_hz, p.dll_spacing_chips, p.predetection_s)
            ratio = float(dll_sigma_m(c_eff, *args) / dll_sigma_m(nominal, *args))
            i_a = [m.prn for m in a.meas].index(k)
            assert b.truth.noise_m[i_a] == pytest.approx(ratio * a.truth.noise_m[i_a], rel=1e-9)
            if on:  # 1.7 dB off a 35 dB-Hz satellite, 7.7 dB off a 45 dB-Hz one
                assert c_eff < nominal - 1.5 and ratio > 1.2


def test_given_a_rising_jammer_when_measured_then_satellites_lost_weakest_first_then_back():
    # GIVEN J/S rising 2 dB/s from 20 dB at t = 2 s for 20 s (to 60 dB: every satellite under
    # the 23.8 dB-Hz threshold), then gone; WHEN the rover measures each second; THEN each
    # satellite is lost at the first epoch its effective C/N0 is under the threshold, in order
    # of nominal C/N0 (elevation), the epoch's count falls to 0, and after the jammer every one
    # comes back with its lock time restarted (a new ambiguity)
    clean, bad, _ = twin("rover", _jam(2.0, 20.0, 20.0, ramp=2.0), profile="modern")
    p = bad.profile
    thr = pll_lock_threshold_dbhz(p.pll_bandwidth_hz, p.predetection_s)
    times = range(30)
    eps_a, eps_b = run(clean, times), run(bad, times)
    lost_at: dict[int, int] = {}
    for t, a, b in zip(times, eps_a, eps_b, strict=True):
        seen = {m.prn for m in b.meas}
        for m in a.meas:
            if m.prn not in seen and m.prn not in lost_at:
                lost_at[m.prn] = t
        if 2 <= t < 22:
            js = 20.0 + 2.0 * (t - 2)
            nominal = cn0_dbhz(np.array([m.elevation_rad for m in a.meas]), p.cn0_zenith_dbhz,
                               p.cn0_horizon_drop_db)
            c_eff = -10 * np.log10(10 ** (-nominal / 10) + 10 ** (js / 10) / 2.0 / 1.023e6)
            want = {m.prn for m, c in zip(a.meas, c_eff, strict=True) if c >= thr}
            # lost ones stay lost until 7 dB above: while J/S rises, tracked = above threshold
            assert seen == want, (t, sorted(seen), sorted(want))
    assert len(lost_at) == len(eps_a[10].meas) and min(len(e.meas) for e in eps_b) == 0
    # weakest first: by the clean twin's nominal C/N0 at t = 2 (elevation order)
    el = {m.prn: m.elevation_rad for m in eps_a[2].meas}
    order = sorted(lost_at, key=lambda k: (lost_at[k], el[k]))
    assert [el[k] for k in order] == sorted(el[k] for k in order)
    after = by_prn(eps_b[25])
    assert set(after) == set(by_prn(eps_a[25]))
    assert all(m.locktime_ms <= 3000 for m in after.values())  # restarted at t = 22 s or later
    assert bad.jam_lock_losses == len(lost_at)


def test_given_the_station_jammed_then_the_rover_is_untouched():
    # GIVEN a jammer on the reference station; WHEN the rover measures; THEN it is bit-identical
    # to its clean twin (a receiver's fault reaches that receiver only)
    clean, bad, _ = twin("rover", _jam(1.0, 5.0, 50.0, target="reference_station"))
    for a, b in zip(run(clean, range(6)), run(bad, range(6)), strict=True):
        assert [(m.prn, m.pr_m, m.cno_dbhz) for m in a.meas] == \
            [(m.prn, m.pr_m, m.cno_dbhz) for m in b.meas]


def test_given_a_runtime_jamming_command_when_the_rover_node_runs_then_its_wire_shows_it():
    # GIVEN the rover node's own loop (no bus) and, at t = 1 s, the runtime command of
    # `archytas fault inject gps_receiver jamming js_db=34 ramp_db_per_s=3` from t = 3 s for 3 s
    # (34, 37, 40 dB at the epochs: the jammer dominates, so every satellite's effective C/N0
    # is within a dB of the others': 28.5-29.1, 25.8-26.1, then all under 23.8 dB-Hz); WHEN it
    # runs 9 s; THEN RXM-RAWX reports the effective C/N0 (RAWX cno: 1 dB-Hz LSB, so within 0.5 dB of
    # the clean twin minus the jammer's drop), only the satellites above the lock threshold, no
    # NAV-PVT 3-D fix while fewer than 4 are left, and the report counts the lock losses
    from archytas.contracts import ubx
    from archytas.contracts.faults import encode_command, inject, validate_fault
    from tests.faults.test_gnss_faults_nodes import T0, rawx_by_epoch, rover, ubx_msgs

    cmd = encode_command(inject(validate_fault("gps_receiver", "jamming", 3.0, 3.0,
                                               {"js_db": 34.0, "ramp_db_per_s": 3.0},
                                               fault_id="cli-jam")))

    def hook(emu, t):
        if t == 1.0:
            assert emu.board.submit(cmd)

    _, clean = rover(duration_s=9.0)
    emu, pub = rover(duration_s=9.0, hook=hook)
    c, j = rawx_by_epoch(clean), rawx_by_epoch(pub)
    p = emu.rx.profile
    thr = pll_lock_threshold_dbhz(p.pll_bandwidth_hz, p.predetection_s)
    kept = {}
    for e in range(10):
        term = 10 ** ((34.0 + 3.0 * (e - 3)) / 10) / 2.0
        mc = {m.sv_id: m for m in c[e].meas}
        mj = {m.sv_id: m for m in j[e].meas}
        if not 3 <= e < 6:
            if e < 3:
                assert mj == mc, e
            continue
        left = set()
        for sv, m in mc.items():
            eff = -10 * math.log10(10 ** (-m.cno_dbhz / 10) + term / 1.023e6)
            if eff >= thr + 1.0:  # clear of the threshold by more than the cno LSB and jitter
                left.add(sv)
                # the jammed cno = eff(true C/N0) + the same jitter draw as the twin's; eff taken
                # here at the twin's measured cno, whose jitter the jammer damps: 0.5 dB LSB +
                # 3.5 sigma of the profile's C/N0 jitter
                assert mj[sv].cno_dbhz == pytest.approx(eff, abs=0.5 + 3.5 * p.cn0_sigma_db)
            elif eff < thr - 1.0:
                assert sv not in mj
        assert left <= set(mj), e
        kept[e] = len(mj)
    assert kept[3] == kept[4] == len(c[3].meas) and kept[5] == 0  # all kept, then all lost
    pvt = {round(m.itow_ms / 1000.0 - T0 % 604_800): m for _, m in ubx_msgs(pub)
           if isinstance(m, ubx.NavPvt)}
    for e in (3, 4, 5):
        if len(j[e].meas) < 4:
            assert pvt[e].fix_type < 3
    assert emu.report()["jamming_lock_losses"] == len(c[5].meas)
    # after the jammer (t = 6 s) reacquired, new arcs: lock time restarted
    assert {m.sv_id for m in j[8].meas} == {m.sv_id for m in c[8].meas}
    assert all(m.locktime_ms <= 3000 for m in j[8].meas)
