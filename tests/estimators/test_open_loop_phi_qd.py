"""The complementary filter's open-loop Phi_A(tau), Qd(tau) (polynomial coefficients, cached)
against a direct transcription of the Appendix A model's closed forms (per axis the chain
bias -> velocity -> position driven by bias walk and acceleration noise, and the two-state
clock of seed eq. 2.26), and against the matrix exponential for Phi (A nilpotent)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from nav_computer.estimators.complementary import design as cd
from nav_computer.estimators.complementary import open_loop_phi_qd


def _direct(tau, q_bias, q_acc, q_clk, q_drift):
    phi = np.eye(cd.N_STATES)
    qd = np.zeros((cd.N_STATES, cd.N_STATES))
    t2, t3, t4, t5 = tau**2, tau**3, tau**4, tau**5
    for k in range(3):
        b, v, p = k, 5 + k, 8 + k
        phi[v, b], phi[p, b], phi[p, v] = tau, 0.5 * t2, tau
        for (i, j), val in {
            (b, b): q_bias * tau, (b, v): q_bias * t2 / 2, (b, p): q_bias * t3 / 6,
            (v, v): q_bias * t3 / 3 + q_acc * tau, (v, p): q_bias * t4 / 8 + q_acc * t2 / 2,
            (p, p): q_bias * t5 / 20 + q_acc * t3 / 3,
        }.items():
            qd[i, j] = qd[j, i] = val
    c, d = cd.IDX_CLK, cd.IDX_DRIFT
    phi[c, d] = tau
    qd[c, c] = q_clk * tau + q_drift * t3 / 3
    qd[c, d] = qd[d, c] = q_drift * t2 / 2
    qd[d, d] = q_drift * tau
    return phi, qd


@pytest.mark.parametrize("tau", [0.0, 1e-3, 0.02, 1.0, 7.5])
def test_open_loop_phi_qd_equals_the_closed_forms(tau):
    q = (1e-4, 4e-2, 0.036, 0.14)
    phi, qd = open_loop_phi_qd(tau, *q)
    ref_phi, ref_qd = _direct(tau, *q)
    np.testing.assert_allclose(phi, ref_phi, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(qd, ref_qd, rtol=1e-12, atol=1e-18)
    a = np.zeros((cd.N_STATES, cd.N_STATES))
    for k in range(3):
        a[5 + k, k] = a[8 + k, 5 + k] = 1.0
    a[cd.IDX_CLK, cd.IDX_DRIFT] = 1.0
    np.testing.assert_allclose(phi, scipy.linalg.expm(a * tau), rtol=1e-12, atol=1e-12)
