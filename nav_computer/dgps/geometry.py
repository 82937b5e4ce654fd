"""Geometry and the broadcast models the DGPS step needs: azimuth/elevation, DOPs, the
atmosphere (Klobuchar ionosphere with the broadcast coefficients, tropospheric model)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from archytas.contracts.ubx import IonoUtc
from archytas.frames import ecef_to_enu_matrix, ecef_to_geodetic
from archytas.gpstime import SECONDS_PER_WEEK
from nav_computer.types import GnssEpoch

# (t_gps_s, lat, lon, alt, az (n,), el (n,), iono coefficients or None) -> (iono_m, tropo_m)
AtmosphereFn = Callable[[float, float, float, float, np.ndarray, np.ndarray, IonoUtc | None],
                        tuple[np.ndarray, np.ndarray]]


def broadcast_atmosphere() -> AtmosphereFn:
    """The seed's models as a receiver applies them (``archytas.gnss.atmosphere``): ionosphere by
    seed eq. 2.18-2.24 with the broadcast coefficients of AID-HUI (none received yet -> no
    ionospheric correction) and the obliquity factor of eq. 2.23; troposphere by Black's model,
    seed eq. 2.25, with the standard atmosphere's pressure and temperature at the receiver height."""
    from archytas.gnss import atmosphere as atm

    def fn(t_gps_s, lat, lon, alt, az, el, iono):
        if iono is not None:
            coeffs = atm.IonoCoefficients(alpha=tuple(iono.alpha), beta=tuple(iono.beta))
            i_m = atm.iono_delay_m(coeffs, lat, lon, el, az, t_gps_s % SECONDS_PER_WEEK, obliquity=True)
        else:
            i_m = np.zeros(len(el))
        pa, tc = atm.standard_atmosphere(alt)
        return np.asarray(i_m, float), np.asarray(atm.tropo_delay_m(el, pa, tc), float)

    return fn


def az_el(rx_pos_ecef_m: np.ndarray, sat_pos_ecef_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth (from north, clockwise) and elevation of satellites from a receiver (seed eq. 2.12)."""
    lat, lon, _ = ecef_to_geodetic(rx_pos_ecef_m)
    r = ecef_to_enu_matrix(float(lat), float(lon))
    d = (np.asarray(sat_pos_ecef_m) - rx_pos_ecef_m) @ r.T
    el = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
    az = np.arctan2(d[:, 0], d[:, 1]) % (2.0 * math.pi)
    return az, el


def dops(epoch: GnssEpoch, rx_pos_ecef_m: np.ndarray) -> tuple[float, float]:
    """HDOP and VDOP of an epoch's satellites from the receiver position (G = [-los_enu, 1])."""
    if len(epoch.sats) < 4:
        return float("nan"), float("nan")
    lat, lon, _ = ecef_to_geodetic(rx_pos_ecef_m)
    r = ecef_to_enu_matrix(float(lat), float(lon))
    d = np.array([s.sat_pos_ecef_m for s in epoch.sats]) - rx_pos_ecef_m
    los = (d / np.linalg.norm(d, axis=1)[:, None]) @ r.T
    g = np.hstack([-los, np.ones((len(los), 1))])
    try:
        q = np.linalg.inv(g.T @ g)
    except np.linalg.LinAlgError:
        return float("nan"), float("nan")
    return float(math.sqrt(max(0.0, q[0, 0] + q[1, 1]))), float(math.sqrt(max(0.0, q[2, 2])))
