"""The thesis-1994 profile keeps the seed's models exactly: its measurements and its UBX frames
are bit-identical to those of the code before the modern realism models were added.

Reference value: a SHA-256 digest of 40 epochs of both receivers (half-doublet scenario, seed
from the scenario, the rover flying east at 50 m/s 300 m over the seed's origin, the station
on it) -- every Measurement's (prn, pr, cp, Doppler, C/N0, lock time) as float64 bytes and every
UBX frame the rover encoder makes of the epoch -- computed on main before the change (commit
4510550).  Tolerance: none (bit-identical).  The frames are those of the messages the encoder made
then (AID-HUI, RXM-RAWX, NAV-CLOCK, NAV-SAT, NAV-PVT, hMSL without a geoid); NAV-TIMEGPS,
NAV-DOP, NAV-STATUS and NAV-VELNED, added since, are checked in test_ubx_autopilot_messages.py."""

from __future__ import annotations

import hashlib
import math
from dataclasses import replace

import numpy as np

from archytas.contracts.ubx import message_name
from archytas.frames import ecef_to_enu_matrix, geodetic_to_ecef
from archytas.gnss.receiver import Receiver
from archytas.scenario import load_scenario
from emulators.gps_receiver.node import RoverUbxEncoder

SEED_MESSAGES = {"AID-HUI", "RXM-RAWX", "NAV-CLOCK", "NAV-SAT", "NAV-PVT"}

THESIS_DIGEST = "9f58f0ffbeacacdcd44d8d07841179e2cefe02cf9cb34121b9494a0de24d365b"


def _digest(profile: str) -> str:
    sc = load_scenario("half-doublet")
    sc = replace(sc, gnss=replace(sc.gnss, profile=profile))
    t0 = sc.time.start_gps.seconds
    lat, lon = math.radians(45.0), math.radians(45.0)
    base = geodetic_to_ecef(lat, lon, 0.0)
    r = ecef_to_enu_matrix(lat, lon)
    h = hashlib.sha256()
    for role in ("rover", "reference"):
        # the 1994 models at the code noise they had (7.5 m; the profile's value is now the
        # Table 3.1 calibration, tested in test_dgps_verification.py)
        rx = Receiver.from_scenario(
            role, sc, **({"code_sigma_m": 7.5} if profile == "thesis-1994" else {}))
        enc = RoverUbxEncoder(rx)
        for k in range(40):
            up = 300.0 if role == "rover" else 0.0
            pos = base + r.T @ np.array([50.0 * k, 0.0, up])
            vel = r.T @ np.array([50.0, 0.0, 0.0]) if role == "rover" else np.zeros(3)
            ep = rx.epoch(t0 + k, pos, vel)
            for m in ep.meas:
                h.update(np.array([m.prn, m.pr_m, m.cp_cycles, m.do_hz, m.cno_dbhz,
                                   m.locktime_ms]).tobytes())
            for fr in enc.frames(ep):
                if message_name(fr) in SEED_MESSAGES:
                    h.update(fr)
    return h.hexdigest()


def test_thesis_profile_bit_identical_to_the_seed_models():
    """GIVEN the thesis-1994 profile and a fixed seed WHEN 40 epochs of rover and station are
    measured and encoded THEN every number and frame is bit-identical to main's."""
    assert _digest("thesis-1994") == THESIS_DIGEST
