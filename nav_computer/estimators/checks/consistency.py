"""GNSS against the INS, and the filter against its own noise model.

- GNSS-vs-INS consistency (``position_consistency``): the snapshot weighted least-squares fix
  linearised at the prior, dx = (G'WG)^-1 G'W r (position + clock), against the prior's own
  uncertainty: C = P_prior + (G'WG)^-1.  The clock part significant alone = a receiver clock jump
  (common-mode innovation: reset the clock state); the position part beyond chi-square(3) with
  ranges that are self-consistent = GNSS and INS disagree (a position jump, a spoofer switching
  off, wrong corrections): the epoch is not fused and, if it lasts, the state is reset to GNSS
  (PX4 EKF2's GPS fusion timeout -> reset).  Solution separation (Brown & McBurney 1988) tells a
  single bad satellite from a position disagreement: removing one satellite makes it pass.
- ``TrendMonitor``: a slow consistent offset that each epoch passes alone.
- Consistency (``ConsistencyMonitor``): the mean normalised innovation squared (NIS) over a window
  should be ~1; when it is larger the reported covariance is inflated by that ratio, so that the
  reported accuracy stays a bound on the error even when the noise model is optimistic.
- ``CoastMonitor``: the GNSS timeout (nothing fused for a while = coasting).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from nav_computer.estimators.checks.raim import chi2_threshold


class ConsistencyMonitor:
    """Mean NIS (per scalar measurement) over the last ``window`` epochs; inconsistent when the
    sum exceeds its chi-square(n) quantile at ``p_false_alarm`` (Bar-Shalom et al. 2001, 5.4.2:
    the EKF's sequential scalar innovations are independent, so their NIS sum over a window of
    white errors is chi-square with the count of measurements)."""

    def __init__(self, window: int, p_false_alarm: float = 1e-4) -> None:
        if not 0.0 < p_false_alarm < 1.0:
            raise ValueError(f"NIS test false-alarm probability {p_false_alarm!r} not in (0, 1)")
        self.p_false_alarm = float(p_false_alarm)
        self._epochs: deque[tuple[float, int]] = deque(maxlen=window)

    def resize(self, window: int) -> None:
        if window != self._epochs.maxlen:
            self._epochs = deque(self._epochs, maxlen=window)

    def add_epoch(self, nis_sum: float, count: int) -> None:
        if count > 0:
            self._epochs.append((nis_sum, count))

    def mean_nis(self) -> float:
        n = sum(c for _, c in self._epochs)
        return sum(s for s, _ in self._epochs) / n if n else 1.0

    def covariance_scale(self) -> float:
        return max(1.0, self.mean_nis())

    def inconsistent(self) -> bool:
        n = sum(c for _, c in self._epochs)
        if n < 10 or len(self._epochs) < max(2, (self._epochs.maxlen or 2) // 2):
            return False  # half a window at least (not the start-up transient)
        return self.mean_nis() > chi2_threshold(n, self.p_false_alarm) / n


class CoastMonitor:
    """GNSS timeout: coasting when nothing was fused for ``coast_after_s``."""

    def __init__(self, coast_after_s: float) -> None:
        self.coast_after_s = coast_after_s
        self.last_fused_t_s: float | None = None

    def fused(self, t_s: float) -> None:
        self.last_fused_t_s = t_s

    def coasting(self, t_s: float) -> bool:
        return self.last_fused_t_s is not None and t_s - self.last_fused_t_s > self.coast_after_s


@dataclass(frozen=True)
class PositionConsistency:
    """The snapshot fix at the prior against the prior (module docstring)."""

    dx: np.ndarray  # (4,) WLS correction to [position ENU, clock] at the prior, m
    fix_cov: np.ndarray  # (4, 4) (G'WG)^-1, scaled by the a-posteriori variance factor (>= 1)
    clock_test: float  # dclk^2 / C_cc
    pos_test: float  # dp' C_pp^-1 dp (chi-square, 3 dof, when consistent)
    pos_threshold: float
    variance_factor: float  # post-fit WSSR / (n - 4) (1 when n == 4)

    @property
    def pos_consistent(self) -> bool:
        return self.pos_test <= self.pos_threshold


def position_consistency(g: np.ndarray, prefit_m: np.ndarray, sigma_m: np.ndarray,
                         prior_cov4: np.ndarray,
                         p_false_alarm: float) -> PositionConsistency | None:
    """``g`` = [-e, 1] rows at the prior, ``prefit_m`` = z - h(prior), ``prior_cov4`` the prior's
    (position, clock) covariance.  None with fewer than 4 satellites."""
    n = g.shape[0]
    if n < 4:
        return None
    w = 1.0 / sigma_m**2
    try:
        ninv = np.linalg.inv(g.T @ (g * w[:, None]))
    except np.linalg.LinAlgError:
        return None
    dx = ninv @ (g.T @ (w * prefit_m))
    res = prefit_m - g @ dx
    vf = max(1.0, float(np.sum(w * res * res)) / (n - 4)) if n > 4 else 1.0
    # ranges noisier than modelled (multipath on all) widen C by the variance factor, so that
    # they are not taken for a position or clock disagreement; self-consistent ranges give vf ~ 1
    c = prior_cov4 + ninv * vf
    try:
        pos_test = float(dx[:3] @ np.linalg.solve(c[:3, :3], dx[:3]))
    except np.linalg.LinAlgError:
        pos_test = 0.0
    return PositionConsistency(dx, ninv * vf, float(dx[3] ** 2 / c[3, 3]), pos_test,
                               chi2_threshold(3, p_false_alarm), vf)


def solution_separation(g: np.ndarray, prefit_m: np.ndarray, sigma_m: np.ndarray,
                        prior_cov4: np.ndarray, p_false_alarm: float) -> int | None:
    """The one satellite whose removal makes the position test pass while every other removal
    still fails (a single bad satellite); None when that is not so (n - 1 >= 4 needed)."""
    n = g.shape[0]
    if n < 5:
        return None
    ok = []
    for i in range(n):
        keep = [k for k in range(n) if k != i]
        pc = position_consistency(g[keep], prefit_m[keep], sigma_m[keep], prior_cov4, p_false_alarm)
        if pc is not None and pc.pos_consistent:
            ok.append(i)
    return ok[0] if len(ok) == 1 else None


class TrendMonitor:
    """INS-vs-GNSS innovation trend: the mean of the last ``window`` position innovations (the
    snapshot fixes' dx at the prior, epochs that passed the one-epoch test) against its own
    covariance, T = m' (mean C / N)^-1 m, chi-square(3) when the innovations are white and zero
    mean (a Kalman filter's innovation sequence is white: Mehra 1970).  A slow consistent offset
    (a spoofer's drift) biases every epoch a little: each passes alone, their mean does not."""

    def __init__(self, window: int) -> None:
        self._dx: deque[np.ndarray] = deque(maxlen=window)
        self._c: deque[np.ndarray] = deque(maxlen=window)
        self.last_test = 0.0

    def clear(self) -> None:
        self._dx.clear()
        self._c.clear()
        self.last_test = 0.0

    def add(self, dx_pos_m: np.ndarray, c_pos_m2: np.ndarray) -> float:
        self._dx.append(np.asarray(dx_pos_m, float))
        self._c.append(np.asarray(c_pos_m2, float))
        n = len(self._dx)
        if n < (self._dx.maxlen or 1):
            self.last_test = 0.0
            return 0.0
        m = np.mean(self._dx, axis=0)
        cm = np.mean(self._c, axis=0) / n
        try:
            self.last_test = float(m @ np.linalg.solve(cm, m))
        except np.linalg.LinAlgError:
            self.last_test = 0.0
        return self.last_test
