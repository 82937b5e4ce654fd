"""DGPS corrections (the seed's DELTAS, III.A-B): common errors cancel, the base clock does not step
the corrections, stale corrections drop to standalone visibly, only over-the-air ephemerides are
used.  References: seed III.B (the differential correction removes errors common to both
receivers: SA, ephemeris, atmosphere); RTCM 1004's 0.02 m pseudorange LSB (DF011) bounds what is
left in a noise-free simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from archytas.contracts.rtcm3 import RtcmDecoder
from archytas.contracts.ubx import UbxDecoder
from nav_computer.core import NavComputer
from nav_computer.dgps import DgpsCorrector
from nav_computer.output import TangentPlane
from nav_computer.tuning import default_params
from tests.helpers.nav_wiresim import FakeEstimator, WireSim, feed, scenario


def _corrector(sim, t, **kw) -> DgpsCorrector:
    dec = RtcmDecoder()
    d = DgpsCorrector(atmosphere=None, ref_week=int(sim.t0 // 604800), **kw)
    d.on_station(dec.feed(sim.station_frame()))
    for f in sim.ephemeris_frames(t):
        d.on_ephemeris(dec.feed(f))
    return d


def _residuals(epoch, rx):
    """Corrected pseudorange minus the geometric range from the true position, per satellite."""
    return np.array([s.pseudorange_m - np.linalg.norm(s.sat_pos_ecef_m - rx) for s in epoch.sats])


def test_corrections_cancel_errors_common_to_both_receivers():
    # GIVEN rover and base pseudoranges sharing a 30 m SA-like error per satellite, each with its
    # own clock (kilometre-level offsets, drifting)
    sim = WireSim(scenario())
    t = sim.t0 + 3.0
    d = _corrector(sim, t)
    d.on_base_obs(RtcmDecoder().feed(sim.base_obs_frame(t)), t)
    rawx = UbxDecoder().feed(sim.rawx_frame(t))
    rx = sim.pos_ecef(t)
    # WHEN the rover epoch is corrected
    ep = d.correct(rawx, t, rx)
    # THEN what is left is one constant for every satellite (the clock difference, an estimator
    # state): spread across satellites below the 1004 quantisation (0.02 m LSB)
    assert ep.differential and ep.correction_age_s == pytest.approx(0.0, abs=1e-9)
    res = _residuals(ep, rx)
    assert len(res) >= 6
    assert np.ptp(res) < 0.03
    # ... while the same epoch standalone keeps the common error (control: tens of metres)
    d2 = _corrector(sim, t, use_dgps=False)
    ep2 = d2.correct(rawx, t, rx)
    assert not ep2.differential
    assert np.ptp(_residuals(ep2, rx)) > 10.0


def test_base_clock_is_carried_across_a_satellite_set_change():
    # GIVEN two base epochs 1 s apart; in case B one satellite is missing from the second epoch
    sim = WireSim(scenario())
    t1, t2 = sim.t0 + 1.0, sim.t0 + 2.0
    dec = RtcmDecoder()
    o1 = dec.feed(sim.base_obs_frame(t1))
    o2 = dec.feed(sim.base_obs_frame(t2))
    from dataclasses import replace

    d = _corrector(sim, t1)
    d.on_base_obs(o1, t1)
    a = d.on_base_obs(o2, t2)
    mean = np.mean(list(a.raw_delta_m.values()))
    worst = max(a.raw_delta_m, key=lambda p: abs(a.raw_delta_m[p] - mean))
    # WHEN case B's second epoch lacks the satellite whose error is furthest from the mean
    o2b = replace(o2, sats=tuple(s for s in o2.sats if s.prn != worst))
    d = _corrector(sim, t1)
    d.on_base_obs(o1, t1)
    b = d.on_base_obs(o2b, t2)
    common = sorted(set(a.delta_m) & set(b.delta_m))
    # THEN the corrections of the remaining satellites hardly move (< 0.2 m; they differ only by
    # the dropped satellite's share of the mean change) ...
    diff = max(abs(a.delta_m[p] - b.delta_m[p]) for p in common)
    assert diff < 0.2
    # ... where re-removing the mean every epoch would have stepped them by its share of the
    # common error (independent computation: metres)
    naive_a = np.mean(list(a.raw_delta_m.values()))
    naive_b = np.mean(list(b.raw_delta_m.values()))
    assert abs(naive_a - naive_b) > 1.0


def test_satellites_without_an_over_the_air_ephemeris_are_not_used():
    sim = WireSim(scenario())
    t = sim.t0 + 1.0
    dec = RtcmDecoder()
    d = DgpsCorrector(atmosphere=None, ref_week=int(sim.t0 // 604800))
    d.on_station(dec.feed(sim.station_frame()))
    rawx = UbxDecoder().feed(sim.rawx_frame(t))
    visible = sorted(m.sv_id for m in rawx.meas)
    # GIVEN ephemerides for all visible satellites but one
    for f in sim.ephemeris_frames(t):
        m = dec.feed(f)
        if m.prn != visible[0]:
            d.on_ephemeris(m)
    d.on_base_obs(dec.feed(sim.base_obs_frame(t)), t)
    # WHEN the rover epoch is corrected
    ep = d.correct(rawx, t, sim.pos_ecef(t))
    # THEN that satellite is absent and counted
    assert visible[0] not in [s.prn for s in ep.sats]
    assert len(ep.sats) == len(visible) - 1
    assert d.stats.sats_no_ephemeris == 1


def test_stale_corrections_drop_to_standalone_visibly(tmp_path):
    # GIVEN a base that stops transmitting at 5 s, corrections limited to 10 s of age
    sc = scenario()
    sim = WireSim(sc)
    nav, est = default_params(sc)
    from dataclasses import replace

    nav = replace(nav, dgps_max_age_s=10.0)
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    fe = FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef)
    nc = NavComputer(sc, "fake", tmp_path, estimator=fe, nav_params=nav, est_config=est)
    # WHEN 20 s are flown
    feed(nc, sim.wires(20.0, base_until_s=5.0))
    nc.finish()
    # THEN epochs up to 15 s are DGPS (age <= 10 s), later ones standalone, and the change is
    # an event (STATUSTEXT on MAVLink) at the first standalone epoch
    ages = {round(e.t_s - sim.t0): (e.differential, e.correction_age_s) for e in fe.epochs}
    assert ages[15][0] and ages[15][1] == pytest.approx(10.0, abs=1e-6)
    assert not ages[16][0]
    assert all(not ages[k][0] for k in range(16, 21))
    lost = [e for e in nc.events if e["kind"] == "mode:dgps->standalone"]
    assert len(lost) == 1 and lost[0]["sim_t_s"] == pytest.approx(16.0, abs=1e-6)
    assert "DGPS lost" in lost[0]["text"]
    rows = nc.files.nav_path.read_text().splitlines()[1:]
    flags = {round(float(r.split(",")[0]) - sim.t0, 2): r.split(",")[-1] for r in rows}
    # (standalone on the 1994 profile, sigma 6 m: the protection levels exceed GBAS CAT I, so
    # the integrity alarm flags join it)
    assert flags[15.5] == "dgps" and "standalone" in flags[16.5].split("|")
    assert nc.dgps.stats.rover_epochs_standalone == 5
    assert nc.dgps.stats.max_age_used_s == pytest.approx(10.0, abs=1e-6)
    assert not math.isnan(nc.report()["dgps"]["max_age_used_s"])
