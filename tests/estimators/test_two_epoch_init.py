"""The filters' start: velocity and drift from two snapshot fixes (gnss_control.TwoEpochInit).

Reference: the covariance of the difference of two independent estimates is the sum of their
covariances, (P_0 + P_1) / dt^2 for a difference quotient; checked here against the empirical
covariance of 2,000 seeded draws of white pseudorange noise, built from the pseudorange model
pr_i = |s_i - x| + b + noise, independently of the nav computer's code."""

import numpy as np

from nav_computer.estimators import EstimatorConfig
from nav_computer.estimators.ekf.estimator import V_, EkfEstimator
from nav_computer.estimators.geometry import EpochSats, snapshot_fix
from nav_computer.estimators.gnss_control import TwoEpochInit

SIGMA_M = 2.0
AZ = np.radians([10, 70, 130, 190, 250, 310, 40, 280])
EL = np.radians([60, 35, 20, 50, 25, 70, 15, 40])
LOS = np.stack([np.cos(EL) * np.sin(AZ), np.cos(EL) * np.cos(AZ), np.sin(EL)], axis=1)
SAT_POS = LOS * 2.2e7


def _epoch(rx_enu_m, clock_m, rng) -> EpochSats:
    rng_m = np.linalg.norm(SAT_POS - rx_enu_m, axis=1)
    pr = rng_m + clock_m + rng.normal(0.0, SIGMA_M, 8)
    return EpochSats(tuple(range(1, 9)), SAT_POS, np.zeros((8, 3)), pr, np.full(8, SIGMA_M))


V_TRUE = np.array([50.0, -3.0, 1.0])


def _init_fix(rng, v=V_TRUE, dt=1.0, epochs=None):
    init = TwoEpochInit(min_sats=5)
    x0 = np.array([100.0, -20.0, 300.0])
    e0, e1 = epochs or (_epoch(x0, 30.0, rng), _epoch(x0 + v * dt, 30.0 + 0.2 * dt, rng))
    assert init.offer(0.0, e0) is None
    return init.offer(dt, e1), v


def test_given_two_fixes_when_started_then_velocity_covariance_is_the_sum_over_dt_squared():
    rng = np.random.default_rng(1)
    x0, v, dt = np.array([100.0, -20.0, 300.0]), np.array([50.0, -3.0, 1.0]), 2.0
    e0, e1 = _epoch(x0, 30.0, rng), _epoch(x0 + v * dt, 30.4, rng)
    fix, _ = _init_fix(rng, v, dt, (e0, e1))
    p_sum = snapshot_fix(e0).cov + snapshot_fix(e1).cov  # each scaled by its own variance factor
    assert np.allclose(fix.vel_cov, p_sum[:3, :3] / dt**2, rtol=1e-9)
    assert np.isclose(fix.drift_var, p_sum[3, 3] / dt**2, rtol=1e-9)
    # this sky's vertical is the weak axis: one east variance for all axes understates it
    assert fix.vel_cov[2, 2] > 2.0 * fix.vel_cov[0, 0]


def test_given_white_noise_when_many_starts_then_velocity_errors_match_their_covariance():
    rng = np.random.default_rng(1994)
    errs, covs = [], []
    for _ in range(2000):
        fix, v = _init_fix(rng, dt=2.0)
        errs.append(fix.vel_enu_mps - v)
        covs.append(fix.vel_cov)
    e = np.array(errs)
    cov = np.mean(covs, axis=0)
    # 2,000 draws: a sample variance within +-10 % (about 3.2 sigma of sqrt(2 / 2000))
    assert np.allclose(np.var(e, axis=0) / np.diag(cov), 1.0, atol=0.10)
    nees = np.einsum("ij,jk,ik->i", e, np.linalg.inv(cov), e)
    assert abs(nees.mean() - 3.0) < 0.2  # chi-square(3): mean 3, sd of the mean 0.055


def test_given_a_start_when_the_ekf_starts_then_its_velocity_sigma_covers_the_fix():
    fix, _ = _init_fix(np.random.default_rng(3))
    ekf = EkfEstimator(EstimatorConfig(), 0.7, 0.8, 0.0)
    ekf._start(fix)
    p_vv = ekf.p[V_, V_]
    # never tighter than the differenced fixes, nor than the configured initial sigma
    assert np.all(np.linalg.eigvalsh(p_vv - fix.vel_cov) >= -1e-9)
    assert np.min(np.linalg.eigvalsh(p_vv)) >= EstimatorConfig().init_vel_sigma_mps**2 - 1e-9


ONE_MS_M = 299_792.458


def test_a_clock_jump_between_the_two_fixes_restarts_the_start():
    """GIVEN the receiver's 1 ms clock jump between the two fixes (approach seed 21: the ms jump
    2 s into the run; the drift started at 300 km/s and every epoch then reset the clock state)
    THEN no start from that pair, announced (clkReset) or not (a clock difference above 10 ppm,
    MAX_INIT_DRIFT_MPS); the next pair after it starts with the true drift (0.2 m/s, within
    its 3 sigma)."""
    from nav_computer.estimators.gnss_control import MAX_INIT_DRIFT_MPS

    x0 = np.array([100.0, -20.0, 300.0])
    assert MAX_INIT_DRIFT_MPS < ONE_MS_M
    for announced in (True, False):
        rng = np.random.default_rng(3)
        init = TwoEpochInit(min_sats=5)
        assert init.offer(0.0, _epoch(x0, 30.0, rng)) is None
        jumped = _epoch(x0 + V_TRUE, 30.2 + ONE_MS_M, rng)
        assert init.offer(1.0, jumped, clock_reset=announced) is None
        fix = init.offer(2.0, _epoch(x0 + 2 * V_TRUE, 30.4 + ONE_MS_M, rng))
        assert fix is not None and init.refused_clock_jumps == 1
        assert abs(fix.drift_mps - 0.2) <= 3.0 * np.sqrt(fix.drift_var)
