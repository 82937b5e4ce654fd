"""GPS broadcast ephemeris: the quantities of the navigation message (seed II.C.1: six Keplerian
elements, their rates and six harmonic corrections, "16 quantities", plus the clock terms of
subframe 1) and the user algorithm of IS-GPS-200 Table 20-IV for satellite position, velocity and
clock correction, including the relativistic term and the group delay TGD.

Angles are radians (the message carries semicircles; ``ephemeris_to_semicircle_fields`` and
``RTCM 1019`` do the conversion).  Times: ``toe_s``/``toc_s`` are seconds of the GPS week ``week``
(full week number); ``t_gps_s`` arguments are GPS seconds since the GPS epoch (``GPSTime.seconds``).

Everything that runs per epoch works on an ``EphemerisSet`` (struct of arrays, one row per
satellite) so the receiver evaluates all satellites with one pass of numpy operations.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields, replace

import numpy as np

from archytas.frames import C_MPS, GM_M3PS2, OMEGA_E_DOT_RADPS
from archytas.gpstime import SECONDS_PER_WEEK

HALF_WEEK_S = 302_400.0
F_REL_S_PER_SQRTM = -4.442807633e-10  # IS-GPS-200 20.3.3.3.3.1: F = -2 sqrt(mu) / c^2
L1_HZ = 1_575.42e6
L1_WAVELENGTH_M = C_MPS / L1_HZ
PI_GPS = 3.1415926535898  # IS-GPS-200's value of pi for semicircle conversion


@dataclass(frozen=True)
class Ephemeris:
    """One broadcast ephemeris + clock (IS-GPS-200 subframes 1-3), SI units, radians."""

    prn: int
    week: int  # full GPS week of toe
    toe_s: float  # ephemeris reference time, s of week
    toc_s: float  # clock reference time, s of week
    sqrt_a_sqrtm: float
    e: float
    i0_rad: float
    omega0_rad: float  # longitude of ascending node at weekly epoch
    omega_rad: float  # argument of perigee
    m0_rad: float
    delta_n_radps: float = 0.0
    idot_radps: float = 0.0
    omega_dot_radps: float = 0.0
    cuc_rad: float = 0.0
    cus_rad: float = 0.0
    crc_m: float = 0.0
    crs_m: float = 0.0
    cic_rad: float = 0.0
    cis_rad: float = 0.0
    af0_s: float = 0.0
    af1_sps: float = 0.0
    af2_sps2: float = 0.0
    tgd_s: float = 0.0
    iode: int = 0
    iodc: int = 0
    health: int = 0
    ura_index: int = 0
    fit_interval_flag: int = 0
    l2_code: int = 1
    l2p_flag: int = 0

    @property
    def toe_gps_s(self) -> float:
        return self.week * SECONDS_PER_WEEK + self.toe_s

    @property
    def toc_gps_s(self) -> float:
        return self.week * SECONDS_PER_WEEK + self.toc_s

    def quantized(self) -> Ephemeris:
        """Round every field to the navigation message's LSB (IS-GPS-200 Table 20-I/20-III, the
        same scale factors as RTCM 1019), so that a decoded message reproduces it exactly."""
        kw = {}
        for name, (lsb, semicircle) in QUANTA.items():
            v = getattr(self, name)
            if semicircle:
                kw[name] = round(v / PI_GPS / lsb) * lsb * PI_GPS
            else:
                kw[name] = round(v / lsb) * lsb
        return replace(self, **kw)


# field -> (LSB, field is an angle carried in semicircles) -- IS-GPS-200 Tables 20-I and 20-III;
# RTCM 10403 DF079-DF101 use the same scale factors.
QUANTA: dict[str, tuple[float, bool]] = {
    "toe_s": (16.0, False),
    "toc_s": (16.0, False),
    "sqrt_a_sqrtm": (2.0**-19, False),
    "e": (2.0**-33, False),
    "i0_rad": (2.0**-31, True),
    "omega0_rad": (2.0**-31, True),
    "omega_rad": (2.0**-31, True),
    "m0_rad": (2.0**-31, True),
    "delta_n_radps": (2.0**-43, True),
    "idot_radps": (2.0**-43, True),
    "omega_dot_radps": (2.0**-43, True),
    "cuc_rad": (2.0**-29, False),
    "cus_rad": (2.0**-29, False),
    "crc_m": (2.0**-5, False),
    "crs_m": (2.0**-5, False),
    "cic_rad": (2.0**-29, False),
    "cis_rad": (2.0**-29, False),
    "af0_s": (2.0**-31, False),
    "af1_sps": (2.0**-43, False),
    "af2_sps2": (2.0**-55, False),
    "tgd_s": (2.0**-31, False),
}

_FLOAT_FIELDS = [f.name for f in fields(Ephemeris) if f.type in ("float", float)]


class EphemerisSet:
    """Struct of arrays over several ephemerides (one per satellite), for vectorised evaluation."""

    def __init__(self, ephs: Sequence[Ephemeris]):
        self.ephs = tuple(ephs)
        self.prn = np.array([e.prn for e in ephs], dtype=int)
        for name in _FLOAT_FIELDS:
            setattr(self, name, np.array([getattr(e, name) for e in ephs], dtype=float))
        self.toe_gps_s = np.array([e.toe_gps_s for e in ephs], dtype=float)
        self.toc_gps_s = np.array([e.toc_gps_s for e in ephs], dtype=float)
        self.a_m = self.sqrt_a_sqrtm**2
        self.n_radps = np.sqrt(GM_M3PS2 / self.a_m**3) + self.delta_n_radps
        self.sqrt_1me2 = np.sqrt(1.0 - self.e**2)

    def __len__(self) -> int:
        return len(self.ephs)

    def subset(self, idx) -> EphemerisSet:
        return EphemerisSet([self.ephs[i] for i in np.atleast_1d(idx)])


def _wrap_tk(tk):
    """IS-GPS-200 20.3.3.4.3: account for beginning or end of week crossovers."""
    return tk - SECONDS_PER_WEEK * np.round(tk / SECONDS_PER_WEEK)


def _kepler(m, e, iters: int = 6):
    """Kepler's equation M = E - e sin E by Newton iteration (GPS e < 0.03: 6 steps are exact)."""
    ek = m + e * np.sin(m)
    for _ in range(iters):
        ek = ek - (ek - e * np.sin(ek) - m) / (1.0 - e * np.cos(ek))
    return ek


def sat_pos_vel(es: EphemerisSet, t_gps_s, with_velocity: bool = True):
    """Satellite ECEF position (m) and velocity (m/s, in the rotating ECEF frame) at GPS time(s)
    ``t_gps_s`` (scalar or one per satellite): IS-GPS-200 Table 20-IV, velocity by its analytic
    derivative (IS-GPS-200 Table 20-IV "SV velocity" terms).  Also returns E_k (for the
    relativistic clock term).  Shapes: (n, 3), (n, 3), (n,)."""
    tk = _wrap_tk(np.asarray(t_gps_s, dtype=float) - es.toe_gps_s)
    a, e, n = es.a_m, es.e, es.n_radps
    mk = es.m0_rad + n * tk
    ek = _kepler(mk, e)
    sin_e, cos_e = np.sin(ek), np.cos(ek)
    one_m_ecos = 1.0 - e * cos_e
    nu = np.arctan2(es.sqrt_1me2 * sin_e, cos_e - e)
    phi = nu + es.omega_rad
    s2, c2 = np.sin(2.0 * phi), np.cos(2.0 * phi)
    du = es.cus_rad * s2 + es.cuc_rad * c2
    dr = es.crs_m * s2 + es.crc_m * c2
    di = es.cis_rad * s2 + es.cic_rad * c2
    u = phi + du
    r = a * one_m_ecos + dr
    inc = es.i0_rad + di + es.idot_radps * tk
    om_rate = es.omega_dot_radps - OMEGA_E_DOT_RADPS
    om = es.omega0_rad + om_rate * tk - OMEGA_E_DOT_RADPS * es.toe_s
    cu, su = np.cos(u), np.sin(u)
    xp, yp = r * cu, r * su
    co, so = np.cos(om), np.sin(om)
    ci, si = np.cos(inc), np.sin(inc)
    x = xp * co - yp * ci * so
    y = xp * so + yp * ci * co
    z = yp * si
    pos = np.stack([x, y, z], axis=-1)
    if not with_velocity:
        return pos, None, ek
    ek_dot = n / one_m_ecos
    phi_dot = ek_dot * es.sqrt_1me2 / one_m_ecos
    u_dot = phi_dot * (1.0 + 2.0 * (es.cus_rad * c2 - es.cuc_rad * s2))
    r_dot = a * e * sin_e * ek_dot + 2.0 * phi_dot * (es.crs_m * c2 - es.crc_m * s2)
    i_dot = es.idot_radps + 2.0 * phi_dot * (es.cis_rad * c2 - es.cic_rad * s2)
    xp_dot = r_dot * cu - r * u_dot * su
    yp_dot = r_dot * su + r * u_dot * cu
    vx = xp_dot * co - yp_dot * ci * so + yp * si * so * i_dot - y * om_rate
    vy = xp_dot * so + yp_dot * ci * co - yp * si * co * i_dot + x * om_rate
    vz = yp_dot * si + yp * ci * i_dot
    vel = np.stack([vx, vy, vz], axis=-1)
    return pos, vel, ek


def sat_clock_s(es: EphemerisSet, t_gps_s, ek=None, l1_tgd: bool = True):
    """SV clock correction Delta t_sv (s) at SV time ``t_gps_s``: IS-GPS-200 20.3.3.3.3.1,
    af0 + af1 (t - toc) + af2 (t - toc)^2 + Delta t_r, with the relativistic term
    Delta t_r = F e sqrt(A) sin E_k, and minus TGD for the L1 C/A user (20.3.3.3.3.2)."""
    t = np.asarray(t_gps_s, dtype=float)
    if ek is None:
        _, _, ek = sat_pos_vel(es, t, with_velocity=False)
    dt = _wrap_tk(t - es.toc_gps_s)
    rel = F_REL_S_PER_SQRTM * es.e * es.sqrt_a_sqrtm * np.sin(ek)
    out = es.af0_s + es.af1_sps * dt + es.af2_sps2 * dt * dt + rel
    return out - es.tgd_s if l1_tgd else out


def sat_clock_drift_sps(es: EphemerisSet, t_gps_s):
    """Time derivative of the polynomial part of the SV clock correction (s/s)."""
    dt = _wrap_tk(np.asarray(t_gps_s, dtype=float) - es.toc_gps_s)
    return es.af1_sps + 2.0 * es.af2_sps2 * dt


def sagnac_rotate(pos_ecef_m, travel_time_s):
    """Rotate satellite positions computed in the ECEF frame of transmission into the ECEF frame
    of reception: the Earth turns by omega_e * tau during the signal's travel (IS-GPS-200
    20.3.3.4.3.4 note; the "Sagnac" or Earth-rotation correction).  Works on (n, 3)."""
    p = np.asarray(pos_ecef_m, dtype=float)
    th = OMEGA_E_DOT_RADPS * np.asarray(travel_time_s, dtype=float)
    c, s = np.cos(th), np.sin(th)
    x = c * p[..., 0] + s * p[..., 1]
    y = -s * p[..., 0] + c * p[..., 1]
    return np.stack([x, y, p[..., 2]], axis=-1)


@dataclass(frozen=True)
class SatState:
    """Satellites as seen from one receiver at one reception time: positions at transmit time,
    rotated into the reception frame (Sagnac), geometric ranges and SV clock corrections."""

    prn: np.ndarray
    pos_ecef_m: np.ndarray  # (n, 3) at transmit time, in the ECEF frame of reception
    vel_ecef_mps: np.ndarray  # (n, 3)
    range_m: np.ndarray  # |pos - receiver|, geometric, Sagnac included
    travel_time_s: np.ndarray
    clock_s: np.ndarray  # Delta t_sv (L1, incl. relativistic term and -TGD) at transmit time
    clock_drift_sps: np.ndarray
    los_ecef: np.ndarray  # (n, 3) unit vectors receiver -> satellite


def sat_states_for_receiver(es: EphemerisSet, t_rx_gps_s: float, rx_pos_ecef_m,
                            iterations: int = 2, pos_offset_ecef_m=None,
                            pos_offset_rac_m=None) -> SatState:
    """Light-time solution: transmit time t_tx = t_rx - tau with tau = |r_sat(t_tx), rotated
    - r_rx| / c.  One orbit evaluation at the first guess, then ``iterations`` refinements by the
    satellite velocity (|tau error| after 2 steps << 1 ns).  ``pos_offset_ecef_m`` (n, 3) is
    added to the satellite positions before ranging (the emulator's ephemeris error: the true
    orbit differs from the broadcast one); ``pos_offset_rac_m`` (n, 3) is the same offset given
    as radial / along-track / cross-track components."""
    rx = np.asarray(rx_pos_ecef_m, dtype=float)
    tau0 = 0.075
    pos0, vel, ek = sat_pos_vel(es, t_rx_gps_s - tau0)
    if pos_offset_ecef_m is not None:
        pos0 = pos0 + pos_offset_ecef_m
    if pos_offset_rac_m is not None:
        pos0 = pos0 + rac_to_ecef(pos0, vel, pos_offset_rac_m)
    tau = np.full(len(es), tau0)
    for _ in range(iterations + 1):
        p = pos0 - vel * (tau - tau0)[:, None]
        pr = sagnac_rotate(p, tau)
        d = pr - rx
        rng = np.sqrt(np.einsum("ij,ij->i", d, d))
        tau = rng / C_MPS
    p = pos0 - vel * (tau - tau0)[:, None]
    pr = sagnac_rotate(p, tau)
    d = pr - rx
    rng = np.sqrt(np.einsum("ij,ij->i", d, d))
    # E_k at the real transmit time for the relativistic term: first order in (tau - tau0)
    ek_tx = ek - (es.n_radps / (1.0 - es.e * np.cos(ek))) * (tau - tau0)
    t_tx = t_rx_gps_s - tau
    clk = sat_clock_s(es, t_tx, ek=ek_tx)
    return SatState(
        prn=es.prn,
        pos_ecef_m=pr,
        vel_ecef_mps=sagnac_rotate(vel, tau),
        range_m=rng,
        travel_time_s=tau,
        clock_s=clk,
        clock_drift_sps=sat_clock_drift_sps(es, t_tx),
        los_ecef=d / rng[:, None],
    )


def rac_to_ecef(pos_ecef_m: np.ndarray, vel_ecef_mps: np.ndarray, rac) -> np.ndarray:
    """Offsets given as (radial, along-track, cross-track) components to ECEF, per satellite
    (the orbit frame in which the seed's II.D.4 states ephemeris errors)."""
    rac = np.asarray(rac, dtype=float)
    r = pos_ecef_m / np.linalg.norm(pos_ecef_m, axis=1, keepdims=True)
    c = np.cross(pos_ecef_m, vel_ecef_mps)
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    a = np.cross(c, r)
    return rac[:, :1] * r + rac[:, 1:2] * a + rac[:, 2:3] * c


def sat_position_ecef(eph: Ephemeris, t_gps_s: float) -> np.ndarray:
    """Convenience: one satellite's ECEF position at GPS time (no light time, no Sagnac)."""
    pos, _, _ = sat_pos_vel(EphemerisSet([eph]), t_gps_s, with_velocity=False)
    return pos[0]


def select_ephemerides(ephs: Iterable[Ephemeris], t_gps_s: float,
                       max_age_s: float = 4 * 3600.0) -> dict[int, Ephemeris]:
    """Per PRN, the healthy ephemeris whose toe is nearest ``t_gps_s`` (within ``max_age_s``)."""
    best: dict[int, Ephemeris] = {}
    for e in ephs:
        if e.health != 0:
            continue
        age = abs(t_gps_s - e.toe_gps_s)
        if age > max_age_s:
            continue
        cur = best.get(e.prn)
        if cur is None or age < abs(t_gps_s - cur.toe_gps_s):
            best[e.prn] = e
    return best


def semicircles(rad: float) -> float:
    return rad / PI_GPS


def radians(semicircles_: float) -> float:
    return semicircles_ * PI_GPS


__all__ = [
    "Ephemeris", "EphemerisSet", "SatState", "QUANTA", "L1_HZ", "L1_WAVELENGTH_M", "PI_GPS",
    "sat_pos_vel", "sat_clock_s", "sat_clock_drift_sps", "sagnac_rotate",
    "sat_states_for_receiver", "sat_position_ecef", "rac_to_ecef", "select_ephemerides"
]
