"""The reference station's side of DGPS: the base clock carried across satellites
(``BaseClockCarry``), the corrections' rates (``CorrectionRates``) and the corrections of one
base epoch (``BaseCorrections``); see the package docstring for the equations."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from archytas.contracts.ubx import IonoUtc
from archytas.frames import C_MPS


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


class BaseClockSmoother:
    """The carried base clock (``BaseClockCarry``) through a two-state clock Kalman filter
    (phase, frequency; seed eq. 2.26-2.30 with the nav computer's clock densities S1, S2): the
    clock removed from the corrections is then as smooth as a clock.

    Why: the carried clock is the mean over the satellites of each one's delta, so whatever is
    common to the satellites' deltas at one epoch and white -- the station's code noise averaged
    (sigma / sqrt(n)), the seed's ionospheric random part (12.5 % white, one value for all
    satellites, III.A.2) -- goes into it, and from it into every corrected rover pseudorange as
    a common-mode white error the rover's clock state cannot follow (its process noise is a
    clock's).  The per-satellite parts cancel rover minus station whatever clock is removed; a
    smooth error of the removed clock is a clock error the rover's clock state absorbs.  Measured
    on the half-doublet (thesis-1994, seed 2000): the carried clock's second difference had a
    4.5 m sigma (a crystal's is ~0.3 m), the EKF's common-mode innovation 1.6 m.

    Measurement noise: adapted from the filter's own innovations (their mean square less the
    prediction's variance, over ~30 epochs, from the 6th epoch after a start; at least 0.1 m),
    starting at 1 m.  A step of the
    carried clock beyond ``step_m`` and 5 innovation sigmas (the station's own millisecond clock
    jump) restarts the filter on it."""

    def __init__(self, s1_s: float, s2_per_s: float, step_m: float = 1000.0,
                 r0_m2: float = 1.0, r_min_m2: float = 0.01, ema_epochs: int = 30):
        c2 = C_MPS * C_MPS
        self.q1 = float(s1_s) * c2  # m^2/s
        self.q2 = float(s2_per_s) * c2  # (m/s)^2/s
        self.step_m = step_m
        self.r = r0_m2
        self.r_min = r_min_m2
        self.alpha = 1.0 / ema_epochs
        self.x: np.ndarray | None = None  # (clock m, drift m/s)
        self.p = np.zeros((2, 2))
        self.t_s: float | None = None
        self._nu2 = r0_m2
        self._since_start = 0
        self.restarts = 0

    def _start(self, t_s: float, z: float) -> float:
        self.x = np.array([z, 0.0])
        self.p = np.diag([self.r, 1e6])  # drift unknown: 1 km/s (a TCXO's 0.5 ppm is 150 m/s)
        self.t_s = t_s
        self._since_start = 0
        return z

    def update(self, t_s: float, z_m: float) -> float:
        if self.x is not None and self.t_s is not None and t_s == self.t_s:
            return float(self.x[0])  # the same base epoch again (a duplicated frame): no news
        if self.x is None or self.t_s is None or t_s < self.t_s:
            return self._start(t_s, z_m)
        dt = t_s - self.t_s
        phi = np.array([[1.0, dt], [0.0, 1.0]])
        q = np.array([[self.q1 * dt + self.q2 * dt**3 / 3.0, self.q2 * dt**2 / 2.0],
                      [self.q2 * dt**2 / 2.0, self.q2 * dt]])
        x = phi @ self.x
        p = phi @ self.p @ phi.T + q
        nu = z_m - x[0]
        s = p[0, 0] + self.r
        if abs(nu) > max(self.step_m, 5.0 * np.sqrt(s)):
            self.restarts += 1
            return self._start(t_s, z_m)
        self._since_start += 1
        if self._since_start > 5:  # the start's drift uncertainty gone (it makes nu^2 - p < 0)
            self._nu2 += self.alpha * (nu * nu - p[0, 0] - self._nu2)
            self.r = max(self.r_min, self._nu2)
        k = p[:, 0] / s
        self.x = x + k * nu
        self.p = p - np.outer(k, p[0, :])
        self.t_s = t_s
        return float(self.x[0])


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
    phase: dict = field(default_factory=dict)  # prn -> carrier.BasePhase (RTK)

    def predicted(self, prn: int, age_s: float) -> tuple[float, float]:
        """(D_i + Ddot_i age, the rate's share of its variance) at ``age_s`` after the epoch."""
        rate, var = self.rate.get(prn, (0.0, 0.0))
        return self.delta_m[prn] + rate * age_s, var * age_s * age_s
