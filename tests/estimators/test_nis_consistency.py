"""The NIS consistency monitor (nav_computer.estimators.checks.consistency.ConsistencyMonitor):
the sum of normalised innovations squared over a sliding window of epochs against its
chi-square quantile.  Reference: seeded normal draws (independent of the code) and scipy's
chi-square distribution."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from nav_computer.estimators.checks.consistency import ConsistencyMonitor

WINDOW = 20
SATS = 7
EPOCHS = 200  # one approach at 1 Hz


def _run(rng, scale: float, p_fa: float) -> bool:
    """One approach of white innovations whose variance is ``scale`` x the modelled one:
    whether the monitor ever said inconsistent."""
    m = ConsistencyMonitor(WINDOW, p_fa)
    for _ in range(EPOCHS):
        z = rng.normal(0.0, np.sqrt(scale), SATS)
        m.add_epoch(float(np.sum(z * z)), SATS)
        if m.inconsistent():
            return True
    return False


def test_the_threshold_is_the_chi_square_quantile_of_the_window():
    """GIVEN a full window of 140 measurements THEN the mean-NIS threshold is
    chi2.ppf(1 - Pfa, 140) / 140 (1.507 at 1e-4): just below it consistent, just above not."""
    m = ConsistencyMonitor(WINDOW, 1e-4)
    thr = chi2.ppf(1.0 - 1e-4, WINDOW * SATS) / (WINDOW * SATS)
    assert thr == pytest.approx(1.507, abs=1e-3)
    for _ in range(WINDOW):
        m.add_epoch(0.999 * thr * SATS, SATS)
    assert not m.inconsistent()
    m.add_epoch(1.2 * thr * SATS * WINDOW, SATS)  # one epoch lifts the window's mean above it
    assert m.inconsistent()


def test_white_consistent_innovations_alarm_in_few_approaches_and_optimism_in_all():
    """GIVEN 400 seeded approaches of white innovations exactly as modelled THEN "NIS high" in at
    most 1 % of them at the default Pfa 1e-4 per window (~10 independent windows each, looked at
    181 times: measured 2 of 400), whereas the old 0.01 per window alarms in a third of them
    (measured 129 of 400: the sliding window's many looks); GIVEN noise 1.5x the modelled sigma
    (NIS 2.25) THEN every approach alarms."""
    rng = np.random.default_rng(11)
    fa = np.mean([_run(rng, 1.0, 1e-4) for _ in range(400)])
    assert fa <= 0.01
    rng = np.random.default_rng(12)
    fa_old = np.mean([_run(rng, 1.0, 0.01) for _ in range(400)])
    assert fa_old > 3 * max(fa, 0.005)
    rng = np.random.default_rng(13)
    assert all(_run(rng, 2.25, 1e-4) for _ in range(50))


def test_a_bad_false_alarm_probability_is_refused():
    with pytest.raises(ValueError, match="false-alarm"):
        ConsistencyMonitor(WINDOW, 0.0)


def test_the_complementary_filters_epoch_nis_uses_the_full_innovation_covariance():
    """GIVEN pseudorange innovations at one prior (they share its error: S = C P C' + R, the
    prior 80 % of each diagonal, as on the half-doublet) drawn from exactly that covariance
    (seeded) THEN the epoch NIS of the complementary filter averages m per epoch (chi-square(m),
    within 5 %), whereas the sum of the scalar NIS has the right mean but several times the
    chi-square variance 2m: the variance the sliding-window test would misread as
    inconsistency."""
    from nav_computer.estimators.complementary.estimator import ComplementaryEstimator

    rng = np.random.default_rng(21)
    m = 8
    los = rng.normal(size=(m, 3))
    los /= np.linalg.norm(los, axis=1)[:, None]
    c = np.hstack([-los, np.ones((m, 1))])
    p = np.diag([10.0, 10.0, 30.0, 40.0])
    r = np.diag(np.full(m, 4.5))
    s = c @ p @ c.T + r
    lch = np.linalg.cholesky(s)
    full, scalar = [], []
    for _ in range(4000):
        dz = lch @ rng.normal(size=m)
        full.append(ComplementaryEstimator._epoch_nis(p, c, r, dz))
        scalar.append(float(np.sum(dz * dz / np.diag(s))))
    assert np.mean(full) == pytest.approx(m, rel=0.05)
    assert np.var(full) == pytest.approx(2 * m, rel=0.15)
    assert np.var(scalar) > 3.0 * 2 * m
