"""The complementary filter's reported covariance.  Between epochs (ZOH form) the held pseudorange
errors keep correcting the estimate all through the interval, so the covariance tau after an epoch
is the fixed-gain recursion at tau, not the open loop's growth.  The output's recursion carries the
ranging noise's white part only, the correlated part being the consider covariance (counted twice
before: the approach's ANEES was 1.88, below its 95 % bound of 2.02).

References: an independent Monte Carlo of the same linear system (seed eq. 4.3 with the held dz,
the Appendix A open-loop error with its process noise) integrated by Euler-Maruyama at 1 ms; the
closed-form steady state of the discrete-gain loop on constant biases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav_computer.estimators.complementary import design as cd
from nav_computer.estimators.complementary.estimator import ComplementaryEstimator, open_loop_phi_qd
from nav_computer.estimators.config import EstimatorConfig
from nav_computer.estimators.geometry import consider_position_cov

INTERVAL_S = 0.5  # the seed's geometry keeps the ZOH loop stable at 0.5 s (radius 0.91)
SIGMA_M = np.array([1.2, 1.0, 1.5, 0.9, 1.1, 1.3])


def _estimator_after_an_epoch():
    est = ComplementaryEstimator(EstimatorConfig(comp_discretisation="zoh"),
                                 math.radians(45.0), math.radians(45.0), 0.0)
    los = -cd.seed_los_rows(True)
    los /= np.linalg.norm(los, axis=1, keepdims=True)
    d = est._new_design(((1, 2, 3, 4, 5, 6), INTERVAL_S), los, SIGMA_M)
    assert d.k_discrete is None  # the ZOH form
    c = np.zeros((6, cd.N_STATES))
    c[:, cd.IDX_CLK] = 1.0
    c[:, cd.IDX_POS] = -los
    r = np.diag(SIGMA_M**2)
    p0 = np.diag([1e-4] * 3 + [9.0, 0.04] + [0.25] * 3 + [4.0, 4.0, 16.0])
    est._p, est._p_t_s, est._prev, est._gz = p0, 0.0, (d, c, r, r), np.zeros(cd.N_STATES)
    est.control.epoch_interval_s = INTERVAL_S
    return est, d, c, r, p0


def _monte_carlo(d, c, r, p0, q, tau_s: float, n: int = 20000, h: float = 1e-3) -> np.ndarray:
    rng = np.random.default_rng(20261218)
    a1 = np.zeros((cd.N_STATES, cd.N_STATES))  # Appendix A: bias -> velocity -> position, clock
    for k in range(3):
        a1[5 + k, k] = 1.0
        a1[8 + k, 5 + k] = 1.0
    a1[cd.IDX_CLK, cd.IDX_DRIFT] = 1.0
    q_bias, q_acc, q_clk, q_drift = q
    qc = np.zeros(cd.N_STATES)
    qc[0:3], qc[5:8], qc[cd.IDX_CLK], qc[cd.IDX_DRIFT] = q_bias, q_acc, q_clk, q_drift
    e = rng.multivariate_normal(np.zeros(cd.N_STATES), p0, n)  # true minus estimate at the epoch
    dz = e @ c.T + rng.multivariate_normal(np.zeros(6), r, n)  # held pseudorange errors
    dx = np.zeros_like(e)
    a_cl, hh = d.design.a_cl, d.design.h
    for _ in range(round(tau_s / h)):
        e = e + h * e @ a1.T + np.sqrt(qc * h) * rng.standard_normal(e.shape)
        dx = dx + h * (dx @ a_cl.T + dz @ hh.T)
    err = e - dx
    return np.cov(err.T)


@pytest.mark.parametrize("tau_s", [0.1, 0.25, 0.5])
def test_between_epochs_the_covariance_is_the_closed_loop_one(tau_s):
    # GIVEN the complementary filter in its ZOH form just after an epoch (six satellites of the
    # seed's sky, known prior P0 and pseudorange sigmas)
    est, d, c, r, p0 = _estimator_after_an_epoch()
    # WHEN it reports its covariance tau after the epoch
    p = est._covariance_at(tau_s)
    # THEN the position and velocity variances are those of a Monte Carlo of the held-dz loop
    # within 6 % (20000 samples: 1 % sampling sigma of a variance; Euler at 1 ms), and below
    # the open loop's growth from P0
    mc = _monte_carlo(d, c, r, p0, est._q, tau_s)
    for blk in (cd.IDX_POS, cd.IDX_VEL):
        np.testing.assert_allclose(np.diag(p)[blk], np.diag(mc)[blk], rtol=0.06)
    phi, qd = open_loop_phi_qd(tau_s, *est._q)
    p_open = phi @ p0 @ phi.T + qd
    assert (np.diag(p)[cd.IDX_POS] < np.diag(p_open)[cd.IDX_POS]).all()


def test_at_the_next_epoch_it_is_the_recursion_and_coasting_is_open_loop():
    # GIVEN the same filter
    est, d, c, r, p0 = _estimator_after_an_epoch()
    # WHEN the next epoch's covariance is advanced by the epoch recursion
    p_between = est._covariance_at(INTERVAL_S)
    est._advance_covariance(INTERVAL_S, d, c, r, r)
    # THEN the between-epoch form at tau = T is that recursion's result (continuous, to 1e-9)
    np.testing.assert_allclose(p_between, est._p, rtol=1e-9, atol=1e-12)
    # AND with the correction dropped (coasting) the report is the open loop's growth
    est._gz = None
    phi, qd = open_loop_phi_qd(0.3, *est._q)
    np.testing.assert_allclose(est._covariance_at(INTERVAL_S + 0.3), phi @ est._p @ phi.T + qd,
                               rtol=1e-12)


def test_the_correlated_part_is_counted_once_by_the_consider_covariance():
    # GIVEN the filter's discrete-gain design at 1 s on the seed's sky (the form the 1 Hz runs
    # take) and ranging errors whose correlated part (80 % of sigma) is constant over its memory
    est = ComplementaryEstimator(EstimatorConfig(), math.radians(45.0), math.radians(45.0), 0.0)
    los = -cd.seed_los_rows(True)
    los /= np.linalg.norm(los, axis=1, keepdims=True)
    d = est._new_design(((1, 2, 3, 4, 5, 6), 1.0), los, SIGMA_M)
    assert d.k_discrete is not None
    c = np.zeros((6, cd.N_STATES))
    c[:, cd.IDX_CLK] = 1.0
    c[:, cd.IDX_POS] = -los
    sigma_c = 0.8 * SIGMA_M
    # WHEN the steady-state error of the fixed-gain loop on constant biases b is computed
    # (e = (I - K C) Phi e - K b  =>  e = -(I - (I - K C) Phi)^-1 K b)
    phi, _ = open_loop_phi_qd(1.0, *est._q)
    a = (np.eye(cd.N_STATES) - d.k_discrete @ c) @ phi
    m = -np.linalg.solve(np.eye(cd.N_STATES) - a, d.k_discrete)
    p_bias = m @ np.diag(sigma_c**2) @ m.T
    # THEN its position covariance is the consider covariance (the weighted least-squares
    # projection) to 1e-6: the filter, fast as it is, averages none of the correlated part, so
    # the output's recursion must carry only the white part (it carried the whole sigma before)
    np.testing.assert_allclose(p_bias[cd.IDX_POS, cd.IDX_POS],
                               consider_position_cov(los, SIGMA_M, sigma_c), rtol=1e-6)
