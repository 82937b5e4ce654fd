"""Single-differenced carrier for RTK (``nav_computer.dgps.carrier``): what the double difference
holds, the station's DF012 roll-over and lock-time arcs, the rover's arcs from its RXM-RAWX
flags, and the fix type on MAVLink.  References: RTCM 10403.3 DF012 (phaserange - pseudorange,
0.5 mm LSB, +-262 m, 1500-cycle roll-over) and DF013 (lock-time indicator); u-blox M8 interface
description, RXM-RAWX trkStat (cpValid, halfCyc, subHalfCyc) and locktime; MAVLink
GPS_FIX_TYPE."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav2

from archytas.contracts.rtcm3 import PHASE_ROLLOVER_M, RtcmDecoder
from archytas.contracts.ubx import RawxMeasurement, UbxDecoder
from nav_computer.dgps import DgpsCorrector
from nav_computer.dgps.carrier import BaseCarrierTrack, RoverCarrierArcs
from nav_computer.estimators.hatch import L1_WAVELENGTH_M
from tests.helpers.nav_wiresim import WireSim, scenario


def _corrected(sim, t):
    dec = RtcmDecoder()
    d = DgpsCorrector(atmosphere=None, ref_week=int(sim.t0 // 604800))
    d.on_station(dec.feed(sim.station_frame()))
    for f in sim.ephemeris_frames(t):
        d.on_ephemeris(dec.feed(f))
    d.on_base_obs(dec.feed(sim.base_obs_frame(t - 1.0)), t - 1.0)  # one epoch of age
    d.on_base_obs(dec.feed(sim.base_obs_frame(t)), t)
    return d.correct(UbxDecoder().feed(sim.rawx_frame(t)), t, sim.pos_ecef(t))


def test_double_difference_is_range_plus_whole_cycles():
    # GIVEN rover and station carriers sharing a 30 m common error per satellite, each receiver
    # with its own clock and its own integers (noiseless wires)
    sim = WireSim(scenario(), carrier=True)
    t = sim.t0 + 5.0
    ep = _corrected(sim, t)
    rx = sim.pos_ecef(t)
    sats = [s for s in ep.sats if s.carrier_sd_m is not None]
    assert len(sats) >= 6
    rng = np.array([np.linalg.norm(s.sat_pos_ecef_m - rx) for s in sats])
    sd = np.array([s.carrier_sd_m for s in sats])
    # THEN sd_i - sd_r - (rho_i - rho_r) is a whole number of cycles (clocks and the common
    # error cancel), within what this sim leaves: it measures at true time while the
    # corrector places satellites at tag - b (b = 1234.5 m and -987 m of clock: 4.1 / 3.3 us x
    # range rates up to 900 m/s -> 4 mm per receiver, 15 mm on a double difference) and the
    # 1004 phase LSB (DF012 0.5 mm)
    dd = ((sd - sd[0]) - (rng - rng[0])) / L1_WAVELENGTH_M
    assert np.abs(dd - np.round(dd)).max() * L1_WAVELENGTH_M < 0.015
    # AND the integers are the two receivers' (rover 1000 p, station 700 p - 5, per PRN p),
    # modulo the 1500 cycles DF012 rolls the station's phaserange by (its 1332+ m offset from
    # the pseudorange exceeds DF012's +-262 m)
    prns = np.array([s.prn for s in sats])
    rest = np.round(dd).astype(int) - 300 * (prns - prns[0])
    np.testing.assert_array_equal(rest % 1500, 0)
    # AND one arc per satellite, sigmas positive
    assert len({s.carrier_arc for s in sats}) == len(sats)
    assert all(s.carrier_sd_sigma_m > 0.0 for s in sats)


def test_unresolved_half_cycle_gives_no_carrier_for_rtk():
    arcs = RoverCarrierArcs()
    m = RawxMeasurement(0, 5, 2e7, 1e8, 0.0, 45, 1000, True, True, False)
    # GIVEN the carrier valid but its half cycle not yet resolved (halfCyc 0)
    assert arcs.arc(m) is None
    # WHEN the receiver resolves it THEN the carrier is usable, on a new arc
    a1 = arcs.arc(RawxMeasurement(0, 5, 2e7, 1e8, 0.0, 45, 2000, True, True, True))
    assert a1 is not None
    # AND the same arc while the lock time grows; a new one when it restarts or when half a
    # cycle is subtracted (subHalfCyc changes)
    assert arcs.arc(RawxMeasurement(0, 5, 2e7, 1e8, 0.0, 45, 3000, True, True, True)) == a1
    a2 = arcs.arc(RawxMeasurement(0, 5, 2e7, 1e8, 0.0, 45, 100, True, True, True))
    assert a2 is not None and a2 != a1
    a3 = arcs.arc(RawxMeasurement(0, 5, 2e7, 1e8, 0.0, 45, 200, True, True, True, True))
    assert a3 is not None and a3 != a2
    # AND an invalid carrier has none
    assert arcs.arc(RawxMeasurement(0, 5, 2e7, 0.0, 0.0, 45, 0, True, False, False)) is None


def test_station_rollover_undone_and_lock_arcs():
    tr = BaseCarrierTrack()
    # GIVEN a satellite whose phaserange - pseudorange crosses DF012's range: the station rolls
    # it by 1500 cycles (RTCM 10403.3 DF012)
    a = tr.update(0.0, {5: 10.0}, {5: 261.0}, {5: 100.0})[5]
    b = tr.update(1.0, {5: 10.02 - PHASE_ROLLOVER_M}, {5: 261.02 - PHASE_ROLLOVER_M},
                  {5: 101.0})[5]
    # THEN the phase term stays continuous (the 1500 cycles undone), same arc, rate 2 cm/s
    assert b.phi_m == pytest.approx(10.02, abs=1e-9) and b.arc == a.arc
    assert b.rate_mps == pytest.approx(0.02, abs=1e-9) and tr.rollovers == 1
    # AND a station clock jump (phase and code alike) is not a roll-over
    c = tr.update(2.0, {5: 10.04 - PHASE_ROLLOVER_M + 299_792.458},
                  {5: 261.04 - PHASE_ROLLOVER_M}, {5: 102.0})[5]
    assert c.arc == a.arc and tr.rollovers == 1
    # AND a lock-time indicator lower than before is a loss of lock: a new arc
    d = tr.update(3.0, {5: 50.0}, {5: 200.0}, {5: 1.0})[5]
    assert d.arc != a.arc and d.rate_mps == 0.0
    # AND a satellite missing for an epoch comes back on a new arc
    tr.update(4.0, {}, {}, {})
    e = tr.update(5.0, {5: 50.0}, {5: 200.0}, {5: 10.0})[5]
    assert e.arc != d.arc


@pytest.mark.parametrize("flag,fix", [("rtk_fixed", mav2.GPS_FIX_TYPE_RTK_FIXED),
                                      ("rtk_float", mav2.GPS_FIX_TYPE_RTK_FLOAT),
                                      (None, mav2.GPS_FIX_TYPE_DGPS)])
def test_gps_raw_fix_type_from_the_rtk_state(flag, fix):
    from archytas.frames import TangentPlane, ecef_to_geodetic
    from nav_computer.status import gps_raw
    from nav_computer.types import GnssEpoch, NavSolution

    # GIVEN a DGPS epoch and a solution flagged by the rtk estimator (or not)
    sim = WireSim(scenario(), carrier=True)
    t = sim.t0 + 5.0
    ep = _corrected(sim, t)
    assert isinstance(ep, GnssEpoch)
    sol = NavSolution(t, sim.pos_ecef(t), np.zeros(3), 0.0, 0.0, 0.0, np.eye(3), np.eye(3),
                      flags=frozenset({"dgps"} | ({flag} if flag else set())),
                      sats_used=tuple(s.prn for s in ep.sats))
    lat, lon, alt = ecef_to_geodetic(sim.pos_ecef(sim.t0))
    plane = TangentPlane(float(lat), float(lon), float(alt))
    # THEN GPS_RAW_INT's fix type is the estimator's RTK state (DGPS without one)
    assert gps_raw(ep, sol, None, plane, 1.0).fix_type == fix
