"""The ``leap_second`` fault: GPS - UTC steps at the rover, and the nav computer's solution does
not care (it navigates on GPS time; only its UTC stamps move).

References: IS-GPS-200 20.3.3.5.2.4 (UTC parameters: GPS - UTC = delta t_LS, a leap second steps
it by 1 s); the u-blox M8 interface description (RXM-RAWX / NAV-TIMEGPS leapS, NAV-PVT UTC).
Reference values: the fault's definition and a clean twin (exact)."""

from __future__ import annotations

import datetime as dt

import pytest

from archytas.contracts import ubx
from archytas.scenario import Fault
from tests.faults.test_gnss_faults_nodes import by_itow_epoch, rawx_by_epoch, rover
from tests.helpers.nav_wiresim import WireSim, run_nav, scenario, with_rawx


@pytest.mark.parametrize("step", [1, -1])
def test_given_a_leap_second_when_the_rover_node_runs_then_gps_minus_utc_steps(step):
    # GIVEN a leap_second of `step` s from t = 3 s (for the rest of the run); WHEN the rover's own
    # loop runs 6 s; THEN RXM-RAWX and NAV-TIMEGPS leapS are the clean twin's + step from epoch
    # 3, NAV-PVT's UTC time is `step` s earlier, time of week and measurements unchanged
    _, clean = rover(duration_s=6.0)
    _, pub = rover(Fault("gps_receiver", "leap_second", 3.0, 0.0, {"step_s": step}),
                   duration_s=6.0)
    c, f = rawx_by_epoch(clean), rawx_by_epoch(pub)
    tc, tf = by_itow_epoch(clean, ubx.NavTimeGps), by_itow_epoch(pub, ubx.NavTimeGps)
    pc, pf = by_itow_epoch(clean, ubx.NavPvt), by_itow_epoch(pub, ubx.NavPvt)
    for e in range(7):
        d = step if e >= 3 else 0
        assert f[e].leap_s == c[e].leap_s + d and tf[e].leap_s == tc[e].leap_s + d
        assert f[e].rcv_tow_s == c[e].rcv_tow_s and f[e].meas == c[e].meas

        def utc(p):
            return dt.datetime(p.year, p.month, p.day, p.hour, p.minute, p.second)

        assert utc(pc[e]) - utc(pf[e]) == dt.timedelta(seconds=d)


def test_given_a_leap_second_mid_flight_when_the_ekf_runs_then_only_utc_moves(tmp_path):
    # GIVEN 10 s of wires whose RAWX leapS goes 18 -> 19 at t = 5 s; WHEN the EKF runs on them
    # and on the clean wires; THEN the nav CSV is byte-identical and the event log says
    # "GPS-UTC now 19 s (was 18)" once, at 5 s
    sc = scenario()
    sim = WireSim(sc)
    clean = sim.wires(10.0)
    bad = [(t, w, with_rawx(p, leap_s=19) if w == "ubx" and t - sim.t0 >= 5.0 else p)
           for t, w, p in clean]
    outs = [(nc.files.nav_path.read_bytes(), nc.events)
            for nc in (run_nav(sc, ev, tmp_path / name) for name, ev in
                       (("clean", clean), ("leap", bad)))]
    assert outs[0][0].count(b"\n") > 100 and outs[0][0] == outs[1][0]
    got = [(round(e["sim_t_s"], 3), e["text"]) for e in outs[1][1] if e["kind"] == "gnss_leap"]
    assert got == [(5.0, "GPS-UTC now 19 s (was 18)")]
    assert not [e for e in outs[0][1] if e["kind"] == "gnss_leap"]
