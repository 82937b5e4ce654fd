"""The seed's six-satellite sky (Appendix A) flown on GPS orbits: the ``seed-appendix-a``
constellation (archytas/gnss/seed_sky.py, constellation.seed_sky_ephemerides).

Reference values: the seed's Appendix A line-of-sight rows (the third renormalised, as the
complementary design does) and the DOPs computed from them here, independently of the orbits."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from archytas.frames import geodetic_to_ecef
from archytas.gnss.constellation import Constellation
from archytas.gnss.ephemeris import sat_pos_vel
from archytas.gnss.geometry import dop, los_enu
from archytas.gnss.profiles import get_profile
from archytas.gnss.receiver import Receiver
from archytas.gnss.seed_sky import seed_los_rows
from archytas.scenario import ConfigError, load_scenario, parse_scenario, scenario_path

from .conftest import SEED_START

LAT = LON = math.radians(45.0)
X0 = geodetic_to_ecef(LAT, LON, 0.0)


def _appendix_a_dops() -> tuple[float, float, float]:
    rows = seed_los_rows(True)
    g = np.hstack([rows, np.ones((6, 1))])  # Appendix A's C: d range / d position, clock
    q = np.linalg.inv(g.T @ g)
    return tuple(float(x) for x in np.sqrt(np.diag(q))[:3])


def _sky(c: Constellation, t: float) -> np.ndarray:
    pos = sat_pos_vel(c.truth_set(t), t, with_velocity=False)[0]
    return los_enu(X0, pos, LAT, LON)


def test_seed_sky_is_appendix_a_at_the_epoch():
    # GIVEN the seed-appendix-a constellation at the half-doublet's epoch (13:00 local, 45 N 45 E)
    c = Constellation(SEED_START, "seed-appendix-a")
    # WHEN the lines of sight are computed from the seed's origin at that epoch
    u = _sky(c, SEED_START)
    # THEN there are six (PRN 1-6), each within 0.001 deg of Appendix A's row k (minus the row,
    # scaled to unit length); the per-axis DOPs equal those of the printed rows to 1e-3
    assert c.prns == (1, 2, 3, 4, 5, 6)
    ref = -seed_los_rows(True)
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    ang = np.degrees(np.arccos(np.clip(np.sum(u * ref, axis=1), -1.0, 1.0)))
    assert ang.max() < 1e-3
    g = np.hstack([-u, np.ones((6, 1))])
    ours = np.sqrt(np.diag(np.linalg.inv(g.T @ g)))[:3]
    assert ours == pytest.approx(_appendix_a_dops(), abs=1e-3)
    # the seed's geometry: 1.15 / 1.28 / 4.31 (east / north / up)
    assert _appendix_a_dops() == pytest.approx((1.155, 1.278, 4.309), abs=2e-3)


def test_seed_sky_moves_as_gps_satellites_do():
    # GIVEN the same constellation
    c = Constellation(SEED_START, "seed-appendix-a")
    # WHEN 60 s pass (the half-doublet's run)
    u0, u1 = _sky(c, SEED_START), _sky(c, SEED_START + 60.0)
    # THEN each line of sight has moved 0.1-1 deg (a GPS satellite's apparent motion is about
    # 0.5 deg/min, its orbit being 12 sidereal hours) and the vertical DOP by under 2 %; the
    # seed's satellites stood still, ours fly real orbits
    ang = np.degrees(np.arccos(np.clip(np.sum(u0 * u1, axis=1), -1.0, 1.0)))
    assert ((ang > 0.1) & (ang < 1.0)).all()
    assert dop(u1).vdop == pytest.approx(dop(u0).vdop, rel=0.02)


def test_seed_sky_orbits_are_gps_orbits():
    # GIVEN the constellation's broadcast ephemerides
    c = Constellation(SEED_START, "seed-appendix-a")
    ephs = [c.broadcast(p, SEED_START) for p in c.prns]
    # THEN each is a circular orbit of the nominal semi-major axis (SPS PS 2001 Table 3-1),
    # inclined 55 deg, except where the line of sight meets the orbit sphere above 55 deg of
    # latitude (satellite 3, to the north-north-west): there 0.5 deg above that latitude
    a = np.array([e.sqrt_a_sqrtm**2 for e in ephs])
    assert a == pytest.approx(26_559_700.0, abs=1.0)
    inc = [round(math.degrees(e.i0_rad), 1) for e in ephs]
    assert inc[:2] + inc[3:] == [55.0] * 5
    assert 55.0 < inc[2] < 75.0
    pos = sat_pos_vel(c.truth_set(SEED_START), SEED_START, with_velocity=False)[0]
    lat3 = math.degrees(math.asin(pos[2, 2] / np.linalg.norm(pos[2])))
    assert inc[2] == pytest.approx(lat3 + 0.5, abs=0.1)


def test_a_receiver_in_the_seed_sky_tracks_its_six():
    # GIVEN a thesis-profile rover at the origin in the seed's sky
    c = Constellation(SEED_START, "seed-appendix-a")
    rx = Receiver("rover", 1994, SEED_START, get_profile("thesis-1994"), c)
    # WHEN it makes an epoch
    ep = rx.epoch(SEED_START + 1.0, X0)
    # THEN it tracks the six satellites, and its fix's DOP is the seed's vertical 4.3
    assert sorted(m.prn for m in ep.meas) == [1, 2, 3, 4, 5, 6]
    assert ep.dop.vdop == pytest.approx(_appendix_a_dops()[2], rel=0.01)


def test_scenario_accepts_the_seed_sky_and_names_it_on_error():
    # GIVEN the half-doublet scenario with gnss.constellation set to the seed's sky
    sc = load_scenario("half-doublet")
    raw = tomllib.loads(scenario_path("half-doublet").read_text())
    raw["gnss"]["constellation"] = "seed-appendix-a"
    # THEN it parses, and a misspelt name is a clear error naming the file it looked for
    assert parse_scenario(raw, "<dict>").gnss.constellation == "seed-appendix-a"
    raw["gnss"]["constellation"] = "seed-appendix-b"
    with pytest.raises(ConfigError, match="seed-appendix-b.*no such file"):
        parse_scenario(raw, "<dict>")
    assert sc.gnss.constellation == "nominal-24"  # the half-doublet flies the real sky
