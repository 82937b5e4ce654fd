"""GNSS signal-fault hooks: small pure functions the receiver emulators (rover and reference
station) call from their measurement models.  Every function takes the node's FaultBoard and the
sim time ``t_s`` (truth ``t_s``, seconds since scenario start) and returns the fault's effect, or
the neutral value when nothing is active.  ``target`` defaults to every target the board applies
(for the rover: gps_receiver + constellation; for the station: reference_station + constellation),
so a ``constellation`` fault reaches both receivers alike (same value from the same parameters:
no random draw here), while a ``gps_receiver`` fault reaches the rover only.

Sign conventions (docs/faults.md repeats them):
- ``sat_clock_error_m``: metres ADDED to that satellite's pseudorange AND carrier phase (in
  metres; cycles = m / lambda_L1) -- a satellite clock running late lengthens the range.  The
  broadcast clock (af0..af2 in 1019) is NOT changed: that is the fault.  Doppler: add
  ``sat_clock_rate_mps`` (range-rate, + = range growing).
- ``broadcast_ephemeris_error_rac_m``: (radial, along, cross) of BROADCAST minus TRUE orbit.  The
  emitters of broadcast ephemeris (reference station's RTCM 1019, rover's own NAV-PVT solution)
  publish elements displaced by it (``perturbed_ephemeris`` does it to first order); measurements
  stay on the true orbit.
- ``spoofing_offset_enu_m``: the false antenna displacement, ENU at the antenna; the rover
  computes all its ranges (code, carrier, Doppler with ``spoofing_rate_enu_mps``) from
  ``true antenna + offset`` and its clock stays true.
- ``rx_clock_jump_s``: seconds ADDED to the receiver clock bias (pseudorange += c * jump, carrier
  too, receiver time tags shift by it as real clock resets do).
- ``iono_scale``: factor on the ionospheric delay (code +, carrier -, seed eq. 2.18-2.24).
- ``iono_gradient_en_m_per_m``: (east, north) horizontal gradient of the vertical ionospheric
  delay, m per m, ADDED to the field of the receiver that applies it (target gps_receiver: the
  rover only); its zero line passes through the reference station, so the rover's extra slant
  delay is obliquity x gradient . (rover - station), code +, carrier -.
- ``sa_enabled``: SA on/off override (None = the profile decides).
- ``multipath_extra_sigma_m``: an extra code error sigma for that satellite (the emulator draws
  the error from the node's fault generator, ``rng_for(scenario, node, "gnss_faults")``, so the
  receiver's own error streams are untouched; carrier: the same draw / 100).
- ``masked_prns``: the PRNs to drop from this epoch's measurements.
- ``station_position_offset_enu_m``: displacement of the ARP announced in RTCM 1005 (the
  measurements stay from the true position).
- ``gnss_stuck``: True -> the receiver repeats its measurements of the fault's first epoch.
- ``meaconer``: (lat_deg, lon_deg, alt_m, delay_s) of the newest active meaconer, or None; the
  receiver ranges every satellite from the meaconer's antenna (its sky, its atmosphere, the
  satellites at the earlier transmit time) and ADDS |meaconer - antenna| + c delay to code and
  carrier alike (Doppler: the rate of that path); its own clock and noise stay.
- ``week_error``: whole weeks SUBTRACTED from the week the receiver reports (sum over the active
  faults); the rover's encoder applies it to RXM-RAWX week, NAV-TIMEGPS week and the NAV-PVT date.
- ``leap_step_s``: seconds ADDED to the GPS - UTC offset the rover reports (sum over the active
  faults); its UTC time (NAV-PVT) steps back by as much.
- ``jamming_term``: the sum over active jammers of (J/S) / Q, linear (J/S = js_db + ramp_db_per_s
  x elapsed): the receiver's effective C/N0 is 1 / (1 / (C/N0) + term / Rc), Rc = 1.023e6 chip/s.
- ``cycle_slips``: half cycles ADDED to one satellite's carrier-phase ambiguity (+ = the phase
  grows), at the fault's start and every ``every_s`` while it lasts; ``keep_lock`` = the receiver
  does not notice (lock time, halfCyc unchanged).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import replace
from typing import Any

from archytas.faults.board import FaultBoard
from archytas.frames import GM_M3PS2


def _act(board: FaultBoard, kind: str, t_s: float, target: str | None):
    return board.active(kind, t_s, target)


def sat_clock_error_m(board: FaultBoard, t_s: float, prn: int, target: str | None = None) -> float:
    err = 0.0
    for f in _act(board, "sat_clock_step", t_s, target):
        if f.params["prn"] == prn:
            err += f.params["step_m"]
    for f in _act(board, "sat_clock_ramp", t_s, target):
        if f.params["prn"] == prn:
            err += f.params["rate_mps"] * f.elapsed_s(t_s)
    return err


def sat_clock_rate_mps(board: FaultBoard, t_s: float, prn: int, target: str | None = None) -> float:
    return sum(f.params["rate_mps"] for f in _act(board, "sat_clock_ramp", t_s, target)
               if f.params["prn"] == prn)


def broadcast_ephemeris_error_rac_m(board: FaultBoard, t_s: float,
                                    prn: int) -> tuple[float, float, float]:
    r = a = c = 0.0
    for f in _act(board, "bad_ephemeris", t_s, None):
        if f.params["prn"] == prn:
            r += f.params["radial_m"]
            a += f.params["along_m"]
            c += f.params["cross_m"]
    return r, a, c


def perturbed_ephemeris(eph: Any, rac_m: tuple[float, float, float]) -> Any:
    """An ``archytas.gnss.ephemeris.Ephemeris`` whose orbit is displaced by about (radial, along,
    cross) metres, to first order for a near-circular orbit: dA = dr (d sqrt A = dr / (2 sqrt A))
    with delta_n raised by 3/2 n0 dr / A so that the mean motion, hence the along-track position,
    does not drift; dM0 = along / A; cross-track as an inclination change di = cross / A, which
    is a once-per-revolution oscillation of that amplitude (a constant cross-track displacement
    is not an orbit).  IODE/IODC change so that a receiver sees a new ephemeris."""
    dr, da, dc = rac_m
    if dr == 0.0 and da == 0.0 and dc == 0.0:
        return eph
    a_m = eph.sqrt_a_sqrtm ** 2
    n0 = math.sqrt(GM_M3PS2 / a_m ** 3)
    return replace(eph,
                   sqrt_a_sqrtm=eph.sqrt_a_sqrtm + dr / (2.0 * eph.sqrt_a_sqrtm),
                   delta_n_radps=eph.delta_n_radps + 1.5 * n0 * dr / a_m,
                   m0_rad=eph.m0_rad + da / a_m,
                   i0_rad=eph.i0_rad + dc / a_m,
                   iode=(eph.iode + 1) % 256, iodc=(eph.iodc + 1) % 1024)


def spoofing_offset_enu_m(board: FaultBoard, t_s: float) -> tuple[float, float, float]:
    e = n = u = 0.0
    for f in _act(board, "spoofing", t_s, None):
        p, dt = f.params, f.elapsed_s(t_s)
        de = p["offset_e_m"] + p["rate_e_mps"] * dt
        dn = p["offset_n_m"] + p["rate_n_mps"] * dt
        du = p["offset_u_m"] + p["rate_u_mps"] * dt
        mag = math.sqrt(de * de + dn * dn + du * du)
        if mag > p["max_offset_m"] > 0.0:
            k = p["max_offset_m"] / mag
            de, dn, du = de * k, dn * k, du * k
        elif p["max_offset_m"] == 0.0:
            de = dn = du = 0.0
        e, n, u = e + de, n + dn, u + du
    return e, n, u


def spoofing_rate_enu_mps(board: FaultBoard, t_s: float) -> tuple[float, float, float]:
    """Rate of the false offset (for Doppler); zero for a fault held at its ``max_offset_m`` cap."""
    e = n = u = 0.0
    for f in _act(board, "spoofing", t_s, None):
        p, dt = f.params, f.elapsed_s(t_s)
        off = (p["offset_e_m"] + p["rate_e_mps"] * dt, p["offset_n_m"] + p["rate_n_mps"] * dt,
               p["offset_u_m"] + p["rate_u_mps"] * dt)
        if math.sqrt(sum(x * x for x in off)) >= p["max_offset_m"]:
            continue
        e, n, u = e + p["rate_e_mps"], n + p["rate_n_mps"], u + p["rate_u_mps"]
    return e, n, u


def rx_clock_jump_s(board: FaultBoard, t_s: float, target: str | None = None) -> float:
    return sum(f.params["jump_s"] for f in _act(board, "rx_clock_jump", t_s, target))


def iono_scale(board: FaultBoard, t_s: float) -> float:
    k = 1.0
    for f in _act(board, "iono_storm", t_s, None):
        k *= f.params["scale"]
    return k


def iono_gradient_en_m_per_m(
    board: FaultBoard, t_s: float, target: str | None = None
) -> tuple[float, float]:
    ge = gn = 0.0
    for f in _act(board, "iono_gradient", t_s, target):
        g = f.params["gradient_mm_per_km"] * 1e-6  # mm/km = 1e-6 m/m
        az = math.radians(f.params["direction_deg"])
        ge += g * math.sin(az)
        gn += g * math.cos(az)
    return ge, gn


def sa_enabled(board: FaultBoard, t_s: float) -> bool | None:
    faults = _act(board, "sa_toggle", t_s, None)
    return faults[-1].params["enabled"] if faults else None  # the newest toggle wins


def multipath_extra_sigma_m(board: FaultBoard, t_s: float, prn: int,
                            target: str | None = None) -> float:
    var = 0.0
    for f in _act(board, "multipath_burst", t_s, target):
        if f.params["prn"] in (0, prn):
            var += f.params["sigma_m"] ** 2
    return math.sqrt(var)


def meaconer(board: FaultBoard, t_s: float,
             target: str | None = None) -> tuple[float, float, float, float] | None:
    """(lat_deg, lon_deg, alt_m, delay_s) of the newest active meaconing fault, or None."""
    faults = _act(board, "meaconing", t_s, target)
    if not faults:
        return None
    p = faults[-1].params  # the strongest (newest) rebroadcast captures the receiver
    return p["lat_deg"], p["lon_deg"], p["alt_m"], p["delay_us"] * 1e-6


def week_error(board: FaultBoard, t_s: float, target: str | None = None) -> int:
    return int(sum(f.params["weeks"] for f in _act(board, "week_rollover", t_s, target)))


def leap_step_s(board: FaultBoard, t_s: float, target: str | None = None) -> int:
    return int(sum(f.params["step_s"] for f in _act(board, "leap_second", t_s, target)))


def jamming_term(board: FaultBoard, t_s: float, target: str | None = None) -> float:
    """Sum of (J/S) / Q over the active jammers, linear (0.0: none): interference powers add."""
    term = 0.0
    for f in _act(board, "jamming", t_s, target):
        js_db = f.params["js_db"] + f.params["ramp_db_per_s"] * f.elapsed_s(t_s)
        term += 10.0 ** (js_db / 10.0) / f.params["q"]
    return term


def cycle_slips(board: FaultBoard, t_prev_s: float | None, t_s: float, prn: int,
                target: str | None = None) -> list[tuple[int, bool]]:
    """The injected slips of one satellite in the epoch interval (t_prev_s, t_s]: (half cycles,
    keep_lock) per slip, in time order.  A fault slips at its start and, with ``every_s`` > 0,
    again every ``every_s`` while it lasts; asked at each epoch while it is active, so a window
    shorter than the epoch interval may fall between two epochs and slip nothing."""
    out: list[tuple[int, bool]] = []
    lo = -math.inf if t_prev_s is None else t_prev_s
    for f in _act(board, "cycle_slip", t_s, target):
        if f.params["prn"] not in (0, prn):
            continue
        halves = int(round(2.0 * f.params["cycles"]))
        if halves == 0:
            continue
        every = f.params["every_s"]
        t0 = t_s - f.elapsed_s(t_s)  # the fault's start
        k_hi = 0 if every <= 0.0 else int(math.floor((t_s - t0) / every + 1e-9))
        for k in range(k_hi + 1):
            tk = t0 + k * every
            if lo < tk <= t_s:
                out.append((halves, bool(f.params["keep_lock"])))
    return out


def masked_prns(board: FaultBoard, t_s: float, sats: Iterable[tuple[int, float, float]],
                heading_deg: float = 0.0, target: str | None = None,
                sats_body: Iterable[tuple[int, float, float]] | None = None) -> set[int]:
    """``sats``: (prn, azimuth_deg true, elevation_deg) of the satellites above the mask.
    ``heading_deg``: true heading, for ``frame = body`` sectors (azimuth from the nose).
    ``sats_body`` (optional, same PRNs): (prn, azimuth_deg from the nose clockwise, elevation_deg
    above the body x-y plane) from the full attitude; when given, ``frame = body`` sectors use it
    (``max_elev_deg`` is then an elevation above the wing plane, so a bank tilts the mask with
    the wings), and ``heading_deg`` is not used."""
    faults = _act(board, "sky_mask", t_s, target)
    if not faults:
        return set()
    sats = list(sats)
    body = list(sats_body) if sats_body is not None else None
    out: set[int] = set()
    for f in faults:
        p = f.params
        if p["mode"] == "lowest":
            ranked = sorted(sats, key=lambda s: (s[2], s[0]))
            out.update(s[0] for s in ranked[: p["n"]])
            continue
        lo, hi = p["az_from_deg"] % 360.0, p["az_to_deg"] % 360.0
        if p["frame"] == "body" and body is not None:
            for prn, az_b, el_b in body:
                rel = az_b % 360.0
                inside = (lo <= rel <= hi) if lo <= hi else (rel >= lo or rel <= hi)
                if inside and el_b <= p["max_elev_deg"]:
                    out.add(prn)
            continue
        for prn, az, el in sats:
            rel = (az - (heading_deg if p["frame"] == "body" else 0.0)) % 360.0
            inside = (lo <= rel <= hi) if lo <= hi else (rel >= lo or rel <= hi)
            if inside and el <= p["max_elev_deg"]:
                out.add(prn)
    return out


def station_position_offset_enu_m(board: FaultBoard, t_s: float) -> tuple[float, float, float]:
    e = n = u = 0.0
    for f in _act(board, "wrong_station_position", t_s, None):
        e += f.params["de_m"]
        n += f.params["dn_m"]
        u += f.params["du_m"]
    return e, n, u


def gnss_stuck(board: FaultBoard, t_s: float, target: str | None = None) -> bool:
    return bool(_act(board, "stuck", t_s, target))
