"""The seed's complementary filter design (seed IV.A-B, Appendix A, Table 4.1)."""

import numpy as np

from nav_computer.estimators import SEED_RV_DIAG, SEED_RW_DIAG
from nav_computer.estimators.complementary import design as cd


def test_riccati_solution_satisfies_seed_eq_4_5_in_seed_units():
    # GIVEN the Appendix A model, Rw of eq. 4.7 and Rv of eq. 4.9
    design = cd.design_filter(cd.seed_los_rows(True), SEED_RW_DIAG, SEED_RV_DIAG)
    # WHEN P is mapped back to the seed's units (clock in seconds, C column 3e8)
    a, b1, c, rw, rv, p = cd.seed_units(design, cd.SEED_C_MPS)
    # THEN eq. 4.5 holds to 1e-9 relative (brief), and A - HC is stable (seed IV.A)
    assert cd.riccati_residual(a, b1, c, rw, rv, p) < 1e-9
    assert np.max(np.linalg.eigvals(design.a_cl).real) < 0.0


def test_gain_is_eq_4_6():
    design = cd.design_filter(cd.seed_los_rows(True), SEED_RW_DIAG, SEED_RV_DIAG)
    h = design.p @ design.model.c.T @ np.linalg.inv(design.rv)
    assert np.allclose(design.h, h, rtol=1e-12, atol=0)


def test_printed_design_bandwidths_are_about_three_radps():
    # GIVEN eq. 4.9 as printed on Appendix A's geometry (third line of sight renormalised: as
    # printed its norm is 1.137, an OCR casualty)
    design = cd.design_filter(cd.seed_los_rows(True), SEED_RW_DIAG, SEED_RV_DIAG)
    bw = cd.bandwidths_radps(design)
    table = np.array(cd.SEED_TABLE_4_1_RADPS)
    # THEN every bandwidth is within 20% of Table 4.1 and the mean within 10% ("near three
    # radians per second", seed IV.B).  Measured: 3.38 3.53 3.58 3.41 3.46 3.11 (P3 +19%).
    assert np.all(np.abs(bw / table - 1.0) < 0.20)
    assert abs(bw.mean() / table.mean() - 1.0) < 0.10


def test_seed_design_loop_reproduces_table_4_1_within_10_percent():
    # GIVEN the seed's procedure (IV.A): start at Rv = I, adjust Rv, iterate
    design, bw = cd.tune_rv_for_bandwidth(cd.seed_los_rows(True), SEED_RW_DIAG,
                                          cd.SEED_TABLE_4_1_RADPS, tol=0.02)
    # THEN each pseudorange's 3 dB bandwidth is within 10% of Table 4.1 (brief)
    assert np.all(np.abs(bw / np.array(cd.SEED_TABLE_4_1_RADPS) - 1.0) < 0.10)
    # and the bandwidth is measured relative to the DC gain, which is not unity (seed IV.B)
    dc = np.abs(np.diag(cd.frequency_response(design.a_cl, design.h, design.model.c, 0.0)))
    assert np.all(dc < 0.999)


def test_accelerometer_to_estimate_is_high_pass():
    # GIVEN the seed's design; WHEN the response from a_x, a_y, a_z to the pseudorange estimates
    design = cd.design_filter(cd.seed_los_rows(True), SEED_RW_DIAG, SEED_RV_DIAG)
    m = design.model
    def gain(w):
        return np.abs(cd.frequency_response(design.a_cl, m.b2, m.c, w)).max()

    # THEN negligible gain at low frequency (Fig. 4.5-4.7): < 1 mm per m/s^2 at 1e-3 rad/s, rising
    # 20 dB/decade (the accelerometer-bias integrator washes a constant input out) ...
    assert gain(1e-3) < 1e-3
    assert 9.0 < gain(1e-2) / gain(1e-3) < 11.0
    # ... and relative to pure double integration (the INS alone, 1/w^2) it is a high-pass:
    # ~1 well above the ~3 rad/s crossover, vanishing below it
    assert abs(gain(100.0) * 100.0**2 - 1.0) < 0.15
    assert gain(1e-2) * 1e-2**2 < 1e-6


def test_zoh_discretisation_matches_continuous_step():
    # the IMU-rate ZOH of eq. 4.3 equals the continuous closed loop over one period
    design = cd.design_filter(cd.seed_los_rows(True), SEED_RW_DIAG, SEED_RV_DIAG)
    phi, gamma = cd.zoh_closed_loop(design.a_cl, design.h, 0.005)
    import scipy.linalg
    assert np.allclose(phi, scipy.linalg.expm(design.a_cl * 0.005), atol=1e-12)
    # Gamma = int_0^dt expm(A s) ds H (trapezoid on a fine grid as the independent computation)
    s = np.linspace(0, 0.005, 201)
    integ = np.trapezoid([scipy.linalg.expm(design.a_cl * x) for x in s], s, axis=0) @ design.h
    assert np.allclose(gamma, integ, rtol=1e-6, atol=1e-12)


def test_sampled_zoh_loop_radius_grows_with_the_epoch_interval():
    # the reason for the discrete-Riccati fallback (complementary.py): stable at 5 Hz, not at 0.5 Hz
    design = cd.design_filter(cd.seed_los_rows(True), SEED_RW_DIAG, SEED_RV_DIAG)
    _, rho_fast = cd.discrete_gain(design, 0.2)
    _, rho_slow = cd.discrete_gain(design, 2.0)
    assert rho_fast < 0.95 < 1.0 < rho_slow
