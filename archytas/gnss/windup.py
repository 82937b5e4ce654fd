"""Carrier-phase wind-up of right-hand circularly polarised signals (Wu, Wu, Hajj, Bertiger &
Lichten 1993, "Effects of antenna orientation on GPS carrier phase", manuscripta geodaetica 18,
91-98, eq. 7-9), and the low-precision Sun the satellite attitude needs.

With k the unit vector from the satellite to the receiver and (x, y) the dipole axes of each
antenna (z = x cross y its boresight):

    D_s = x_s - k (k . x_s) - k x y_s        (transmitter)
    D_r = x_r - k (k . x_r) + k x y_r        (receiver)
    dphi = sign(k . (D_s x D_r)) arccos(D_s . D_r / |D_s| |D_r|)       (rad; / 2 pi cycles)

made continuous from epoch to epoch (the receiver's PLL follows it: whole turns add up).  A turn
of the receiving antenna about its boresight adds one cycle, the same on every satellite near the
zenith -- common to all satellites, so double differences keep only the part that differs over
the sky.  The measured phase contains +dphi (the sign RTKLIB's PPP removes, ``windupcorr``).

Satellite axes (nominal yaw steering, IGS convention): z toward the Earth's centre, y = z x s
normalised with s the unit vector to the Sun, x = y x z.  Receiver axes: a fixed antenna has x
north, y west (z up); the aircraft's antenna x along the body nose, y toward the left wing (z up
through the fuselage top), from the truth attitude.

Sun: the low-precision solar coordinates of Montenbruck & Gill (2000), Satellite Orbits,
§3.3.2 (mean anomaly, ecliptic longitude with the 6892" and 72" equation-of-centre terms and the
1.3972 deg per century of precession to the equinox of date, obliquity 23.43929111 deg; about
0.1 deg), rotated to ECEF by the Greenwich mean sidereal time
of Meeus (1998), Astronomical Algorithms, eq. 12.4 (UT1 taken as UTC = GPS - leap seconds).  An
error of 0.1 deg in the Sun moves the satellite's x-y axes by as much: 0.0003 cycle of wind-up.
"""

from __future__ import annotations

import math

import numpy as np

from archytas.frames import ecef_to_enu_matrix, euler_to_dcm_body_to_ned

JD_GPS_EPOCH = 2444244.5  # 1980-01-06 00:00 (Julian date)
TT_MINUS_GPS_S = 51.184  # TT - TAI 32.184 s + TAI - GPS 19 s


def sun_ecef_m(t_gps_s: float, leap_s: int = 18) -> np.ndarray:
    """The Sun's position (ECEF, m) at GPS time t (Montenbruck & Gill 2000, §3.3.2)."""
    jd_tt = JD_GPS_EPOCH + (t_gps_s + TT_MINUS_GPS_S) / 86400.0
    t = (jd_tt - 2451545.0) / 36525.0
    m = math.radians(357.5256 + 35999.049 * t)
    # ecliptic longitude, + 1.3972 deg T of precession: from the equinox of J2000 to that of date
    lam = math.radians(282.94 + 357.5256 + 35999.049 * t
                       + (6892.0 * math.sin(m) + 72.0 * math.sin(2.0 * m)) / 3600.0
                       + 1.3972 * t)
    r = (149.619 - 2.499 * math.cos(m) - 0.021 * math.cos(2.0 * m)) * 1e9
    eps = math.radians(23.43929111)
    eci = np.array([r * math.cos(lam), r * math.sin(lam) * math.cos(eps),
                    r * math.sin(lam) * math.sin(eps)])
    jd_ut = JD_GPS_EPOCH + (t_gps_s - leap_s) / 86400.0
    gmst = math.radians((280.46061837 + 360.98564736629 * (jd_ut - 2451545.0)) % 360.0)
    c, s = math.cos(gmst), math.sin(gmst)
    return np.array([c * eci[0] + s * eci[1], -s * eci[0] + c * eci[1], eci[2]])


def satellite_axes(sat_ecef_m: np.ndarray, sun_ecef: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) unit axes of each satellite's antenna (nominal yaw steering), shape (n, 3) each."""
    sat = np.asarray(sat_ecef_m, dtype=float).reshape(-1, 3)
    ez = -sat / np.linalg.norm(sat, axis=1, keepdims=True)
    es = sun_ecef[None, :] - sat
    es /= np.linalg.norm(es, axis=1, keepdims=True)
    ey = np.cross(ez, es)
    ey /= np.linalg.norm(ey, axis=1, keepdims=True)
    return np.cross(ey, ez), ey


def receiver_axes(lat_rad: float, lon_rad: float,
                  attitude_rad: tuple[float, float, float] | None) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) unit axes (ECEF) of a receiving antenna: north / west for a fixed one (None), else
    the body nose and left wing of a 3-2-1 attitude w.r.t. NED (the truth contract)."""
    r_enu = ecef_to_enu_matrix(lat_rad, lon_rad)  # ECEF -> ENU
    if attitude_rad is None:
        x_enu, y_enu = np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0])
    else:
        c_bn = euler_to_dcm_body_to_ned(*attitude_rad)
        nose_ned, right_ned = c_bn[:, 0], c_bn[:, 1]
        x_enu = np.array([nose_ned[1], nose_ned[0], -nose_ned[2]])
        y_enu = -np.array([right_ned[1], right_ned[0], -right_ned[2]])
    return r_enu.T @ x_enu, r_enu.T @ y_enu


def windup_fraction(sat_ecef_m: np.ndarray, rx_ecef_m: np.ndarray, sat_x: np.ndarray,
                    sat_y: np.ndarray, rx_x: np.ndarray, rx_y: np.ndarray) -> np.ndarray:
    """Wu et al. (1993) eq. 7-9: the wind-up angle in cycles, in (-0.5, 0.5], per satellite."""
    k = np.asarray(rx_ecef_m, dtype=float)[None, :] - np.asarray(sat_ecef_m, dtype=float)
    k /= np.linalg.norm(k, axis=1, keepdims=True)
    kx_s = np.einsum("ij,ij->i", k, sat_x)
    d_s = sat_x - k * kx_s[:, None] - np.cross(k, sat_y)
    kx_r = k @ rx_x
    d_r = rx_x[None, :] - k * kx_r[:, None] + np.cross(k, np.broadcast_to(rx_y, k.shape))
    cosp = np.einsum("ij,ij->i", d_s, d_r) / (np.linalg.norm(d_s, axis=1)
                                             * np.linalg.norm(d_r, axis=1))
    ang = np.arccos(np.clip(cosp, -1.0, 1.0)) / (2.0 * np.pi)
    sign = np.sign(np.einsum("ij,ij->i", k, np.cross(d_s, d_r)))
    return np.where(sign < 0, -ang, ang)


class PhaseWindup:
    """Continuous wind-up (cycles) per satellite, for one receiving antenna."""

    def __init__(self) -> None:
        self._prev: dict[int, float] = {}

    def cycles(self, t_gps_s: float, prn: np.ndarray, sat_ecef_m: np.ndarray,
               rx_ecef_m: np.ndarray, lat_rad: float, lon_rad: float,
               attitude_rad: tuple[float, float, float] | None) -> np.ndarray:
        n = len(prn)
        if n == 0:
            self._prev.clear()
            return np.zeros(0)
        sx, sy = satellite_axes(sat_ecef_m, sun_ecef_m(t_gps_s))
        rx_x, rx_y = receiver_axes(lat_rad, lon_rad, attitude_rad)
        frac = windup_fraction(sat_ecef_m, rx_ecef_m, sx, sy, rx_x, rx_y)
        out = np.empty(n)
        prev = self._prev
        new: dict[int, float] = {}
        for j in range(n):
            k = int(prn[j])
            p = prev.get(k)
            w = float(frac[j]) if p is None else float(frac[j]) + math.floor(p - frac[j] + 0.5)
            out[j] = w
            new[k] = w
        self._prev = new  # a satellite that left the sky starts again from its fraction
        return out
