"""Innovation gate and RAIM fault detection and exclusion on one epoch's pseudoranges.

- Innovation test: test ratio = nu^2 / (gate^2 * S); > 1 rejects the measurement.
- RAIM FDE (snapshot, weighted least squares; Brown 1992 "A baseline GPS RAIM scheme", Parkinson &
  Axelrad 1988): the weighted sum of squared post-fit residuals is chi-square with n - 4 degrees of
  freedom when all pseudoranges are consistent; above the (1 - P_fa) quantile, the satellite with
  the largest normalised residual (w-test, Baarda) is excluded and the test repeated.  Detection
  needs n >= 5, exclusion n >= 6 (``raim_min_sats``).
  At most ``max_exclusions`` satellites per epoch (1: the single-fault hypothesis of baseline
  RAIM); when the test still fails after them the fault is "detected, not isolated" and nothing is
  excluded (a burst of multipath on every satellite must not empty the sky).
- ``ExclusionList``: which satellites are out, and until when.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np


def test_ratio(innovation: float, innovation_variance: float, gate_sigma: float) -> float:
    return innovation * innovation / (gate_sigma * gate_sigma * innovation_variance)


@lru_cache(maxsize=256)
def chi2_threshold(dof: int, p_false_alarm: float) -> float:
    """The (1 - P_fa) quantile of chi-square with ``dof`` degrees of freedom.  scipy.special's
    inverse regularised gamma function (``gammaincinv``: chi2.ppf(q, k) = 2 P^-1(k/2, q)) instead
    of scipy.stats, whose import costs ~1.5 s per process start."""
    from scipy.special import gammaincinv

    return float(2.0 * gammaincinv(0.5 * dof, 1.0 - p_false_alarm))


@dataclass(frozen=True)
class RaimResult:
    available: bool  # enough satellites to test (n >= 5)
    test_statistic: float
    threshold: float
    excluded: tuple[int, ...]  # indices into the input arrays
    passed: bool  # consistent after the exclusions


def raim_fde(
    g: np.ndarray,
    prefit_m: np.ndarray,
    sigma_m: np.ndarray,
    p_false_alarm: float,
    min_sats_exclusion: int = 6,
    max_exclusions: int = 1,
) -> RaimResult:
    """Residual-based FDE on one epoch, linearised at the prior (g = [-e, 1] rows).  Exclusions
    beyond ``max_exclusions`` are not made: the result is then "not passed", nothing excluded."""
    idx = list(range(g.shape[0]))
    excluded: list[int] = []
    stat, thr = 0.0, 0.0
    while True:
        n = len(idx)
        if n < 5:
            # not testable (only reachable before any exclusion: exclusion needs n >= 6)
            return RaimResult(False, stat, thr, tuple(excluded), True)
        gi = g[idx]
        w = 1.0 / sigma_m[idx] ** 2
        ninv = np.linalg.inv(gi.T @ (gi * w[:, None]))
        x = ninv @ (gi.T @ (w * prefit_m[idx]))
        res = prefit_m[idx] - gi @ x
        stat = float(np.sum(w * res * res))
        thr = chi2_threshold(n - 4, p_false_alarm)
        if stat <= thr:
            return RaimResult(True, stat, thr, tuple(excluded), True)
        if n < min_sats_exclusion or len(excluded) >= max_exclusions:
            # detected, not isolated (or not isolable): exclude nothing on this evidence
            return RaimResult(True, stat, thr, (), False)
        # w-test: residual over its own standard deviation (diag of the residual covariance)
        q_res = np.diag(1.0 / w) - gi @ ninv @ gi.T
        wt = np.abs(res) / np.sqrt(np.maximum(np.diag(q_res), 1e-12))
        j = int(np.argmax(wt))
        excluded.append(idx.pop(j))


class ExclusionList:
    """Which satellites are out, and until when.  A satellite is excluded when RAIM identifies it
    or when the innovation gate rejects it ``rejects_to_exclude`` epochs in a row; it is let back
    in (still gated) after ``hold_s``."""

    def __init__(self, hold_s: float, rejects_to_exclude: int = 2) -> None:
        self.hold_s = hold_s
        self.rejects_to_exclude = rejects_to_exclude
        self._until: dict[int, float] = {}
        self._rejects: dict[int, int] = {}

    def exclude(self, prn: int, t_s: float) -> None:
        self._until[prn] = t_s + self.hold_s
        self._rejects[prn] = 0

    def note_rejected(self, prn: int, t_s: float) -> None:
        k = self._rejects.get(prn, 0) + 1
        self._rejects[prn] = k
        if k >= self.rejects_to_exclude:
            self.exclude(prn, t_s)

    def note_fused(self, prn: int) -> None:
        self._rejects[prn] = 0

    def is_excluded(self, prn: int, t_s: float) -> bool:
        until = self._until.get(prn)
        if until is None:
            return False
        if t_s >= until:
            del self._until[prn]
            return False
        return True

    def excluded(self, t_s: float) -> tuple[int, ...]:
        return tuple(sorted(p for p in list(self._until) if self.is_excluded(p, t_s)))
