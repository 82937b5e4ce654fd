"""The 1-sigma of a DGPS-corrected pseudorange (``DgpsSigmaModel``; package docstring)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from archytas.frames import ecef_to_geodetic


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

    def _terms(self, el_rad: np.ndarray, base_el_rad: np.ndarray, rover_ecef_m: np.ndarray,
               base_ecef_m: np.ndarray | None):
        """(airborne multipath m, ground error m^2, troposphere m, ionosphere m) of the table
        above; the last two None without a station position."""
        el_deg = np.degrees(np.maximum(el_rad, 0.0))
        mp_air = 0.13 + 0.53 * np.exp(-el_deg / 10.0)
        bel = np.degrees(np.maximum(base_el_rad, 0.0))
        gnd = (self.gad_a0_m + self.gad_a1_m * np.exp(-bel / self.gad_th0_deg)) ** 2 \
            + self.gad_a2_m**2
        if base_ecef_m is None:
            return mp_air, gnd, None, None
        _, _, h_r = ecef_to_geodetic(rover_ecef_m)
        _, _, h_b = ecef_to_geodetic(base_ecef_m)
        dh = abs(float(h_r) - float(h_b))
        sin_el = np.sin(np.maximum(el_rad, 0.0))
        tropo = self.sigma_n * self.h0_m * 1e-6 / np.sqrt(0.002 + sin_el**2) \
            * (1.0 - math.exp(-dh / self.h0_m))
        x_m = float(np.linalg.norm(np.asarray(rover_ecef_m) - base_ecef_m))
        re, hi = 6_378_137.0, 350_000.0
        fpp = 1.0 / np.sqrt(1.0 - (re * np.cos(el_rad) / (re + hi)) ** 2)
        return mp_air, gnd, tropo, fpp * self.sigma_vig_m_per_m * x_m

    def parts(self, el_rad: np.ndarray, base_el_rad: np.ndarray, rover_ecef_m: np.ndarray,
              base_ecef_m: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The code's airborne multipath (m), the station's ground error squared (m^2) and the
        atmosphere's decorrelation over the baseline (m, troposphere and ionosphere together;
        the same for code and carrier)."""
        mp_air, gnd, tropo, iono = self._terms(el_rad, base_el_rad, rover_ecef_m, base_ecef_m)
        if tropo is None:
            return mp_air, gnd, np.zeros(len(mp_air))
        return mp_air, gnd, np.sqrt(tropo**2 + iono**2)

    def components(self, rover_noise_m: np.ndarray, el_rad: np.ndarray, base_el_rad: np.ndarray,
                   age_var_m2: np.ndarray, rover_ecef_m: np.ndarray,
                   base_ecef_m: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """(total 1-sigma, its time-correlated part): receiver noise and the rate's age term
        are white epoch to epoch; multipath (minutes at the station and on the airframe) and
        the atmosphere's decorrelation (tens of minutes) are not."""
        mp_air, gnd, tropo, iono = self._terms(el_rad, base_el_rad, rover_ecef_m, base_ecef_m)
        corr = mp_air**2 + gnd
        if tropo is not None:
            corr = corr + tropo**2 + iono**2
        total = np.sqrt(2.0 * rover_noise_m**2 + age_var_m2 + self.floor_m**2 + corr)
        return total, np.sqrt(corr)


def pr_sigma_from_std_idx(idx: int) -> float:
    """RXM-RAWX prStdev: 0.01 m * 2^n (u-blox M8 interface description)."""
    return 0.01 * (2.0 ** int(idx))


PRSTD_WINDOW_EPOCHS = 10  # epochs of one satellite's prStdev averaged (10 s at 1 Hz)
PRSTD_MAX_GAP_S = 3.0  # a satellite unreported this long starts a new average (new lock)
PRSTD_RISE_LEVELS = 2  # a report this many levels above the average is a real change


class ReportedPrSigma:
    """The receiver's code sigma per satellite from RXM-RAWX prStdev, de-quantized.

    prStdev is 0.01 m * 2^n (u-blox M8 interface description): one level is a factor 2 in sigma,
    4 in variance.  The receiver's own estimate (from its measured C/N0, noisy epoch to epoch)
    sits between two levels for minutes and the report flips between them: weighting each epoch
    by its report steps one satellite's variance x4 and back (measured, approach seeds 7-26: the
    zenith satellite G15 between 0.16 and 0.32 m for single epochs, which moved the snapshot VPL
    from 7.3 to 10.3 m each time, every one of the runs' 4-13 availability alarms).  The noise of
    a satellite changes with its elevation and C/N0 over minutes, so the mean of the reported
    variances over the last ``PRSTD_WINDOW_EPOCHS`` epochs is used (dithering: the mean of a
    quantized quantity that crosses its quantization boundaries resolves below one step).  A
    report ``PRSTD_RISE_LEVELS`` or more above the average level (rounded) is no flicker but a real change
    (jamming, a C/N0 drop): used at once, the average restarted from it.  A rise is never
    averaged away, a fall is taken over the window (conservative).  ``floor_m``: the receiver's
    datasheet code noise, a floor under the result (NavParams.rx_code_sigma_m; 0: none)."""

    def __init__(self, window: int = PRSTD_WINDOW_EPOCHS, max_gap_s: float = PRSTD_MAX_GAP_S,
                 rise_levels: int = PRSTD_RISE_LEVELS, floor_m: float = 0.0):
        if window < 1:
            raise ValueError(f"prStdev window must be >= 1 epoch, got {window}")
        if not floor_m >= 0.0:
            raise ValueError(f"code-noise floor must be >= 0 m, got {floor_m!r}")
        self.floor_m = float(floor_m)
        self.window = int(window)
        self.max_gap_s = float(max_gap_s)
        self.rise_levels = int(rise_levels)
        self._hist: dict[int, list[int]] = {}
        self._last_t: dict[int, float] = {}
        self.rises = 0  # reports taken at once (real changes)

    def sigma_m(self, t_s: float, prns: list[int], std_idx: list[int]) -> np.ndarray:
        out = np.empty(len(prns))
        for k, (p, n) in enumerate(zip(prns, std_idx, strict=True)):
            n = int(n)
            h = self._hist.get(p)
            last = self._last_t.get(p)
            if h is None or last is None or t_s - last > self.max_gap_s or t_s < last:
                h = []  # first report, a new lock, or time went back (a replay restarted)
            elif t_s == last:
                h = h[:-1]  # the same epoch again: its report replaced
            if h and n >= round(sum(h) / len(h)) + self.rise_levels:
                self.rises += 1
                h = []
            h.append(n)
            del h[:-self.window]
            self._hist[p] = h
            self._last_t[p] = t_s
            out[k] = max(math.sqrt(sum(pr_sigma_from_std_idx(i) ** 2 for i in h) / len(h)),
                         self.floor_m)
        return out
