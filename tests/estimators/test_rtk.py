"""The RTK/INS estimator (``nav_computer.estimators.rtk``) on the deterministic sensor simulator
(``tests.helpers.estsim``): single-differenced carriers = range + clock + lambda N + white noise.

Reference values: a correct integer fix leaves the carrier's own noise, 3-4 mm per single
difference, times a PDOP of about 2 -> errors of about 1 cm; a wrong fix leaves at least one
cycle (0.19 m) on a double difference, decimetres to metres in position.  The bound used for
"fixed correctly" is 5 cm (well above the first, well below the second)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav_computer.estimators import EstimatorConfig, make_estimator
from nav_computer.estimators.ekf.fuse import pseudorange_jacobian
from nav_computer.estimators.ekf.predict import N
from nav_computer.estimators.rtk.fuse import condition_on_integers, dd_model
from tests.helpers.estsim import ORIGIN, SimConfig, run_estimator, simulate

FIXED_OK_M = 0.05
CLEAN = dict(duration_s=80, imu_rate_hz=100, pr_sigma_m=0.3, carrier_sigma_m=0.003,
             doppler_sigma_mps=0.05)


def _run(cfg: SimConfig, est_cfg: EstimatorConfig | None = None):
    est = make_estimator("rtk", est_cfg or EstimatorConfig(), *ORIGIN)
    res = run_estimator(est, simulate(cfg), every=10)
    fixed = np.array(["rtk_fixed" in f for f in res.flags])
    return est, res, fixed


def test_clean_carriers_fix_and_give_centimetres():
    # GIVEN 8 satellites, white code 0.3 m and carrier 3 mm
    est, res, fixed = _run(SimConfig(seed=31, **CLEAN))
    # THEN the ambiguities are fixed within 15 s (measured: 4 s) and stay fixed
    assert est._first_fix_s is not None and est._first_fix_s - 1.4e9 <= 15.0
    after = res.t_rel_s > 20.0
    assert fixed[after].mean() >= 0.95
    # AND while fixed the error is the carrier's (< 5 cm per axis; measured < 1 cm)
    assert np.abs(res.err_enu_m[fixed]).max() < FIXED_OK_M
    # AND the reported covariance is the fixed one (centimetres), not the float one
    sig = np.sqrt(np.diagonal(res.cov_enu_m2[fixed], axis1=1, axis2=2))
    assert sig.max() < 0.05
    # AND the report carries the fix state over time
    rep = est.report_extra(1.4e9)["rtk"]
    assert rep["epochs"]["fixed"] >= 70 and rep["fix_rate_after_first_fix"] >= 0.95
    # AND it carries the float's bootstrapped success rate of every resolved epoch: a
    # probability, at or above the 0.999 gate (EstimatorConfig.rtk_min_success_rate) at every
    # fixed epoch (the gate of ambiguity.resolve; exact comparison, the same floats)
    ps = dict((round(t, 3), p) for t, p in rep["success_rate_sim_t"])
    state = {h[0]: h[1] for h in rep["history_sim_t_state_nfixed_ratio"]}
    assert len(ps) >= 70 and all(0.0 <= p <= 1.0 for p in ps.values())
    fixed_t = [t for t, s in state.items() if s == "fixed"]
    assert fixed_t and all(ps[t] >= 0.999 for t in fixed_t)


def test_unflagged_slip_is_caught_by_the_carrier_innovation():
    # GIVEN a one-cycle slip on G05 at 40 s that neither receiver flags (same arc)
    est, res, fixed = _run(SimConfig(seed=31, carrier_slip=(5, 40.0, 1.0), **CLEAN))
    # THEN the double difference's innovation against the INS-predicted range catches it and
    # its ambiguity restarts
    assert est.stats["slips_detected"] >= 1
    assert est.stats["ambiguities_started"] == 8  # 7 at the start + the restarted one
    # AND no epoch is fixed wrong: the error stays the carrier's
    assert np.abs(res.err_enu_m[res.t_rel_s > 20.0]).max() < FIXED_OK_M
    assert fixed[res.t_rel_s > 45.0].mean() >= 0.9


def test_flagged_loss_of_lock_restarts_the_ambiguity():
    # GIVEN G05 loses lock at 40 s (a new arc, a new integer)
    est, res, fixed = _run(SimConfig(seed=31, carrier_new_arc=(5, 40.0), **CLEAN))
    # THEN its state ends and a new one starts, no slip is "detected", and the fix holds
    assert est.stats["ambiguities_ended"] == 1
    assert est.stats["slips_detected"] == 0
    assert np.abs(res.err_enu_m[res.t_rel_s > 20.0]).max() < FIXED_OK_M
    assert fixed[res.t_rel_s > 45.0].mean() >= 0.9


def test_fix_and_hold_recovers_when_the_carriers_contradict_the_held_fix():
    # GIVEN fix-and-hold, and the reference satellite (G13, 80 deg) slips a cycle at 40 s
    est, res, fixed = _run(SimConfig(seed=31, carrier_slip=(13, 40.0, 1.0), **CLEAN),
                           EstimatorConfig(rtk_fix_and_hold=True))
    # THEN the held fix is contradicted, every ambiguity is reset, and it fixes again, right
    assert est.stats["hold_updates"] > 0
    assert est.stats["wrong_fix_resets"] == 1
    assert np.abs(res.err_enu_m[res.t_rel_s > 20.0]).max() < FIXED_OK_M
    assert fixed[res.t_rel_s > 50.0].mean() >= 0.9


@pytest.mark.parametrize("seed", [41, 42, 43])
def test_correlated_code_errors_give_no_wrong_fix(seed):
    # GIVEN 6 satellites whose code carries a 0.6 m multipath-like error correlated over 200 s
    # (the approach's magnitudes: RTCA DO-229 airborne / GAD ground curves)
    cfg = SimConfig(seed=seed, duration_s=150, imu_rate_hz=50, n_sats=6, pr_sigma_m=0.2,
                    pr_corr_sigma_m=0.6, pr_corr_tau_s=200.0, carrier_sigma_m=0.004,
                    doppler_sigma_mps=0.05)
    est, res, fixed = _run(cfg)
    # THEN whenever the estimator says fixed, the fix is right (measured: fixes from 94-147 s)
    if fixed.any():
        assert np.abs(res.err_enu_m[fixed]).max() < FIXED_OK_M


def test_without_the_code_correlation_the_float_is_overconfident_and_fixes_wrong():
    # GIVEN the same correlated code errors, seed 43, and the code taken as white
    # (rtk_code_corr_time_s = 0): the float ambiguities average a bias as if it were noise
    cfg = SimConfig(seed=43, duration_s=150, imu_rate_hz=50, n_sats=6, pr_sigma_m=0.2,
                    pr_corr_sigma_m=0.6, pr_corr_tau_s=200.0, carrier_sigma_m=0.004,
                    doppler_sigma_mps=0.05)
    _, res, fixed = _run(cfg, EstimatorConfig(rtk_code_corr_time_s=0.0))
    # THEN LAMBDA's validation passes on a wrong integer set (measured: 2.6 m vertical) -- what
    # the inflation of the default prevents (previous test)
    assert fixed.any() and np.abs(res.err_enu_m[fixed]).max() > 0.19


def test_double_difference_jacobian_matches_finite_differences():
    # GIVEN a geometry with a lever arm and two ambiguity states
    rng = np.random.default_rng(5)
    c = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    c = c * np.sign(np.linalg.det(c))
    lever = np.array([0.3, 0.1, -1.3])
    pos = np.array([10.0, -20.0, 300.0])
    sats = rng.normal(size=(3, 3)) * 1e7 + np.array([0.0, 0.0, 2e7])
    n = N + 3
    amb = np.array([1.0, 2.0, 3.0])
    amb_idx = np.array([N, N + 1, N + 2])
    sig = np.full(3, 0.004)

    def h_of(dx):
        p = pos + dx[0:3]
        # C_true = (I + [dtheta x]) C  (ekf.predict's attitude error convention)
        sk = np.array([[0, -dx[8], dx[7]], [dx[8], 0, -dx[6]], [-dx[7], dx[6], 0]])
        rot = (np.eye(3) + sk) @ c
        ant = p + rot @ lever
        res, _, _, _ = dd_model(ant, rot, lever, sats, np.zeros(3), sig, amb + dx[N:], amb_idx,
                                p, 0, n)
        return -res  # res = z - h with z = 0

    _, h, r, _ = dd_model(pos + c @ lever, c, lever, sats, np.zeros(3), sig, amb, amb_idx, pos,
                          0, n)
    eps = 1e-3
    num = np.column_stack([(h_of(np.eye(n)[j] * eps) - h_of(-np.eye(n)[j] * eps)) / (2 * eps)
                           for j in range(n)])
    # THEN the analytic H equals the numerical one on position, attitude and ambiguities
    # (1e-5: ranges of 2e7 m round at 4e-9 m, / 2 eps = 2e-6; truncation eps^2 |l| / 6 ~ 2e-7)
    cols = list(range(0, 3)) + list(range(6, 9)) + [N, N + 1, N + 2]
    np.testing.assert_allclose(h[:, cols], num[:, cols], atol=1e-5)
    # AND R = D diag(sigma^2) D' (common reference -> correlated rows)
    np.testing.assert_allclose(r, np.array([[2.0, 1.0], [1.0, 2.0]]) * 0.004**2)
    # AND the single-difference Jacobian it is built from is the EKF's pseudorange row
    h1 = pseudorange_jacobian(pos, c, lever, sats[1], n) - pseudorange_jacobian(pos, c, lever,
                                                                                sats[0], n)
    np.testing.assert_allclose(h[0, :N], h1[:N])


def test_conditioning_on_integers_matches_the_information_form():
    # GIVEN a float state and covariance; WHEN one combination is fixed to a value
    rng = np.random.default_rng(9)
    a = rng.normal(size=(5, 5))
    p = a @ a.T + np.eye(5)
    x = rng.normal(size=5)
    rows = np.array([[0.0, 0.0, 0.0, 1.0, -1.0]])
    x_fix, p_fix = condition_on_integers(x, p, rows, np.array([2.0]))
    # THEN the constraint holds exactly and P_fix is the limit of a measurement update of
    # vanishing noise (independent computation: Kalman update with R = 1e-12)
    assert float((rows @ x_fix)[0]) == pytest.approx(2.0, abs=1e-9)
    s = rows @ p @ rows.T + 1e-12
    k = p @ rows.T / s
    np.testing.assert_allclose(x_fix, x + (k * (2.0 - rows @ x)).ravel(), atol=1e-6)
    np.testing.assert_allclose(p_fix, p - k @ rows @ p, atol=1e-6)


def test_code_weight_of_the_rtk_estimator():
    # GIVEN an epoch's satellites with a correlated part; the epoch interval 1 s
    est = make_estimator("rtk", EstimatorConfig(rtk_code_corr_time_s=100.0), *ORIGIN)
    ekf = make_estimator("ekf", EstimatorConfig(), *ORIGIN)

    class Sats:
        sigma_m = np.array([0.5, 1.0])
        sigma_corr_m = np.array([0.4, 0.0])

    # THEN R = sigma^2 + (2 tau / T - 1) sigma_c^2 (the rtk docstring); the EKF keeps sigma^2
    np.testing.assert_allclose(est._code_variance(Sats), [0.25 + 199 * 0.16, 1.0])
    np.testing.assert_allclose(ekf._code_variance(Sats), [0.25, 1.0])
    assert math.isclose(float(EstimatorConfig().rtk_code_corr_time_s), 100.0)
