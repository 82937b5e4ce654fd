"""The nav computer's integrity alarm at node level, over the wire simulator (nav_wiresim) with the
WLS test double: protection levels in the nav csv, the alarm's STATUSTEXT once per transition and
its cleared text, the flag in the csv flags and in ESTIMATOR_STATUS, HPL / VPL as
NAMED_VALUE_FLOAT.  References: GBAS CAT I alert limits (HAL 40 m, VAL 10 m,
archytas/contracts/integrity.py), MAVLink common.xml (ESTIMATOR_STATUS_FLAGS, NAMED_VALUE_FLOAT)."""

from __future__ import annotations

import csv
import math
import os
from dataclasses import replace

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mav2

from archytas.contracts.nav_csv import NAV_COLUMNS
from nav_computer.core import NavComputer
from nav_computer.mavlink_out import estimator_flags
from nav_computer.modes import SEVERITY_NOTICE, SEVERITY_WARNING
from nav_computer.output import TangentPlane
from nav_computer.tuning import default_params
from tests.helpers.nav_wiresim import FakeEstimator, WireSim, feed, scenario
from tests.helpers.net import free_udp_port


def test_alarm_when_dgps_is_lost_and_cleared_when_it_returns(tmp_path):
    # GIVEN the half-doublet (1994 profile: standalone sigma 6 m), GBAS CAT I limits (default),
    # corrections only for the first 5 s and a maximum age of 10 s
    sc = scenario()
    assert sc.nav.operation == "GBAS-CAT-I"
    sim = WireSim(sc)
    nav, est = default_params(sc)
    nav = replace(nav, dgps_max_age_s=10.0)
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    nc = NavComputer(sc, "fake", tmp_path, estimator=FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef),
                     nav_params=nav, est_config=est,
                     mavlink_endpoints=[f"udpout:127.0.0.1:{free_udp_port()}"])
    sent = []
    send = nc.mav._send
    nc.mav._send = lambda m: (sent.append(m), send(m))[1]
    ev = sim.wires(24.0, base_until_s=5.0)
    # WHEN 18 s are flown (standalone from 16 s) ...
    feed(nc, [e for e in ev if e[0] <= sim.t0 + 18.0])
    on = [e for e in nc.events if e["kind"] == "integrity:vpl_alarm:on"]
    # THEN one vertical alarm, a WARNING, at the first output row after the first standalone
    # epoch (16 s; rows every 0.02 s), with the level in its text
    assert len(on) == 1 and on[0]["severity"] == SEVERITY_WARNING
    assert 16.0 <= on[0]["sim_t_s"] <= 16.0 + 0.021
    assert on[0]["text"].startswith("integrity alarm: VPL ") and "> VAL 10 m" in on[0]["text"]
    st = nc.status()
    assert st.vpl_alarm and st.vpl_m > 10.0
    # ESTIMATOR_STATUS stays the estimator's health: the estimate itself is not unhealthy
    assert estimator_flags(st) & mav2.ESTIMATOR_POS_VERT_ABS
    assert any(m.get_type() == "STATUSTEXT" and m.text == on[0]["text"] for m in sent)
    # WHEN the maximum age is raised to 100 s at 18 s (the 5 s corrections usable again: DGPS)
    pid = "NAV_DGPS_MAXAGE"
    nc.params.set(pid, 100.0)
    nc._on_param_set(pid, 100.0)
    feed(nc, [e for e in ev if e[0] > sim.t0 + 18.0])
    nc.finish()
    # THEN one cleared text, a NOTICE, and no second alarm
    off = [e for e in nc.events if e["kind"] == "integrity:vpl_alarm:off"]
    assert len(off) == 1 and off[0]["severity"] == SEVERITY_NOTICE
    assert off[0]["text"].startswith("integrity: VPL ") and "within VAL 10 m" in off[0]["text"]
    assert len([e for e in nc.events if e["kind"] == "integrity:vpl_alarm:on"]) == 1
    assert not nc.status().vpl_alarm
    # AND the nav csv carries the levels, and the flag exactly while VPL > VAL (to the row)
    with open(nc.files.nav_path, newline="") as f:
        rd = csv.DictReader(f)
        assert tuple(rd.fieldnames) == NAV_COLUMNS
        rows = list(rd)
    vpl = np.array([float(r["vpl_m"]) for r in rows])
    flagged = np.array(["vpl_alarm" in r["flags"].split("|") for r in rows])
    assert np.all(np.isfinite(vpl)) and np.array_equal(flagged, vpl > 10.0)
    assert flagged.any() and not flagged[-1]
    for r in rows[-5:]:  # the alarm's level is the larger of the snapshot and the filter one
        assert float(r["vpl_m"]) == max(float(r["vpl_snapshot_m"]), float(r["vpl_filter_m"]))
        assert float(r["vpl_filter_m"]) == 5.33  # the double's covariance is the identity
    # AND HPL / VPL went out as NAMED_VALUE_FLOAT at the ESTIMATOR_STATUS rate, matching the csv
    nvf = [m for m in sent if m.get_type() == "NAMED_VALUE_FLOAT" and m.name in ("HPL", "VPL")]
    est_status = [m for m in sent if m.get_type() == "ESTIMATOR_STATUS"]
    assert {m.name for m in nvf} == {"HPL", "VPL"}
    assert abs(len(nvf) - 2 * len(est_status)) <= 2 * 10  # before the first level: none
    vs = [m.value for m in nvf if m.name == "VPL"]
    assert max(vs) > 10.0 and min(vs) < 10.0 and all(math.isfinite(v) for v in vs)
    # (the report counts alarm onsets of both axes: standalone HPL exceeds 40 m too)
    n_on = len([e for e in nc.events if e["kind"].endswith("pl_alarm:on")])
    assert nc.report()["integrity"]["alarms"] == n_on >= 1
    nc.close()


def test_operation_key_chooses_the_alert_limits_and_refuses_unknown_ones(tmp_path):
    import tomllib

    import pytest

    from archytas.scenario import SCENARIO_DIR, ConfigError, parse_scenario

    raw = tomllib.loads((SCENARIO_DIR / "approach.toml").read_text())
    # GIVEN [nav] operation = "LPV-200" THEN the node judges against HAL 40 m / VAL 35 m
    raw.setdefault("nav", {})["operation"] = "LPV-200"
    sc = parse_scenario(raw, "approach.toml")
    pl = TangentPlane(sc.origin.lat_rad, sc.origin.lon_rad, sc.origin.alt_m)
    nc = NavComputer(sc, "fake", tmp_path,
                     estimator=FakeEstimator(pl.origin_ecef_m, pl.r_enu_ecef))
    assert (nc.integrity.limits.hal_m, nc.integrity.limits.val_m) == (40.0, 35.0)
    nc.close()
    # GIVEN an unknown operation THEN a ConfigError naming the key and the allowed values
    raw["nav"]["operation"] = "CAT-IIIb"
    with pytest.raises(ConfigError, match=r"nav.operation = 'CAT-IIIb' is not allowed; allowed "
                                          r"values: LPV-200, GBAS-CAT-I"):
        parse_scenario(raw, "approach.toml")
