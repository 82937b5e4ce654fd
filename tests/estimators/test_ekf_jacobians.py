"""Each measurement's Jacobian against finite differences (navlie habit), and the Joseph update."""

import numpy as np

from nav_computer.estimators.ekf.fuse import pseudorange_h, pseudorange_jacobian, scalar_update
from nav_computer.ins.quaternion import quat_from_euler_ned, quat_from_rotvec, quat_mul, quat_to_dcm


def _perturbed(x, dx):
    p, q, clk = x
    q2 = quat_mul(quat_from_rotvec(*dx[6:9]), q)  # C_true = (I + [dtheta x]) C
    return p + dx[0:3], q2, clk + dx[15]


def test_pseudorange_jacobian_matches_central_differences():
    rng = np.random.default_rng(5)
    for _ in range(20):
        p = rng.normal(0, 500, 3)
        q = quat_from_euler_ned(*rng.uniform(-0.5, 0.5, 3))
        lever = rng.normal(0, 2.0, 3)
        sat = rng.normal(0, 1, 3)
        sat = sat / np.linalg.norm(sat) * 2.2e7
        sat[2] = abs(sat[2])
        h = pseudorange_jacobian(p, np.array(quat_to_dcm(q)), lever, sat)
        num = np.zeros(17)
        for i in list(range(9)) + [15]:
            e = np.zeros(17)
            eps = 1e-2 if i < 6 or i == 15 else 3e-3  # rounding ~5e-9 m on 2.2e7 m
            e[i] = eps
            pp, qp, cp = _perturbed((p, q, 0.0), e)
            pm, qm, cm = _perturbed((p, q, 0.0), -e)
            num[i] = (pseudorange_h(pp, np.array(quat_to_dcm(qp)), lever, sat, cp)
                      - pseudorange_h(pm, np.array(quat_to_dcm(qm)), lever, sat, cm)) / (2 * eps)
        # tolerance: central-difference truncation and float64 rounding on a 2.2e7 m range
        assert np.allclose(h, num, atol=2e-5), (h, num)


def test_joseph_update_equals_the_textbook_update_for_the_optimal_gain():
    rng = np.random.default_rng(7)
    a = rng.normal(size=(17, 17))
    p = a @ a.T + np.eye(17)
    h = rng.normal(size=17)
    r = 0.7
    p2, dx, nu, s, ratio, fused = scalar_update(p, np.zeros(17), h, 0.3, r, gate_sigma=5.0)
    k = p @ h / (h @ p @ h + r)
    assert fused and np.isclose(s, h @ p @ h + r)
    assert np.allclose(p2, p - np.outer(k, h) @ p, rtol=1e-9, atol=1e-9)
    assert np.allclose(dx, k * 0.3)
    assert np.isclose(ratio, 0.3**2 / (25.0 * s))


def test_gate_rejects_beyond_five_sigma():
    p = np.eye(17)
    h = np.zeros(17)
    h[0] = 1.0
    # innovation variance 2; 5 sigma = 7.07: 7.2 is rejected, 7.0 fused
    assert not scalar_update(p, np.zeros(17), h, 7.2, 1.0, 5.0)[5]
    assert scalar_update(p, np.zeros(17), h, 7.0, 1.0, 5.0)[5]
