"""WGS-84 frames: geodetic <-> ECEF <-> local tangent plane (seed II.A-B, eq. 2.1-2.14).

The seed's tangent plane is east-north-up (ENU); MAVLink's is north-east-down (NED). Inside the
bench everything is ENU or ECEF; NED appears only at the MAVLink boundary (``enu_to_ned``).
Angles are radians, distances metres.  Functions accept scalars or numpy arrays.
"""

from __future__ import annotations

import numpy as np

# WGS-84 defining constants (NIMA TR8350.2); the seed quotes a and b (II.A).
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)  # 6356752.314 m, seed II.A "6356752.3"
WGS84_E2 = 2.0 * WGS84_F - WGS84_F**2  # seed eq. 2.2
OMEGA_E_DOT_RADPS = 7.2921151467e-5  # IS-GPS-200 Earth rotation rate
GM_M3PS2 = 3.986005e14  # IS-GPS-200 value of mu
C_MPS = 299_792_458.0


def prime_vertical_radius_m(lat_rad):
    """N of seed eq. 2.3."""
    s = np.sin(lat_rad)
    return WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * s * s)


def geodetic_to_ecef(lat_rad, lon_rad, alt_m) -> np.ndarray:
    """Seed eq. 2.4. Returns (..., 3)."""
    n = prime_vertical_radius_m(lat_rad)
    cl = np.cos(lat_rad)
    x = (n + alt_m) * cl * np.cos(lon_rad)
    y = (n + alt_m) * cl * np.sin(lon_rad)
    z = (n * (1.0 - WGS84_E2) + alt_m) * np.sin(lat_rad)
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1).astype(float)


def ecef_to_geodetic(pos_ecef_m) -> tuple:
    """Seed eq. 2.5-2.10: longitude in closed form, latitude by fixed-point iteration of eq. 2.7
    starting from the h = 0 solution of eq. 2.9, then height by eq. 2.10 (written in the form that
    stays well conditioned near the poles).  Converges to < 1e-12 rad in a few iterations for
    aircraft altitudes."""
    p = np.asarray(pos_ecef_m, dtype=float)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    lon = np.arctan2(y, x)  # eq. 2.5
    rho = np.hypot(x, y)
    lat = np.arctan2(z, rho * (1.0 - WGS84_E2))  # eq. 2.9
    for _ in range(8):  # eq. 2.7 iterated
        n = prime_vertical_radius_m(lat)
        lat = np.arctan2(z + WGS84_E2 * n * np.sin(lat), rho)
    n = prime_vertical_radius_m(lat)
    alt = rho * np.cos(lat) + z * np.sin(lat) - WGS84_A_M**2 / n  # eq. 2.10, pole-safe form
    return lat, lon, alt


def ecef_to_enu_matrix(lat_rad: float, lon_rad: float) -> np.ndarray:
    """The rotation of seed eq. 2.12 (ECEF difference vector -> east, north, up)."""
    sl, cl = np.sin(lat_rad), np.cos(lat_rad)
    so, co = np.sin(lon_rad), np.cos(lon_rad)
    return np.array(
        [
            [-so, co, 0.0],
            [-sl * co, -sl * so, cl],
            [cl * co, cl * so, sl],
        ]
    )


def ecef_to_enu(pos_ecef_m, origin_lat_rad: float, origin_lon_rad: float, origin_alt_m: float):
    """Seed eq. 2.11-2.12."""
    origin = geodetic_to_ecef(origin_lat_rad, origin_lon_rad, origin_alt_m)
    d = np.asarray(pos_ecef_m, dtype=float) - origin  # eq. 2.11
    return d @ ecef_to_enu_matrix(origin_lat_rad, origin_lon_rad).T  # eq. 2.12


def enu_to_ecef(pos_enu_m, origin_lat_rad: float, origin_lon_rad: float, origin_alt_m: float):
    """Seed eq. 2.13-2.14."""
    origin = geodetic_to_ecef(origin_lat_rad, origin_lon_rad, origin_alt_m)
    d = np.asarray(pos_enu_m, dtype=float) @ ecef_to_enu_matrix(origin_lat_rad, origin_lon_rad)
    return origin + d


def enu_to_ned(v_enu) -> np.ndarray:
    """Swap to MAVLink's north-east-down (MAVLink boundary only)."""
    v = np.asarray(v_enu, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v_ned) -> np.ndarray:
    v = np.asarray(v_ned, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def euler_to_dcm_body_to_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Direction cosine matrix C_n_b (body FRD -> NED) for aerospace 3-2-1 Euler angles."""
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array(
        [
            [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
            [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
            [-sp, sr * cp, cr * cp],
        ]
    )


def local_gravity_mps2(lat_rad, alt_m):
    """Normal gravity magnitude (WGS-84 Somigliana formula with free-air height correction)."""
    s2 = np.sin(lat_rad) ** 2
    g0 = 9.7803253359 * (1 + 0.00193185265241 * s2) / np.sqrt(1 - WGS84_E2 * s2)
    return g0 - 3.086e-6 * alt_m


class TangentPlane:
    """ECEF <-> ENU at one origin (seed eq. 2.11-2.14), the rotation computed once.  Positions
    and vectors may be one (3,) or a stack (n, 3): rows are vectors (``v @ R'`` is ``R v``)."""

    def __init__(self, lat_rad: float, lon_rad: float, alt_m: float) -> None:
        self.lat_rad, self.lon_rad, self.alt_m = lat_rad, lon_rad, alt_m
        self.origin_ecef_m = geodetic_to_ecef(lat_rad, lon_rad, alt_m)
        self.r_enu_ecef = ecef_to_enu_matrix(lat_rad, lon_rad)

    def pos_enu(self, pos_ecef_m: np.ndarray) -> np.ndarray:
        return (np.asarray(pos_ecef_m, float) - self.origin_ecef_m) @ self.r_enu_ecef.T  # 2.12

    def vec_enu(self, v_ecef: np.ndarray) -> np.ndarray:
        return np.asarray(v_ecef, float) @ self.r_enu_ecef.T

    def pos_ecef(self, pos_enu_m: np.ndarray) -> np.ndarray:
        return self.origin_ecef_m + np.asarray(pos_enu_m, float) @ self.r_enu_ecef  # eq. 2.14

    def vec_ecef(self, v_enu: np.ndarray) -> np.ndarray:
        return np.asarray(v_enu, float) @ self.r_enu_ecef
