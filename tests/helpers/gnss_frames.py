"""Realistic rover UBX and reference-station RTCM 3 frames without a bus: the emulators' own
objects (``RoverEmulator`` / ``StationEmulator``) fed a fake truth stream at 10 Hz, straight and
level east at 50 m/s, 300 m over a site, their frames collected from a list publisher.

The site defaults to the half-doublet scenario's (45 N 45 E, 1994); ``scenario_name="approach"``
uses the approach's origin and time (2026, Monterey), which tools that check the date (gpsd)
accept without a week-rollover guess."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from archytas.contracts.truth import TruthState
from archytas.frames import ecef_to_enu_matrix, enu_to_ecef
from archytas.scenario import load_scenario

TRUTH_HZ = 10


class ListPub:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def put(self, b: bytes) -> None:
        self.sent.append(bytes(b))


def scenario(scenario_name: str = "half-doublet"):
    sc = load_scenario(scenario_name)
    return replace(sc, faults=(), gnss=replace(sc.gnss, correction_latency_s=0.0))


def truth(sc, t_s: float, alt_m: float = 300.0) -> TruthState:
    lat, lon = math.radians(sc.origin.lat_deg), math.radians(sc.origin.lon_deg)
    r_enu = ecef_to_enu_matrix(lat, lon)
    pos = enu_to_ecef(np.array([50.0 * t_s, 0.0, alt_m]), lat, lon, 0.0)
    vel = tuple(float(v) for v in r_enu.T @ np.array([50.0, 0.0, 0.0]))
    g = sc.time.start_gps.seconds + t_s
    p = tuple(float(v) for v in pos)
    lon_t = lon + 50.0 * t_s / (6.39e6 * math.cos(lat))
    return TruthState(t_s, int(g // 604_800), g % 604_800, lat, lon_t, alt_m, p, vel,
                      (50.0, 0.0, 0.0), lat, lon_t, alt_m, p, vel, 0.0, 0.0, math.pi / 2,
                      (0.0, 0.0, 0.0), (0.0, 0.0, -9.8), (0.0, 0.0, 0.0), 50.0, 0.0, 0.5, False, 0)


def _run(emu_cls, duration_s: float, scenario_name: str) -> list[bytes]:
    sc = scenario(scenario_name)
    pub = ListPub()
    emu = emu_cls(sc, pub)
    for k in range(int(duration_s * TRUTH_HZ) + 1):
        emu.on_truth(truth(sc, k / TRUTH_HZ))
    emu.finish()
    return pub.sent


def rover_frames(duration_s: float, scenario_name: str = "half-doublet") -> list[bytes]:
    from emulators.gps_receiver.node import RoverEmulator

    return _run(RoverEmulator, duration_s, scenario_name)


def station_frames(duration_s: float, scenario_name: str = "half-doublet") -> list[bytes]:
    from emulators.reference_station.node import StationEmulator

    return _run(StationEmulator, duration_s, scenario_name)
