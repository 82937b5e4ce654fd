"""The ``week_rollover`` fault: a receiver reporting the wrong GPS week, and the nav computer
that does not believe it.

References: IS-GPS-200 (the broadcast week is 10 bits: 1024 weeks, 19.6 years, the rollovers of
22 August 1999 and 6 April 2019); the u-blox M8 interface description (RXM-RAWX week, NAV-TIMEGPS
week, NAV-PVT date); the nav computer's rule (nav_computer/drivers/ubx.py docstring): a RAWX
whose week * 604800 + rcvTow is more than half a week from the wire's previous tag is taken in
the nearest week.  Reference values: the fault's definition and a clean twin (exact)."""

from __future__ import annotations

import datetime as dt

import pytest

from archytas.contracts import ubx
from archytas.scenario import Fault
from nav_computer.drivers.ubx import UbxDriver
from tests.faults.test_gnss_faults_nodes import T0, by_itow_epoch, rawx_by_epoch, rover
from tests.helpers.nav_wiresim import WireSim, run_nav, scenario, with_rawx

WEEK = int(T0 // 604_800)


@pytest.mark.parametrize("weeks", [-1024, 1024])
def test_given_a_week_rollover_when_the_rover_node_runs_then_its_week_and_date_are_off(weeks):
    # GIVEN the 1994 half-doublet rover (week 750) and a week_rollover of `weeks` from t = 3 s
    # for 3 s; WHEN its own loop runs 8 s; THEN RXM-RAWX and NAV-TIMEGPS report week - weeks
    # and NAV-PVT a date `weeks` weeks earlier in the fault -- except that no receiver reports a
    # week before the first era: 750 - 1024 < 0 is reported as the raw 10-bit week, 750;
    # everything else (time of week, measurements) as the clean twin's
    _, clean = rover(duration_s=8.0)
    _, pub = rover(Fault("gps_receiver", "week_rollover", 3.0, 3.0, {"weeks": weeks}),
                   duration_s=8.0)
    c, f = rawx_by_epoch(clean), rawx_by_epoch(pub)
    tc, tf = by_itow_epoch(clean, ubx.NavTimeGps), by_itow_epoch(pub, ubx.NavTimeGps)
    pc, pf = by_itow_epoch(clean, ubx.NavPvt), by_itow_epoch(pub, ubx.NavPvt)
    want_week = WEEK - weeks if WEEK - weeks >= 0 else WEEK % 1024
    for e in range(9):
        on = 3 <= e < 6
        assert f[e].week == (want_week if on else c[e].week) and c[e].week == WEEK
        assert f[e].rcv_tow_s == c[e].rcv_tow_s and f[e].meas == c[e].meas
        assert tf[e].week == (want_week if on else tc[e].week)
        shift = dt.timedelta(weeks=weeks if on else 0)
        day_c = dt.date(pc[e].year, pc[e].month, pc[e].day)
        assert dt.date(pf[e].year, pf[e].month, pf[e].day) == day_c - shift
        assert (pf[e].hour, pf[e].minute, pf[e].second) == (pc[e].hour, pc[e].minute, pc[e].second)


def _rawx_with_week(frame: bytes, dweek: int) -> bytes:
    return with_rawx(frame, week=ubx.UbxDecoder().feed(frame).week + dweek)


def test_given_rawx_weeks_off_when_the_driver_tags_them_then_the_time_of_week_is_kept():
    # GIVEN RAWX frames of consecutive seconds whose weeks are right, +1024, +2048, right; WHEN
    # the driver tags them; THEN every tag is the true time and two mismatches are counted
    sim = WireSim(scenario())
    drv = UbxDriver(sim.t0)
    tags = []
    for k, dweek in enumerate((0, 1024, 2048, 0)):
        t = sim.t0 + 1.0 + k
        for tag, m in drv.feed(_rawx_with_week(sim.rawx_frame(t), dweek)):
            tags.append(tag)
            assert m.week - int(t // 604_800) == dweek  # the message itself is as received
    assert tags == pytest.approx([sim.t0 + 1.0 + k for k in range(4)], abs=1e-6)
    assert drv.report()["rawx_week_mismatches"] == 2


def test_given_a_rollover_mid_flight_when_the_ekf_runs_then_its_output_is_the_clean_runs(tmp_path):
    # GIVEN 12 s of wires whose RAWX weeks are +1024 from t = 4 s to 8 s; WHEN the EKF runs on
    # them and on the clean wires; THEN the nav CSV is byte-identical to the clean run's, and the
    # event log says "GNSS week +1024 wk off" at the first such epoch and "consistent" at the end
    sc = scenario()
    sim = WireSim(sc)
    clean = sim.wires(12.0)
    bad = [(t, w, _rawx_with_week(p, 1024) if w == "ubx" and 4.0 <= t - sim.t0 < 8.0 else p)
           for t, w, p in clean]
    outs = [(nc.files.nav_path.read_bytes(), nc.events)
            for nc in (run_nav(sc, ev, tmp_path / name) for name, ev in
                       (("clean", clean), ("rollover", bad)))]
    assert outs[0][0].count(b"\n") > 100 and outs[0][0] == outs[1][0]
    kinds = [(round(e["sim_t_s"], 3), e["kind"], e["text"]) for e in outs[1][1]
             if e["kind"].startswith("gnss_week")]
    assert kinds == [(4.0, "gnss_week:on", "GNSS week +1024 wk off: not believed"),
                     (8.0, "gnss_week:off", "GNSS week consistent again")]
    assert not [e for e in outs[0][1] if e["kind"].startswith("gnss_week")]
