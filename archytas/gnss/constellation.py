"""GPS constellations: the nominal 24-slot constellation, YUMA almanacs and RINEX navigation files.

Nominal constellation
---------------------
GPS Standard Positioning Service Performance Standard (US DoD, October 2001), section 3.1, Table
3-1 "Reference Orbit Slot Assignments as of the Defined Epoch" (repeated as Table 3.2-2 of the
2008 edition): six planes A-F, RAAN 272.847 deg + 60 deg k (FK5/J2000), four slots per plane with
the arguments of latitude below, at the defined epoch 0000Z 1 July 1993 with Greenwich hour angle
18 h 36 min 14.4 s; semi-major axis 26 559.7 km, inclination 55 deg, eccentricity 0.00 (allowed
0.00-0.02).  PRN n is assigned to slot n in the order A1, A2, ..., F4 (a convention of ours).

The standard keeps the constellation by station-keeping its ground tracks (Groundtrack Equatorial
Crossing +-2 deg), so we propagate it to any scenario epoch the way it is maintained: every plane
regresses at the J2 nodal rate and every satellite makes exactly two revolutions while the Earth
turns once relative to the node, so the ground tracks repeat.  The result is a deterministic,
realistic geometry for any date (not the real sky of that date).

Satellite clocks: each PRN gets a fixed, plausible af0 (|af0| < 0.3 ms), af1 (|af1| < 5e-12) and
TGD (|TGD| < 10 ns) from a PRN-keyed generator (independent of the scenario seed).

Broadcast ephemerides are issued every 2 h (toe on even hours, IODE = IODC = toe index mod 256)
and quantized to the navigation-message LSBs; the "true" orbit the receivers range to is the
unquantized one (the difference, at the cm level, is part of the ephemeris error).
"""

from __future__ import annotations

import datetime as _dt
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np

from archytas.frames import GM_M3PS2, OMEGA_E_DOT_RADPS, ecef_to_enu_matrix, geodetic_to_ecef
from archytas.gnss.ephemeris import SECONDS_PER_WEEK, Ephemeris, EphemerisSet
from archytas.gnss.seed_sky import SEED_ORIGIN_DEG, SEED_SKY_PRNS, seed_sky_enu
from archytas.gpstime import GPS_EPOCH_UTC, GPSTime

# SPS PS 2001 Table 3-1: slot -> (RAAN deg, argument of latitude deg)
NOMINAL_SLOTS: tuple[tuple[str, float, float], ...] = (
    ("A1", 272.847, 268.126), ("A2", 272.847, 161.786), ("A3", 272.847, 11.676), ("A4", 272.847, 41.806),
    ("B1", 332.847, 80.956), ("B2", 332.847, 173.336), ("B3", 332.847, 309.976), ("B4", 332.847, 204.376),
    ("C1", 32.847, 111.876), ("C2", 32.847, 11.796), ("C3", 32.847, 339.666), ("C4", 32.847, 241.556),
    ("D1", 92.847, 135.226), ("D2", 92.847, 265.446), ("D3", 92.847, 35.156), ("D4", 92.847, 167.356),
    ("E1", 152.847, 197.046), ("E2", 152.847, 302.596), ("E3", 152.847, 66.066), ("E4", 152.847, 333.686),
    ("F1", 212.847, 238.886), ("F2", 212.847, 345.226), ("F3", 212.847, 105.206), ("F4", 212.847, 135.346),
)
NOMINAL_EPOCH_UTC = _dt.datetime(1993, 7, 1, tzinfo=_dt.UTC)
NOMINAL_GHA_DEG = (18 + 36 / 60 + 14.4 / 3600) * 15.0  # Greenwich hour angle at the epoch
NOMINAL_A_M = 26_559_700.0
NOMINAL_INC_DEG = 55.0
J2 = 1.08262668e-3  # WGS-84 (EGM96) second zonal harmonic
EARTH_RADIUS_M = 6_378_137.0
EPHEMERIS_PERIOD_S = 7200.0


def _wrap_pi(x: float) -> float:
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def rereference(eph: Ephemeris, week: int, toe_s: float) -> Ephemeris:
    """The same Keplerian orbit and clock referred to a new (week, toe).  Exact for ephemerides
    without harmonic terms (almanacs, the nominal constellation): M0 advances by n dt, i0 by
    IDOT dt, and Omega0 (IS-GPS-200's longitude of the node at the weekly epoch) by
    OmegaDot dt - omega_e (whole weeks) ; af0 by af1 dt + af2 dt^2 (af1 by 2 af2 dt)."""
    dt = (week - eph.week) * SECONDS_PER_WEEK + (toe_s - eph.toe_s)
    dtc = (week - eph.week) * SECONDS_PER_WEEK + (toe_s - eph.toc_s)
    n = math.sqrt(GM_M3PS2 / eph.sqrt_a_sqrtm**6) + eph.delta_n_radps
    om0 = eph.omega0_rad + eph.omega_dot_radps * dt - OMEGA_E_DOT_RADPS * (week - eph.week) * SECONDS_PER_WEEK
    return replace(
        eph, week=week, toe_s=toe_s, toc_s=toe_s,
        m0_rad=_wrap_pi(eph.m0_rad + n * dt),
        i0_rad=eph.i0_rad + eph.idot_radps * dt,
        omega0_rad=_wrap_pi(om0),
        af0_s=eph.af0_s + eph.af1_sps * dtc + eph.af2_sps2 * dtc * dtc,
        af1_sps=eph.af1_sps + 2.0 * eph.af2_sps2 * dtc,
    )


def nominal_clock(prn: int) -> tuple[float, float, float]:
    """A PRN's fixed, plausible af0 (s), af1 (s/s) and TGD (s), independent of the scenario seed."""
    rng = np.random.default_rng([0x6E0C, prn])
    return (float(rng.uniform(-3e-4, 3e-4)), float(rng.uniform(-5e-12, 5e-12)),
            float(rng.uniform(-1e-8, 1e-8)))


def nominal_reference_ephemerides(clock_ref_gps_s: float | None = None) -> list[Ephemeris]:
    """The 24 slots as (unquantized) ephemerides at the SPS PS defined epoch (1 July 1993)."""
    t0 = GPSTime.from_utc(NOMINAL_EPOCH_UTC)
    inc = math.radians(NOMINAL_INC_DEG)
    a = NOMINAL_A_M
    n0 = math.sqrt(GM_M3PS2 / a**3)
    # J2 nodal regression of a circular orbit (e.g. Vallado, Fundamentals of Astrodynamics, 9-41)
    om_dot = -1.5 * n0 * J2 * (EARTH_RADIUS_M / a) ** 2 * math.cos(inc)
    u_dot = 2.0 * (OMEGA_E_DOT_RADPS - om_dot)  # two revolutions per rotation w.r.t. the node
    out = []
    for k, (_slot, raan_deg, arglat_deg) in enumerate(NOMINAL_SLOTS):
        prn = k + 1
        lan0 = math.radians(raan_deg - NOMINAL_GHA_DEG)  # Earth-fixed node longitude at t0
        af0, af1, tgd = nominal_clock(prn)
        out.append(Ephemeris(
            prn=prn, week=t0.week, toe_s=t0.tow_s, toc_s=t0.tow_s,
            sqrt_a_sqrtm=math.sqrt(a), e=0.0, i0_rad=inc,
            omega0_rad=_wrap_pi(lan0 + OMEGA_E_DOT_RADPS * t0.tow_s),
            omega_rad=0.0, m0_rad=_wrap_pi(math.radians(arglat_deg)),
            delta_n_radps=u_dot - n0, omega_dot_radps=om_dot,
            af0_s=af0, af1_sps=af1, tgd_s=tgd, ura_index=0,
        ))
    return out


# the seed's sky (archytas.gnss.seed_sky): where a line of sight meets the orbit sphere above 55 deg
# of latitude, the satellite's orbit is inclined this much more than that latitude
SEED_SKY_INC_MARGIN_DEG = 0.5


def _point_on_orbit_sphere(rx_ecef: np.ndarray, u_ecef: np.ndarray, a_m: float) -> np.ndarray:
    """Where the ray rx + rho u (rho > 0) meets the sphere |p| = a."""
    b = float(rx_ecef @ u_ecef)
    rho = -b + math.sqrt(b * b - float(rx_ecef @ rx_ecef) + a_m * a_m)
    return rx_ecef + rho * u_ecef


def seed_sky_ephemerides(epoch_gps_s: float) -> list[Ephemeris]:
    """Six circular Keplerian ephemerides (unquantized, toe at the epoch's even hour) whose
    satellites are on the seed's Appendix A lines of sight from its origin at ``epoch_gps_s``.

    IS-GPS-200 Table 20-IV with e = 0, omega = 0, delta_n = 0: u = M,
    (x', y') = r (cos u, sin u), Omega_k = Omega0 + (OmegaDot - omega_e) t_k - omega_e toe,
    z = y' sin i.  Solved for M0 and Omega0 given the satellite's ECEF position p:
    sin u = z / (r sin i) (the ascending branch, cos u >= 0), Omega_k = atan2(y, x) -
    atan2(y' cos i, x')."""
    lat = math.radians(SEED_ORIGIN_DEG[0])
    lon = math.radians(SEED_ORIGIN_DEG[1])
    rx = geodetic_to_ecef(lat, lon, 0.0)
    enu_to_ecef = ecef_to_enu_matrix(lat, lon).T
    ep = GPSTime.from_seconds(float(epoch_gps_s))
    toe = math.floor(ep.tow_s / EPHEMERIS_PERIOD_S) * EPHEMERIS_PERIOD_S
    tk = ep.tow_s - toe
    a = NOMINAL_A_M
    n0 = math.sqrt(GM_M3PS2 / a**3)
    out = []
    for k, u_enu in enumerate(seed_sky_enu()):
        prn = SEED_SKY_PRNS[k]
        p = _point_on_orbit_sphere(rx, enu_to_ecef @ u_enu, a)
        lat_geoc = math.asin(p[2] / a)
        inc = math.radians(max(NOMINAL_INC_DEG, math.degrees(abs(lat_geoc)) + SEED_SKY_INC_MARGIN_DEG))
        u = math.asin(max(-1.0, min(1.0, p[2] / (a * math.sin(inc)))))
        xp, yp = a * math.cos(u), a * math.sin(u)
        om_k = math.atan2(p[1], p[0]) - math.atan2(yp * math.cos(inc), xp)
        # J2 nodal regression of a circular orbit, as the nominal constellation's
        om_dot = -1.5 * n0 * J2 * (EARTH_RADIUS_M / a) ** 2 * math.cos(inc)
        om0 = om_k - (om_dot - OMEGA_E_DOT_RADPS) * tk + OMEGA_E_DOT_RADPS * toe
        m0 = u - n0 * tk
        af0, af1, tgd = nominal_clock(prn)  # the nominal constellation's plausible clocks
        out.append(Ephemeris(
            prn=prn, week=ep.week, toe_s=toe, toc_s=toe, sqrt_a_sqrtm=math.sqrt(a), e=0.0,
            i0_rad=inc, omega0_rad=_wrap_pi(om0), omega_rad=0.0, m0_rad=_wrap_pi(m0),
            omega_dot_radps=om_dot, af0_s=af0, af1_sps=af1, tgd_s=tgd,
        ))
    return out



class Constellation:
    """The space segment for one scenario: per PRN, the true orbit/clock the receivers range to
    (``truth_set``) and the broadcast ephemeris the navigation message carries (``broadcast``).

    ``kind``: "nominal-24" (default), "seed-appendix-a" (the seed's six-satellite sky over its
    origin at the epoch, ``archytas.gnss.seed_sky``), or a path to a YUMA almanac (``.alm``/``.yuma``/``.txt``
    containing "ID:") or a RINEX 2/3 GPS navigation file."""

    def __init__(self, epoch_gps_s: float, source: str = "nominal-24"):
        self.epoch_gps_s = float(epoch_gps_s)
        self.source = source
        self._records: dict[int, list[Ephemeris]] = {}
        self._keplerian = True  # rereference() is exact (no harmonic terms)
        if source in ("nominal-24", "nominal", "", "seed-appendix-a"):
            if source == "seed-appendix-a":
                refs = seed_sky_ephemerides(self.epoch_gps_s)
            else:
                refs = nominal_reference_ephemerides()
            # clocks referred to the scenario epoch (keeps af0 bounded whatever the date)
            ep = GPSTime.from_seconds(self.epoch_gps_s)
            refs = [replace(rereference(e, ep.week, _toe_for(ep.tow_s)),
                            af0_s=e.af0_s, af1_sps=e.af1_sps) for e in refs]
            self._reference = {e.prn: e for e in refs}
        else:
            path = Path(source)
            text = path.read_text(errors="replace")
            if "ID:" in text and "Eccentricity" in text:
                ephs = load_yuma(text, GPSTime.from_seconds(self.epoch_gps_s).week)
            else:
                ephs = load_rinex_nav(text)
                self._keplerian = False
            if not ephs:
                raise ValueError(f"{source}: no GPS ephemerides found")
            if self._keplerian:
                self._reference = {}
                for e in ephs:  # the almanac nearest the epoch per PRN
                    cur = self._reference.get(e.prn)
                    if cur is None or abs(e.toe_gps_s - epoch_gps_s) < abs(cur.toe_gps_s - epoch_gps_s):
                        self._reference[e.prn] = e
            else:
                for e in ephs:
                    self._records.setdefault(e.prn, []).append(e)
                self._reference = {}
                for prn, lst in self._records.items():
                    best = min(lst, key=lambda e: abs(e.toe_gps_s - epoch_gps_s))
                    if abs(best.toe_gps_s - epoch_gps_s) <= 4 * 3600.0 and best.health == 0:
                        self._reference[prn] = best.quantized()
                if not self._reference:
                    raise ValueError(f"{source}: no healthy ephemeris within 4 h of the scenario epoch")
        self.prns = tuple(sorted(self._reference))
        self._truth_cache: dict[float, EphemerisSet] = {}
        self._bcast_cache: dict[tuple[int, float], Ephemeris] = {}

    def toe_for(self, t_gps_s: float) -> tuple[int, float]:
        g = GPSTime.from_seconds(t_gps_s)
        return g.week, _toe_for(g.tow_s)

    def truth_set(self, t_gps_s: float) -> EphemerisSet:
        """EphemerisSet (all PRNs, order ``self.prns``) describing the true orbits near t."""
        if not self._keplerian:
            key = 0.0
        else:
            week, toe = self.toe_for(t_gps_s)
            key = week * SECONDS_PER_WEEK + toe
        es = self._truth_cache.get(key)
        if es is None:
            if self._keplerian:
                es = EphemerisSet([rereference(self._reference[p], week, toe) for p in self.prns])
            else:
                es = EphemerisSet([self._reference[p] for p in self.prns])
            if len(self._truth_cache) > 8:
                self._truth_cache.clear()
            self._truth_cache[key] = es
        return es

    def broadcast(self, prn: int, t_gps_s: float) -> Ephemeris:
        """The broadcast (navigation-message, quantized) ephemeris of ``prn`` current at t."""
        if not self._keplerian:
            return self._reference[prn]
        week, toe = self.toe_for(t_gps_s)
        key = (prn, week * SECONDS_PER_WEEK + toe)
        e = self._bcast_cache.get(key)
        if e is None:
            idx = int((week * SECONDS_PER_WEEK + toe) // EPHEMERIS_PERIOD_S)
            iode = idx % 256
            e = replace(rereference(self._reference[prn], week, toe), iode=iode, iodc=iode).quantized()
            self._bcast_cache[key] = e
        return e


def _toe_for(tow_s: float) -> float:
    return math.floor(tow_s / EPHEMERIS_PERIOD_S) * EPHEMERIS_PERIOD_S


# ------------------------------------------------------------------ YUMA almanac

_YUMA_KEYS = {
    "id": "prn", "health": "health", "eccentricity": "e", "time of applicability": "toa",
    "orbital inclination": "i0", "rate of right ascen": "omega_dot", "sqrt": "sqrt_a",
    "right ascen at week": "omega0", "argument of perigee": "omega", "mean anom": "m0",
    "af0": "af0", "af1": "af1", "week": "week",
}


def load_yuma(text: str, ref_week: int) -> list[Ephemeris]:
    """Parse a YUMA almanac (as published by the US Coast Guard NAVCEN).  The 10-bit almanac
    week is resolved to the full week nearest ``ref_week``."""
    out = []
    cur: dict[str, float] = {}

    def flush():
        try:
            _flush()
        except (ValueError, OverflowError) as exc:  # e.g. "ID: inf" (int() of inf / nan)
            raise ValueError(f"YUMA almanac: record {cur.get('prn')!r} cannot be read: "
                             f"{type(exc).__name__}: {exc}") from None

    def _flush():
        if "prn" in cur and "sqrt_a" in cur:
            wk = int(cur.get("week", ref_week % 1024))
            week = wk + 1024 * round((ref_week - wk) / 1024)
            toa = float(cur.get("toa", 0.0))
            out.append(Ephemeris(
                prn=int(cur["prn"]), week=int(week), toe_s=toa, toc_s=toa,
                sqrt_a_sqrtm=cur["sqrt_a"], e=cur.get("e", 0.0), i0_rad=cur.get("i0", 0.0),
                omega0_rad=cur.get("omega0", 0.0), omega_rad=cur.get("omega", 0.0),
                m0_rad=cur.get("m0", 0.0), omega_dot_radps=cur.get("omega_dot", 0.0),
                af0_s=cur.get("af0", 0.0), af1_sps=cur.get("af1", 0.0),
                health=int(cur.get("health", 0)),
            ))

    for line in text.splitlines():
        if line.strip().startswith("****"):
            flush()
            cur = {}
            continue
        if ":" not in line:
            continue
        k, _, v = line.partition(":")
        k = re.sub(r"\(.*?\)", "", k).strip().lower()
        for prefix, name in _YUMA_KEYS.items():
            if k.startswith(prefix):
                try:
                    cur[name] = float(v.split()[0])
                except (ValueError, IndexError):
                    pass
                break
    flush()
    return out


# ------------------------------------------------------------------ RINEX navigation files


def _rnx_floats(s: str, start: int, count: int = 4) -> list[float]:
    out = []
    for k in range(count):
        f = s[start + 19 * k:start + 19 * (k + 1)].strip().replace("D", "E").replace("d", "e")
        out.append(float(f) if f else 0.0)
    return out


_RNX3_LINES = {"G": 8, "E": 8, "C": 8, "J": 8, "I": 8, "R": 4, "S": 4}


class RinexError(ValueError):
    """A RINEX navigation file whose GPS record cannot be read (the message names the line)."""


def load_rinex_nav(text: str) -> list[Ephemeris]:
    """Parse the GPS records of a RINEX 2.x ("N" file) or 3.x/4.x-style navigation file.  Other
    constellations' records in a mixed 3.x file are skipped.  A GPS record that cannot be read
    raises ``RinexError`` (a ValueError)."""
    lines = text.splitlines()
    try:
        head_end = next(i for i, ln in enumerate(lines) if "END OF HEADER" in ln)
    except StopIteration:
        return []
    try:
        version = float(lines[0][:9]) if lines and lines[0][:9].strip() else 2.0
    except ValueError:
        raise RinexError(f"RINEX header: version {lines[0][:9]!r} is not a number") from None
    body = [ln for ln in lines[head_end + 1:] if ln.strip()]
    out: list[Ephemeris] = []
    i = 0
    while i < len(body):
        first = i
        try:
            ln = body[i]
            if version >= 3:
                sys_ = ln[0]
                n = _RNX3_LINES.get(sys_, 8)
                rec = body[i:i + n]
                i += n
                if sys_ != "G" or len(rec) < 8:
                    continue
                prn = int(ln[1:3])
                y, mo, d, h, mi = (int(x) for x in ln[4:23].split()[:5])
                sec = float(ln[4:23].split()[5])
                first_col = 23
                col = 4
            else:
                rec = body[i:i + 8]
                i += 8
                if len(rec) < 8:
                    break
                prn = int(ln[0:2])
                parts = ln[2:22].split()
                y, mo, d, h, mi = (int(float(x)) for x in parts[:5])
                sec = float(parts[5])
                y += 2000 if y < 80 else (1900 if y < 100 else 0)
                first_col = 22
                col = 3
            af0, af1, af2 = _rnx_floats(rec[0], first_col, 3)
            v = [_rnx_floats(r, col) for r in rec[1:8]]
            iode, crs, dn, m0 = v[0]
            cuc, e, cus, sqa = v[1]
            toe, cic, om0, cis = v[2]
            i0, crc, om, omd = v[3]
            idot, l2c, week, l2p = v[4]
            _acc, health, tgd, iodc = v[5]
            fit = v[6][1]
            toc_gps_s = (_dt.datetime(y, mo, d, h, mi, tzinfo=_dt.UTC)
                         + _dt.timedelta(seconds=sec) - GPS_EPOCH_UTC).total_seconds()  # GPS time
            out.append(Ephemeris(
                prn=prn, week=int(week), toe_s=toe, toc_s=toc_gps_s - int(week) * SECONDS_PER_WEEK,
                sqrt_a_sqrtm=sqa, e=e, i0_rad=i0, omega0_rad=om0, omega_rad=om, m0_rad=m0,
                delta_n_radps=dn, idot_radps=idot, omega_dot_radps=omd, cuc_rad=cuc, cus_rad=cus,
                crc_m=crc, crs_m=crs, cic_rad=cic, cis_rad=cis, af0_s=af0, af1_sps=af1,
                af2_sps2=af2, tgd_s=tgd, iode=int(iode), iodc=int(iodc), health=int(health),
                fit_interval_flag=1 if fit > 4 else 0, l2_code=int(l2c), l2p_flag=int(l2p),
            ))
        except (IndexError, ValueError, OverflowError) as exc:
            # found by fuzzing: a short epoch line escaped as IndexError; a field that is not a
            # number, or a date out of range, as a bare ValueError / OverflowError
            raise RinexError(f"RINEX navigation record at data line {first + 1} "
                             f"({body[first][:24].strip()!r}): {type(exc).__name__}: {exc}"
                             ) from None
    return out
