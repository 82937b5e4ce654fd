"""Differential GPS corrections, the seed's "DELTAS" (III.A-B), formed in the nav computer from
what the reference station sends over the air (RTCM 1005 + 1019 + 1004), applied to the rover's
RXM-RAWX pseudoranges by satellite.

Base side, at each base epoch t_b, for every satellite i with a broadcast ephemeris (1019):

    sat_i      = satellite position at transmit time, rotated into the reception frame (Sagnac),
                 IS-GPS-200 Table 20-IV via ``archytas.gnss.ephemeris.sat_states_for_receiver``
    rho_i      = |sat_i - ARP|, ARP the surveyed position of the 1005 (never the scenario's)
    delta_i    = PR_i + c dt_sv_i - A_i(base) - rho_i          (seed III.A "DELTAS": the error in
                 the base pseudorange, after the same "correct Pseudoranges" step as the aircraft:
                 broadcast SV clock and the seed's atmosphere models A = iono + tropo)
    c b_base   = the base clock, common to all delta_i (``BaseClockCarry``): each satellite keeps
                 the offset it had against the clock when it joined, and the clock is the mean of
                 delta_i - offset_i.  Over a fixed set that telescopes (its error stays one
                 epoch's mean noise; a running median of the changes random-walks: 5.7 sigma
                 after 260 epochs); a satellite rising or setting does not step it, and one
                 satellite's own step (a constellation clock step, a new bad broadcast orbit) is
                 set aside and that satellite re-joins, instead of leaking 1/n of the step into
                 every correction.  The common-mode term left is absorbed by the rover's clock.
    D_i        = delta_i - c b_base                              (the correction sent to the rover)
    Ddot_i     = least-squares slope of D_i over the last ``RATE_WINDOW_EPOCHS`` base epochs with
                 the same IODE (RTCM SC-104's range-rate correction, formed here from successive
                 1004s; RTCM 3 sends none)

Rover side, at a rover epoch t_r, with the latest base epoch t_b <= t_r (its age t_r - t_b):

    PR_corr_i  = PR_i + c dt_sv_i - A_i(rover) - (D_i + Ddot_i (t_r - t_b))   (mode "dgps")
    rr_corr_i  = -lambda Doppler_i - Ddot_i                      (the range rate, alike)

and its 1-sigma (``DgpsSigmaModel``): the rover's own noise estimate (RXM-RAWX prStdev) and the
airborne multipath of RTCA DO-229 J.2.4, the ground station's error after the GBAS ground
accuracy curve (no sigma in RTCM 1004), the troposphere and ionosphere decorrelation over the
baseline (RTCA DO-253: refractivity uncertainty with the height difference, vertical ionospheric
gradient with the distance), and the correction's age (the prediction variance of its rate).

so satellite position, SV clock, SA, ephemeris and atmospheric errors common to both receivers
cancel (seed III.B) and what is left is the two receivers' noise, multipath, the atmosphere's
decorrelation over the baseline and the clock difference (an estimator state).  When the
corrections are older than ``max_age_s`` (10-30 s, coast guard DGPS practice), or fewer than four
satellites have one, the epoch goes out standalone: PR + c dt_sv - A(rover) with the broadcast
coefficients (AID-HUI) -- mode "standalone", and the change is reported (``mode_changed``).
Satellites whose ephemeris has not been received over the air are never used.

Receiver time tags: a receiver's measurement time is its own clock's (u-blox RXM-RAWX rcvTow),
so with a clock offset b the satellites must be placed at t_tag - b (RTKLIB's transmit time
t_tag - PR/c does this implicitly).  ``_sat_states`` estimates b from the epoch itself (median of
PR + c dt_sv - range over c) and, when |b| > ``RX_CLOCK_RETAG_S``, evaluates the orbits again at
t_tag - b: an unannounced 1 ms clock jump would otherwise misplace every satellite by ~4 m along
its orbit (range errors up to |range rate| x 1 ms ~ 0.8 m, different per satellite).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from archytas.contracts.rtcm3 import GpsEphemerisMsg, RtcmObservations, StationPosition
from archytas.contracts.ubx import GNSS_ID_GPS, IonoUtc, RawxEpoch
from archytas.frames import C_MPS, ecef_to_enu_matrix, ecef_to_geodetic
from archytas.gnss.ephemeris import Ephemeris, EphemerisSet, sat_states_for_receiver
from nav_computer.estimators.hatch import L1_WAVELENGTH_M
from nav_computer.types import GnssEpoch, SatObservation

# (t_gps_s, lat, lon, alt, az (n,), el (n,), iono coefficients or None) -> (iono_m (n,), tropo_m (n,))
RX_CLOCK_RETAG_S = 1e-6  # above this receiver clock offset the orbits are evaluated at t - b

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
            i_m = atm.iono_delay_m(coeffs, lat, lon, el, az, t_gps_s % 604_800.0, obliquity=True)
        else:
            i_m = np.zeros(len(el))
        pa, tc = atm.standard_atmosphere(alt)
        return np.asarray(i_m, float), np.asarray(atm.tropo_delay_m(el, pa, tc), float)

    return fn


def robust_inliers(x: np.ndarray, k: float = 5.0, floor: float = 0.5) -> np.ndarray:
    """Mask of the values within k robust sigmas (1.4826 MAD, at least ``floor``) of the median;
    at least the median itself is kept."""
    med = float(np.median(x))
    spread = max(1.4826 * float(np.median(np.abs(x - med))), floor)
    keep = np.abs(x - med) <= k * spread
    return keep if keep.any() else np.abs(x - med) == np.min(np.abs(x - med))


class BaseClockCarry:
    """c b_base epoch by epoch (module doc).  Each satellite keeps the offset o_i = delta_i - c b
    it had when it joined; the clock is the mean over the satellites of delta_i - o_i.  Over a
    fixed set that is mean(delta) minus a constant, so the carried clock telescopes: its error
    is one epoch's mean noise, however long the run (a running median of the changes does not
    telescope and random-walks).  A satellite joining takes its offset against the clock of the
    others (no step); a satellite whose change is far from the others' (5 robust sigmas, at
    least ``floor_m``: its own clock step, a new bad orbit) is left out of that epoch's mean and
    re-joins with a new offset, so its step never leaks into the other corrections."""

    def __init__(self, floor_m: float = 1.0) -> None:
        self.floor_m = floor_m
        self.clock_m: float | None = None
        self.offsets: dict[int, float] = {}
        self.rejoined = 0

    def update(self, raw_m: dict[int, float]) -> float:
        common = [p for p in raw_m if p in self.offsets]
        if self.clock_m is None or not common:
            self.clock_m = float(np.mean(list(raw_m.values())))
            self.offsets = {p: d - self.clock_m for p, d in raw_m.items()}
            return self.clock_m
        terms = np.array([raw_m[p] - self.offsets[p] for p in common])
        keep = robust_inliers(terms - self.clock_m, floor=self.floor_m)
        self.clock_m = float(np.mean(terms[keep]))
        kept = {p for p, k in zip(common, keep, strict=False) if k}
        self.rejoined += len(common) - len(kept)
        self.offsets = {p: (self.offsets[p] if p in kept else d - self.clock_m)
                        for p, d in raw_m.items()}
        return self.clock_m


RATE_WINDOW_EPOCHS = 10  # base epochs in the correction-rate fit (10 s at 1 Hz)


class CorrectionRates:
    """Per satellite, the least-squares slope of D_i over the last ``RATE_WINDOW_EPOCHS`` base
    epochs with the same IODE, and the slope's variance from the fit's residuals
    (s^2 / sum (t - t_mean)^2, s^2 floored at (2 cm)^2 -- the 1004 pseudorange LSB, DF011)."""

    def __init__(self, window: int = RATE_WINDOW_EPOCHS) -> None:
        self.window = window
        self._hist: dict[int, tuple[int, list[tuple[float, float]]]] = {}

    def update(self, t_s: float, d_m: dict[int, float], iode: dict[int, int]) -> dict:
        for prn in [p for p in self._hist if p not in d_m]:
            del self._hist[prn]  # not in this epoch: the series restarts when it comes back
        out = {}
        for prn, d in d_m.items():
            h = self._hist.get(prn)
            if h is None or h[0] != iode[prn]:
                h = (iode[prn], [])
                self._hist[prn] = h
            h[1].append((t_s, d))
            del h[1][:-self.window]
            if len(h[1]) >= 3:
                out[prn] = _slope(h[1])
        return out


def _slope(pts: list[tuple[float, float]]) -> tuple[float, float]:
    t = np.array([p[0] for p in pts])
    y = np.array([p[1] for p in pts])
    tc = t - t.mean()
    sxx = float(tc @ tc)
    if sxx <= 0.0:
        return 0.0, 0.0
    b = float(tc @ (y - y.mean())) / sxx
    res = y - y.mean() - b * tc
    s2 = max(float(res @ res) / max(len(pts) - 2, 1), 0.02**2)
    return b, s2 / sxx


@dataclass
class DgpsSigmaModel:
    """1-sigma of a DGPS-corrected pseudorange, what a nav computer can know (no truth):

    rover noise      the receiver's own estimate, RXM-RAWX prStdev (per measurement)
    rover multipath  RTCA DO-229 J.2.4 airborne: 0.13 + 0.53 exp(-el / 10 deg) m
    station noise    as the rover's (the same satellite's prStdev: RTCM 1004 carries no sigma)
    station mp       RTCA DO-253 / ED-114 GBAS ground accuracy designator B curve:
                     sqrt((a0 + a1 exp(-el / th0))^2 + a2^2), a0 0.16 m, a1 1.07 m, th0 15.5 deg,
                     a2 0.08 m, at the base's own elevation of the satellite
    troposphere      RTCA DO-253 (GBAS Type 2 message): sigma_N h0 1e-6 / sqrt(0.002 + sin^2 el)
                     (1 - exp(-dh / h0)), sigma_N 10 (refractivity uncertainty), h0 7600 m
    ionosphere       RTCA DO-253: F_pp sigma_vig x, sigma_vig 4 mm/km, x the baseline (no
                     smoothing), F_pp the thin-shell obliquity at 350 km
    age              the correction rate's prediction variance (``CorrectionRates``)
    floor            ``floor_m`` (NAV_DGPS_SIG_M) in root-sum-square
    """

    floor_m: float = 0.0
    gad_a0_m: float = 0.16
    gad_a1_m: float = 1.07
    gad_th0_deg: float = 15.5
    gad_a2_m: float = 0.08
    sigma_n: float = 10.0
    h0_m: float = 7600.0
    sigma_vig_m_per_m: float = 4e-6

    def sigma_m(self, rover_noise_m: np.ndarray, el_rad: np.ndarray, base_el_rad: np.ndarray,
                age_var_m2: np.ndarray, rover_ecef_m: np.ndarray,
                base_ecef_m: np.ndarray | None) -> np.ndarray:
        return self.components(rover_noise_m, el_rad, base_el_rad, age_var_m2, rover_ecef_m,
                               base_ecef_m)[0]

    def components(self, rover_noise_m: np.ndarray, el_rad: np.ndarray, base_el_rad: np.ndarray,
                   age_var_m2: np.ndarray, rover_ecef_m: np.ndarray,
                   base_ecef_m: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(total 1-sigma, its time-correlated part): receiver noise and the rate's age term
        are white epoch to epoch; multipath (minutes at the station and on the airframe) and
        the atmosphere's decorrelation (tens of minutes) are not."""
        el_deg = np.degrees(np.maximum(el_rad, 0.0))
        mp_air = 0.13 + 0.53 * np.exp(-el_deg / 10.0)
        bel = np.degrees(np.maximum(base_el_rad, 0.0))
        gnd = (self.gad_a0_m + self.gad_a1_m * np.exp(-bel / self.gad_th0_deg)) ** 2 \
            + self.gad_a2_m**2
        corr = mp_air**2 + gnd
        if base_ecef_m is not None:
            _, _, h_r = ecef_to_geodetic(rover_ecef_m)
            _, _, h_b = ecef_to_geodetic(base_ecef_m)
            dh = abs(float(h_r) - float(h_b))
            sin_el = np.sin(np.maximum(el_rad, 0.0))
            tropo = self.sigma_n * self.h0_m * 1e-6 / np.sqrt(0.002 + sin_el**2) \
                * (1.0 - math.exp(-dh / self.h0_m))
            x_m = float(np.linalg.norm(np.asarray(rover_ecef_m) - base_ecef_m))
            re, hi = 6_378_137.0, 350_000.0
            fpp = 1.0 / np.sqrt(1.0 - (re * np.cos(el_rad) / (re + hi)) ** 2)
            corr = corr + tropo**2 + (fpp * self.sigma_vig_m_per_m * x_m) ** 2
        total = np.sqrt(2.0 * rover_noise_m**2 + age_var_m2 + self.floor_m**2 + corr)
        return total, np.sqrt(corr)


def pr_sigma_from_std_idx(idx: int) -> float:
    """RXM-RAWX prStdev: 0.01 m * 2^n (u-blox M8 interface description)."""
    return 0.01 * (2.0 ** int(idx))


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


@dataclass(frozen=True)
class BaseCorrections:
    """The corrections D_i of one base epoch."""

    t_s: float
    delta_m: dict[int, float]  # prn -> D_i
    iode: dict[int, int]  # prn -> IODE of the ephemeris they were formed with
    raw_delta_m: dict[int, float]  # prn -> delta_i (before removing the base clock)
    base_clock_m: float
    iono: IonoUtc | None = None  # coefficients the base models used (the rover uses the same)
    rate: dict[int, tuple[float, float]] = field(default_factory=dict)  # prn -> (Ddot m/s, its var)
    base_el_rad: dict[int, float] = field(default_factory=dict)  # prn -> elevation at the base

    def predicted(self, prn: int, age_s: float) -> tuple[float, float]:
        """(D_i + Ddot_i age, the rate's share of its variance) at ``age_s`` after the epoch."""
        rate, var = self.rate.get(prn, (0.0, 0.0))
        return self.delta_m[prn] + rate * age_s, var * age_s * age_s


@dataclass
class DgpsStats:
    base_epochs: int = 0
    base_epochs_unusable: int = 0  # no 1005 yet or no ephemeris
    rover_epochs: int = 0
    rover_epochs_dgps: int = 0
    rover_epochs_standalone: int = 0
    rover_epochs_dropped: int = 0  # fewer than 4 usable satellites
    sats_no_ephemeris: int = 0
    sats_no_correction: int = 0
    sats_below_mask: int = 0
    ephemerides: int = 0
    max_age_used_s: float = 0.0
    epochs_retagged: int = 0  # receiver clock offset > RX_CLOCK_RETAG_S: orbits at t_tag - b
    age_hist: dict = field(default_factory=dict)


class DgpsCorrector:
    """Owns the base-station state and turns rover RAWX epochs into ``GnssEpoch``s."""

    def __init__(self, max_age_s: float = 20.0, elev_mask_rad: float = math.radians(5.0),
                 use_dgps: bool = True, atmosphere: AtmosphereFn | None = None,
                 dgps_sigma_m: float = 0.5, standalone_sigma_m: float = 5.0,
                 ref_week: int = 0):
        self.max_age_s = max_age_s
        self.elev_mask_rad = elev_mask_rad
        self.use_dgps = use_dgps
        self.atmosphere = atmosphere
        self.dgps_sigma_m = dgps_sigma_m
        self.standalone_sigma_m = standalone_sigma_m
        self.ref_week = ref_week
        self.base_pos_ecef_m: np.ndarray | None = None
        self.station_id: int | None = None
        self.ephemerides: dict[int, Ephemeris] = {}
        self.iono: IonoUtc | None = None
        self.corrections: BaseCorrections | None = None
        self.mode: str = "none"  # "none" (no epoch yet) | "dgps" | "standalone"
        self.stats = DgpsStats()
        self.sigma_model = DgpsSigmaModel(dgps_sigma_m)
        self._rates = CorrectionRates()
        self._clock = BaseClockCarry()
        self._es_cache: dict[tuple, EphemerisSet] = {}

    # ------------------------------------------------------------------ base side
    def on_station(self, msg: StationPosition) -> None:
        self.base_pos_ecef_m = np.array(msg.arp_ecef_m, dtype=float)
        self.station_id = msg.station_id

    def on_ephemeris(self, msg: GpsEphemerisMsg) -> None:
        eph = msg.to_ephemeris(self.ref_week)
        self.ephemerides[eph.prn] = eph
        self.stats.ephemerides += 1

    def on_iono(self, msg: IonoUtc) -> None:
        if msg.iono_valid:
            self.iono = msg

    def _eph_set(self, prns: list[int]) -> EphemerisSet:
        key = tuple((p, self.ephemerides[p].iode, self.ephemerides[p].toe_s) for p in prns)
        es = self._es_cache.get(key)
        if es is None:
            if len(self._es_cache) > 8:
                self._es_cache.clear()
            es = self._es_cache[key] = EphemerisSet([self.ephemerides[p] for p in prns])
        return es

    def _models(self, t_s: float, rx: np.ndarray, sat_pos: np.ndarray,
                iono: IonoUtc | None) -> tuple[np.ndarray, np.ndarray]:
        az, el = az_el(rx, sat_pos)
        if self.atmosphere is None:
            return np.zeros(len(el)), el
        lat, lon, alt = ecef_to_geodetic(rx)
        iono, tropo = self.atmosphere(t_s, float(lat), float(lon), float(alt), az, el, iono)
        return np.asarray(iono) + np.asarray(tropo), el

    def on_base_message(self, msg, t_s: float, late: bool = False) -> bool:
        """One reference-station message measured at ``t_s``; True when it was an observation
        epoch that updated the corrections.  ``late``: it arrived behind the fusion horizon --
        the corrections are a table the rover epochs look up, not estimator state, so a late one
        is still used, at once, if newer than the table's (its age then shows the delay)."""
        if isinstance(msg, RtcmObservations):
            cur = self.corrections
            if late and cur is not None and t_s <= cur.t_s:
                return False
            self.on_base_obs(msg, t_s)
            return True
        if isinstance(msg, StationPosition):
            self.on_station(msg)
        elif isinstance(msg, GpsEphemerisMsg):
            self.on_ephemeris(msg)
        return False

    def on_base_obs(self, msg: RtcmObservations, t_s: float) -> BaseCorrections | None:
        self.stats.base_epochs += 1
        if self.base_pos_ecef_m is None:
            self.stats.base_epochs_unusable += 1
            return None
        obs = [s for s in msg.sats if s.prn in self.ephemerides and math.isfinite(s.pr_m)]
        if not obs:
            self.stats.base_epochs_unusable += 1
            return None
        obs.sort(key=lambda s: s.prn)
        prns = [s.prn for s in obs]
        es = self._eph_set(prns)
        pr = np.array([s.pr_m for s in obs])
        ss = self._sat_states(es, t_s, self.base_pos_ecef_m, pr)
        model, _ = self._models(t_s, self.base_pos_ecef_m, ss.pos_ecef_m, self.iono)
        delta = pr + C_MPS * ss.clock_s - model - ss.range_m  # the seed's DELTAS
        raw = {p: float(d) for p, d in zip(prns, delta, strict=False)}
        clock = self._clock.update(raw)
        d_m = {p: raw[p] - clock for p in prns}
        iode = {p: self.ephemerides[p].iode for p in prns}
        _, el = az_el(self.base_pos_ecef_m, ss.pos_ecef_m)
        self.corrections = BaseCorrections(
            t_s=t_s,
            delta_m=d_m,
            iode=iode,
            raw_delta_m=raw,
            base_clock_m=clock,
            iono=self.iono,
            rate=self._rates.update(t_s, d_m, iode),
            base_el_rad={p: float(e) for p, e in zip(prns, el, strict=False)},
        )
        return self.corrections

    def _sat_states(self, es: EphemerisSet, t_tag_s: float, rx: np.ndarray, pr_m: np.ndarray):
        """Satellite states for a receiver whose time tag ``t_tag_s`` is on its own clock: the
        clock offset b (median of PR + c dt_sv - range, over c) moves the reception time to
        t_tag - b when |b| > RX_CLOCK_RETAG_S (module docstring)."""
        ss = sat_states_for_receiver(es, t_tag_s, rx)
        b_s = float(np.median(pr_m + C_MPS * ss.clock_s - ss.range_m)) / C_MPS
        if abs(b_s) > RX_CLOCK_RETAG_S:
            self.stats.epochs_retagged += 1
            ss = sat_states_for_receiver(es, t_tag_s - b_s, rx)
        return ss

    def correction_age_s(self, t_s: float) -> float | None:
        return None if self.corrections is None else t_s - self.corrections.t_s

    # ------------------------------------------------------------------ rover side
    def correct(self, rawx: RawxEpoch, t_s: float, approx_pos_ecef_m: np.ndarray) -> GnssEpoch | None:
        """The rover epoch, DGPS-corrected (or standalone when corrections are stale)."""
        self.stats.rover_epochs += 1
        sel = self._select(rawx, t_s)
        if sel is None:
            self.stats.rover_epochs_dropped += 1
            return None
        have_eph, fresh, age = sel
        corr = self.corrections if fresh else None
        prns = [m.sv_id for m in have_eph]
        es = self._eph_set(prns)
        rx = np.asarray(approx_pos_ecef_m, dtype=float)
        pr_raw = np.array([m.pr_m for m in have_eph])
        ss = self._sat_states(es, t_s, rx, pr_raw)
        model, el = self._models(t_s, rx, ss.pos_ecef_m, corr.iono if corr else self.iono)
        pr = pr_raw + C_MPS * ss.clock_s - model
        sig_rx = np.array([pr_sigma_from_std_idx(m.pr_std_idx) for m in have_eph])
        if corr is not None and age is not None:
            pred = [corr.predicted(p, float(age)) for p in prns]
            pr = pr - np.array([d for d, _ in pred])
            self.sigma_model.floor_m = self.dgps_sigma_m
            sigma, sigma_corr = self.sigma_model.components(
                sig_rx, el, np.array([corr.base_el_rad.get(p, e) for p, e in zip(prns, el, strict=False)]),
                np.array([v for _, v in pred]), rx, self.base_pos_ecef_m)
        else:
            # residual atmosphere of the broadcast models (seed: 25 % iono, 7.5 % tropo random)
            sigma_corr = np.sqrt(self.standalone_sigma_m**2 + (0.25 * model) ** 2)
            sigma = np.sqrt(sig_rx**2 + sigma_corr**2)
        # range-rate correction (RTCM SC-104 RRC): the range rate of PR - D is rr - Ddot, and
        # -lambda x Doppler = rr, so the Doppler moves by +Ddot / lambda (removes what the
        # corrections' rate holds common to both receivers: SA's dither in 1994)
        rrc = (np.array([corr.rate.get(p, (0.0, 0.0))[0] for p in prns]) if corr is not None
               else np.zeros(len(prns)))
        # the carrier gets the same corrections as the code (SV clock, models, DGPS delta), so
        # that code minus carrier is the raw one (constant + 2 iono + noise: Hatch-smoothable)
        corr_cycles = (pr - pr_raw) / L1_WAVELENGTH_M
        sats = []
        for k, m in enumerate(have_eph):
            if el[k] < self.elev_mask_rad:
                self.stats.sats_below_mask += 1
                continue
            sats.append(SatObservation(
                prn=m.sv_id,
                sat_pos_ecef_m=ss.pos_ecef_m[k].copy(),
                sat_vel_ecef_mps=ss.vel_ecef_mps[k].copy(),
                pseudorange_m=float(pr[k]),
                sigma_m=float(sigma[k]),
                elevation_rad=float(el[k]),
                doppler_hz=float(m.do_hz) + float(rrc[k]) / L1_WAVELENGTH_M,
                carrier_cycles=float(m.cp_cycles + corr_cycles[k]) if m.cp_valid else None,
                cn0_dbhz=float(m.cno_dbhz),
                sigma_correlated_m=float(sigma_corr[k]),
            ))
        if len(sats) < 4:
            self.stats.rover_epochs_dropped += 1
            return None
        self._count(fresh, age)
        return GnssEpoch(t_s=t_s, sats=tuple(sats), differential=fresh,
                         correction_age_s=float(age) if age is not None else None)

    def _select(self, rawx: RawxEpoch, t_s: float):
        """The GPS measurements to use (valid, with an ephemeris; with a correction of the same
        IODE when corrections are fresh), whether they are, and the corrections' age; None with
        fewer than 4."""
        meas = [m for m in rawx.meas if m.gnss_id == GNSS_ID_GPS and m.pr_valid
                and math.isfinite(m.pr_m) and m.pr_m > 0.0]
        have_eph = [m for m in meas if m.sv_id in self.ephemerides]
        self.stats.sats_no_ephemeris += len(meas) - len(have_eph)
        have_eph.sort(key=lambda m: m.sv_id)
        if len(have_eph) < 4:
            return None
        age = self.correction_age_s(t_s)
        corr = self.corrections
        fresh = (self.use_dgps and corr is not None and age is not None
                 and -1e-6 <= age <= self.max_age_s)
        if fresh and corr is not None:
            usable = [m for m in have_eph if m.sv_id in corr.delta_m
                      and corr.iode[m.sv_id] == self.ephemerides[m.sv_id].iode]
            self.stats.sats_no_correction += len(have_eph) - len(usable)
            if len(usable) < 4:
                fresh = False
            else:
                have_eph = usable
        return have_eph, fresh, age

    def _count(self, fresh: bool, age: float | None) -> None:
        self.mode = "dgps" if fresh else "standalone"
        if fresh and age is not None:
            self.stats.rover_epochs_dgps += 1
            self.stats.max_age_used_s = max(self.stats.max_age_used_s, float(age))
            b = str(int(math.floor(max(0.0, float(age)))))
            self.stats.age_hist[b] = self.stats.age_hist.get(b, 0) + 1
        else:
            self.stats.rover_epochs_standalone += 1
