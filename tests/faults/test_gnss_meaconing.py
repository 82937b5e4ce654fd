"""The ``meaconing`` fault inside the receiver: the real signals received elsewhere, rebroadcast.

Reference: the fault's definition (contracts.faults, gnss_effects docstring): the victim measures
what a receiver at the meaconer's antenna would, plus the path meaconer -> victim and the
meaconer's delay, on code and carrier alike, with the Doppler of that path's rate.  The
independent reference is a second receiver of the same scenario and role (the same clock, the
same common errors) standing at the meaconer's antenna; both have their random noise switched
off (code, carrier, Doppler sigma 0: profile overrides), so the two differ by the fault's terms
only.  Tolerance: the satellites move during the extra delay (range rate <= 900 m/s x 12 us =
1.1 cm on the code; 1e-3 Hz on the Doppler)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from archytas.faults import FaultBoard, rng_for
from archytas.frames import C_MPS, geodetic_to_ecef
from archytas.gnss.ephemeris import L1_WAVELENGTH_M
from archytas.gnss.receiver import Receiver
from archytas.scenario import Fault
from tests.faults.test_gnss_faults import CONS, T0, by_prn, rover_state, scenario

QUIET = {"code_sigma_m": 0.0, "carrier_sigma_m": 0.0, "doppler_sigma_hz": 0.0}
M_LAT, M_LON, M_ALT = 45.02, 45.0, 50.0  # 2.2 km north of the rover's track, 250 m lower
DELAY_US = 5.0


def _meacon(start_s=3.0, dur_s=5.0):
    return Fault("gps_receiver", "meaconing", start_s, dur_s,
                 {"lat_deg": M_LAT, "lon_deg": M_LON, "alt_m": M_ALT, "delay_us": DELAY_US})


def test_given_a_meaconer_when_the_rover_measures_then_it_ranges_from_the_meaconer_plus_the_path():
    # GIVEN a meaconer 2.2 km north of the track, 5 us delay, from t = 3 s for 5 s; WHEN the
    # victim (flying east at 50 m/s) and a reference receiver at the meaconer's antenna measure;
    # THEN during the fault the victim sees the meaconer's sky, each pseudorange is the
    # reference's + |meaconer - victim| + c x 5 us, each Doppler the reference's minus that
    # path's rate / lambda, its fix sits on the meaconer's (its clock late by the path), every
    # arc restarts at the capture and again at the release; outside it, a clean twin's numbers
    sc = scenario(_meacon())
    victim = Receiver.from_scenario("rover", sc, constellation=CONS, **QUIET)
    victim.attach_faults(FaultBoard("gps_receiver", sc), rng_for(sc, "gps_receiver", "gnss_faults"))
    clean = Receiver.from_scenario("rover", scenario(), constellation=CONS, **QUIET)
    ref = Receiver.from_scenario("rover", scenario(), constellation=CONS, **QUIET)
    pm = geodetic_to_ecef(math.radians(M_LAT), math.radians(M_LON), M_ALT)
    for t in range(11):
        pos, vel = rover_state(float(t))
        v = victim.epoch(T0 + t, pos, vel)
        c = clean.epoch(T0 + t, pos, vel)
        r = ref.epoch(T0 + t, pm, (0.0, 0.0, 0.0), math.radians(M_LAT), math.radians(M_LON), M_ALT)
        mv, mc, mr = by_prn(v), by_prn(c), by_prn(r)
        if not 3 <= t < 8:
            assert {k: m.pr_m for k, m in mv.items()} == {k: m.pr_m for k, m in mc.items()}, t
            if t == 8:
                assert all(m.locktime_ms == 0 for m in mv.values())  # the real signals again
            continue
        assert set(mv) == set(mr), t
        d = np.asarray(pos) - pm
        dist = float(np.linalg.norm(d))
        extra = dist + C_MPS * DELAY_US * 1e-6
        rate = float(d @ np.asarray(vel)) / dist
        for k in mv:
            assert mv[k].pr_m - mr[k].pr_m == pytest.approx(extra, abs=0.011), (t, k)
            assert mv[k].do_hz - mr[k].do_hz == pytest.approx(-rate / L1_WAVELENGTH_M, abs=1e-3)
        assert np.allclose(v.fix.pos_ecef_m, r.fix.pos_ecef_m, atol=0.05)
        assert v.fix.clock_bias_m - r.fix.clock_bias_m == pytest.approx(extra, abs=0.05)
        if t == 3:
            assert all(m.locktime_ms == 0 for m in mv.values())  # captured: reacquired
    assert 2100.0 < float(np.linalg.norm(np.asarray(rover_state(3.0)[0]) - pm)) < 2400.0
