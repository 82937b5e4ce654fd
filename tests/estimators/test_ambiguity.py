"""Integer ambiguity resolution (nav_computer/estimators/rtk/ambiguity.py): the published 3-D
example of de Jonge & Tiberius (1996), RTKLIB's unit-test vectors, brute-force integer search on
seeded random ill-conditioned problems, the Z-transformation's invariants, the bootstrapped
success rate against a Monte Carlo, the ratio / success-rate gates and partial fixing, the fixed
solution against an independent (information-form) conditioning, and input checks.
GIVEN / WHEN / THEN; tolerances and the origin of each reference value are stated per test."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats

from nav_computer.estimators.rtk.ambiguity import (
    FixResult,
    bootstrap_success_rate,
    decorrelate,
    fixed_solution,
    ils,
    resolve,
    search,
)

# ------------------------------------------------ helpers (independent of the module)


def _sqnorm(a: np.ndarray, cands: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """(a - c)^T Q^-1 (a - c) per row of ``cands``, straight from np.linalg.solve."""
    e = np.atleast_2d(a - cands)
    return np.einsum("ij,ij->i", e, np.linalg.solve(Q, e.T).T)


def _brute_force(
    a: np.ndarray, Q: np.ndarray, chi2: float, m: int
) -> tuple[np.ndarray, np.ndarray]:
    """The m integer vectors of smallest (a - z)^T Q^-1 (a - z), by exhaustive enumeration.

    Exactness: every z with norm <= chi2 lies in the box |z_i - a_i| <= sqrt(chi2 Q_ii) (the
    maximum of e_i over the ellipsoid e^T Q^-1 e <= chi2, Cauchy-Schwarz in the Q^-1 metric).
    The widest coordinate k is not enumerated: for fixed other coordinates the norm is a
    parabola in z_k, c + Lam_kk (z_k - mu)^2, so that prefix's m best z_k are among the 2m
    integers floor(mu) - m + 1 .. floor(mu) + m.  Every other box point is enumerated (chunked
    over the first remaining coordinate), so if chi2 >= the m-th smallest norm the result is the
    exact m best.  No LAMBDA step is used."""
    n = a.size
    half = np.sqrt(chi2 * np.diag(Q))
    lo = np.ceil(a - half).astype(np.int64)
    hi = np.floor(a + half).astype(np.int64)
    Lam = np.linalg.inv(Q)
    W = np.linalg.cholesky(Lam)  # Q^-1 = W W^T
    k = int(np.argmax(hi - lo))
    others = [i for i in range(n) if i != k]
    offsets = np.arange(-m + 1, m + 1)
    axes = [np.arange(lo[i], hi[i] + 1) for i in others]
    outer = axes[0] if axes else np.zeros(1, dtype=np.int64)
    best_z = np.zeros((0, n), dtype=np.int64)
    best_n = np.zeros(0)
    for v in outer:
        sub = [np.array([v])] + axes[1:] if axes else []
        if sub:
            pre = np.stack(np.meshgrid(*sub, indexing="ij"), axis=-1).reshape(-1, len(others))
        else:
            pre = np.zeros((1, 0), dtype=np.int64)
        # minimiser of the parabola in z_k: mu = a_k + Lam_k,o (a_o - z_o) / Lam_kk
        mu = a[k] + (a[others] - pre) @ Lam[k, others] / Lam[k, k]
        zk = np.floor(mu)[:, None].astype(np.int64) + offsets[None, :]
        cube = np.zeros((pre.shape[0], offsets.size, n), dtype=np.int64)
        cube[:, :, others] = pre[:, None, :]
        cube[:, :, k] = zk
        full = cube.reshape(-1, n)
        norms = np.sum(((a - full) @ W) ** 2, axis=1)
        cat_z = np.concatenate([best_z, full])
        cat_n = np.concatenate([best_n, norms])
        keep = np.argsort(cat_n, kind="stable")[:m]
        best_z, best_n = cat_z[keep], cat_n[keep]
    return best_z, best_n


def _random_problem(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Q = U diag(lambda) U^T, U a random rotation, lambda log-uniform in 3e-5..2 cycles^2
    (condition numbers up to ~6e4, strongly correlated ambiguities); a uniform in +-50 cycles."""
    U, _ = np.linalg.qr(rng.normal(size=(n, n)))
    lam = 10.0 ** rng.uniform(-4.5, 0.3, n)
    return rng.uniform(-50.0, 50.0, n), (U * lam) @ U.T


def _int_det_is_unit(Z: np.ndarray) -> bool:
    """|det Z| = 1 for an integer matrix <=> its inverse is an integer matrix: round the float
    inverse and check Z @ Zi == I exactly in integer arithmetic."""
    Zi = np.rint(np.linalg.inv(Z.astype(float))).astype(np.int64)
    return bool(np.array_equal(Z @ Zi, np.eye(Z.shape[0], dtype=np.int64)))


# ---------------------------------------------------------------- published examples

# de Jonge, P.J. & Tiberius, C.C.J.M. (1996) "The LAMBDA method for integer ambiguity estimation:
# implementation aspects", Delft Geodetic Computing Centre LGR series No. 12: sec. 3.8 eq. 3.37
# (Q_ahat), sec. 3.9 eq. 3.39 (Z^*) and 3.40 (Q_zhat), sec. 4.12 eq. 4.31 (ahat), 4.32 (zhat),
# and the text after fig. 4.4: "The solution, the integer least-squares estimate, is
# a = (5, 3, 4). In the transformed problem we obtain z = (2, -5, 10) ... The squared norm is
# 0.218".  (The report ships as lgr12.pdf with the LAMBDA Fortran in the public repository
# shjzhang/KineOrbits, src/LAMADA/; its Matlab driver call_lam.m uses the same numbers.)
Q_DJT = np.array([[6.290, 5.978, 0.544], [5.978, 6.292, 2.340], [0.544, 2.340, 6.288]])
A_DJT = np.array([5.45, 3.10, 2.97])
ZSTAR_DJT = np.array([[1, -1, 0], [-2, 3, -1], [3, -3, 1]])  # z = Z^* a (eq. 3.39)
QZ_DJT = np.array([[0.626, 0.230, 0.082], [0.230, 4.476, 0.334], [0.082, 0.334, 1.146]])
ZHAT_DJT = np.array([2.35, -4.57, 10.02])


def test_published_3d_example_de_jonge_tiberius():
    # GIVEN the published 3-D example (LGR 12 sec. 3.8 / 4.12, cited above)
    # THEN the published numbers are consistent with each other: Z^* Q Z^*T is the published
    # Q_zhat to 5e-4 (its 3-decimal rounding) and Z^* ahat the published zhat to 1e-12 (exact:
    # integer combinations of 2-decimal numbers)
    np.testing.assert_allclose(ZSTAR_DJT @ Q_DJT @ ZSTAR_DJT.T, QZ_DJT, rtol=0, atol=5e-4)
    np.testing.assert_allclose(ZSTAR_DJT @ A_DJT, ZHAT_DJT, rtol=0, atol=1e-12)
    # WHEN decorrelated
    Z, L, D = decorrelate(Q_DJT)
    # THEN our Z is the published transformation up to the order of the ambiguities (the report
    # says it permuted them "for plotting purposes"): the columns of Z are the rows of Z^*
    assert sorted(map(tuple, Z.T)) == sorted(map(tuple, ZSTAR_DJT))
    # and Z^T Q Z is the published Q_zhat in that order, to 5e-4 (3 decimals)
    perm = [next(r for r in range(3) if tuple(ZSTAR_DJT[r]) == tuple(col)) for col in Z.T]
    np.testing.assert_allclose(Z.T @ Q_DJT @ Z, QZ_DJT[np.ix_(perm, perm)], rtol=0, atol=5e-4)
    # WHEN integer least squares is run
    cands, norms = ils(A_DJT, Q_DJT, ncands=2)
    # THEN the best candidate is the published a = (5, 3, 4), z = Z^* a = (2, -5, 10), and its
    # squared norm the published 0.218 to 5e-4 (3 decimals)
    assert cands[0].tolist() == [5, 3, 4]
    assert (ZSTAR_DJT @ cands[0]).tolist() == [2, -5, 10]
    assert norms[0] == pytest.approx(0.218, abs=5e-4)
    # and the second best (not published) equals a brute-force search over a box that holds
    # the ellipsoid of radius^2 = 1 (> both norms, see _brute_force), norms to 1e-9 relative
    bf, bf_norms = _brute_force(A_DJT, Q_DJT, chi2=1.0, m=2)
    assert cands.tolist() == bf.tolist()
    np.testing.assert_allclose(norms, bf_norms, rtol=1e-9)


# RTKLIB 2.4.2's unit test of lambda(): test/utest/t_lambda.c in tomojitakasu/RTKLIB (commit
# e339c933c5aa7a38dd9e4a41cb6b30fe875bccaf): float ambiguities a1/a2, covariances Q1/Q2, the
# two best integer vectors F1/F2 and squared norms s1/s2, checked there to 1e-4 (its tolerance,
# used here too; the norms are printed to 6 decimals there).
_A1 = np.array([1585184.171, -6716599.430, 3915742.905, 7627233.455, 9565990.879, 989457273.200])
_Q1 = np.full((6, 6), 0.112202)
np.fill_diagonal(_Q1, 0.227134)
_Q1[5, :5] = _Q1[:5, 5] = 0.103473
_Q1[5, 5] = 0.434339
_F1 = np.array([
    [1585184, -6716599, 3915743, 7627234, 9565991, 989457273],
    [1585184, -6716600, 3915743, 7627233, 9565991, 989457273],
])
_S1 = np.array([3.507984, 3.708456])
_A2 = np.array([-13324172.755747, -10668894.713608, -7157225.010770, -6149367.974367,
                -7454133.571066, -5969200.494550, 8336734.058423, 6186974.084502,
                -17549093.883655, -13970158.922370])
# Q2 = [[A, B], [B, C]] with 5x5 blocks: A = 0.223160 (I + 1 1^T) (0.446320 on the diagonal),
# B = 0.286388 (I + 1 1^T) (0.572775 on the diagonal), C = 0.367531 (I + 1 1^T) (0.735063)
_Q2 = np.zeros((10, 10))
for (r, c), (off, diag) in {(0, 0): (0.223160, 0.446320), (0, 5): (0.286388, 0.572775),
                            (5, 0): (0.286388, 0.572775), (5, 5): (0.367531, 0.735063)}.items():
    block = np.full((5, 5), off)
    np.fill_diagonal(block, diag)
    _Q2[r:r + 5, c:c + 5] = block
_F2 = np.array([
    [-13324188, -10668901, -7157236, -6149379, -7454143, -5969220, 8336726, 6186960, -17549108,
     -13970171],
    [-13324188, -10668908, -7157236, -6149379, -7454143, -5969220, 8336717, 6186960, -17549108,
     -13970171],
])
_S2 = np.array([1506.435789, 1612.811795])


@pytest.mark.parametrize(("a", "Q", "F", "s"), [(_A1, _Q1, _F1, _S1), (_A2, _Q2, _F2, _S2)],
                         ids=["utest1_n6", "utest2_n10"])
def test_rtklib_unit_test_vectors(a, Q, F, s):
    # GIVEN RTKLIB's t_lambda.c vectors (cited above; ambiguities of up to 1e9 cycles)
    # WHEN integer least squares is run for the two best candidates
    cands, norms = ils(a, Q, ncands=2)
    # THEN they are RTKLIB's integers exactly and its squared norms to 1e-4 (its tolerance)
    assert cands.tolist() == F.tolist()
    np.testing.assert_allclose(norms, s, rtol=0, atol=1e-4)


# ---------------------------------------------------------------- brute force


def test_ils_equals_brute_force_on_random_ill_conditioned_problems():
    # GIVEN 240 seeded random problems, n = 1..6 (40 each), condition numbers up to ~5e4
    rng = np.random.default_rng(20261217)
    conds = []
    for t in range(240):
        n = 1 + t % 6
        a, Q = _random_problem(rng, n)
        conds.append(np.linalg.cond(Q))
        # WHEN ILS returns the two best candidates
        cands, norms = ils(a, Q, ncands=2)
        # THEN the reported norms are the candidates' own (direct solve), to 1e-9 relative
        direct = _sqnorm(a, cands, Q)
        np.testing.assert_allclose(norms, direct, rtol=1e-9, atol=1e-12)
        # and brute force over the box of the ellipsoid whose radius^2 is the larger direct norm
        # of two distinct integer vectors (an upper bound of the true second-smallest norm, so
        # the box is exact whatever ILS returned) finds the same two, norms to 1e-9 relative
        assert not np.array_equal(cands[0], cands[1])
        chi2 = float(direct.max()) * (1.0 + 1e-9) + 1e-12
        bf, bf_norms = _brute_force(a, Q, chi2, m=2)
        assert cands.tolist() == bf.tolist(), (t, n)
        np.testing.assert_allclose(norms, bf_norms, rtol=1e-9, atol=1e-12)
    # and the set was ill-conditioned as claimed (seeded: the largest is ~1.4e4 or more)
    assert max(conds) > 1e4


def test_five_best_candidates_equal_brute_force():
    # GIVEN 30 seeded random problems, n = 2..6
    rng = np.random.default_rng(5)
    for t in range(30):
        n = 2 + t % 5
        a, Q = _random_problem(rng, n)
        # WHEN the five best are asked for
        cands, norms = ils(a, Q, ncands=5)
        # THEN they are brute force's five best (box of the largest direct norm, exact as above),
        # norms ascending and equal to 1e-9 relative
        chi2 = float(_sqnorm(a, cands, Q).max()) * (1.0 + 1e-9) + 1e-12
        bf, bf_norms = _brute_force(a, Q, chi2, m=5)
        assert cands.tolist() == bf.tolist()
        np.testing.assert_allclose(norms, bf_norms, rtol=1e-9, atol=1e-12)
        assert np.all(np.diff(norms) >= 0.0)


def test_search_in_the_decorrelated_space_maps_back_to_ils():
    # GIVEN a random n = 5 problem, its decorrelation and zhat = Z^T a
    a, Q = _random_problem(np.random.default_rng(11), 5)
    Z, L, D = decorrelate(Q)
    # WHEN search runs on zhat directly
    zc, zn = search(Z.T @ a, L, D, ncands=2)
    # THEN Z^-T z are ILS's candidates exactly (integers) and the norms agree to 1e-9 relative
    # (the only difference: ils shifts a by an integer vector first)
    cands, norms = ils(a, Q, ncands=2)
    back = np.rint(np.linalg.solve(Z.T.astype(float), zc.T.astype(float)).T).astype(np.int64)
    assert back.tolist() == cands.tolist()
    np.testing.assert_allclose(zn, norms, rtol=1e-9)


# ---------------------------------------------------------------- Z-transformation


def test_decorrelation_invariants_on_random_problems():
    # GIVEN 200 seeded random problems, n = 1..12 (the random family above)
    rng = np.random.default_rng(7)
    for t in range(200):
        n = 1 + t % 12
        _, Q = _random_problem(rng, n)
        Z, L, D = decorrelate(Q)
        # THEN Z is an integer matrix with |det Z| = 1 (exact, integer inverse)
        assert Z.dtype.kind == "i" and _int_det_is_unit(Z)
        # and Z^T Q Z = L^T diag(D) L to 1e-9 relative to its largest element
        Qz = Z.T @ Q @ Z
        np.testing.assert_allclose(L.T @ np.diag(D) @ L, Qz, rtol=0,
                                   atol=1e-9 * np.max(np.abs(Qz)))
        # with L unit lower triangular and D > 0, prod(D) = det Q (unimodular) to 1e-9 relative
        assert np.array_equal(np.triu(L, 1), np.zeros((n, n))) and np.all(np.diag(L) == 1.0)
        assert np.all(D > 0.0)
        assert np.prod(D) == pytest.approx(np.linalg.det(Q), rel=1e-9)
        # and the reduction's end conditions (de Jonge & Tiberius 1996 sec. 3.5 and eq. 3.36):
        # |l_ij| <= 1/2 (size-reduced, 1e-12 for round-off) and no permutation left that would
        # lower d_{k+1} by more than the module's 1e-6 cycles^2 swap margin
        assert np.all(np.abs(np.tril(L, -1)) <= 0.5 + 1e-12)
        k = np.arange(n - 1)
        assert np.all(D[k] + L[k + 1, k] ** 2 * D[k + 1] + 1e-6 >= D[k + 1])


# ---------------------------------------------------------------- success rate


def test_bootstrap_success_rate_closed_form():
    # GIVEN one ambiguity of sigma = 0.1 cycle, and three independent ones
    # THEN P = 2 Phi(1 / (2 sigma)) - 1 (Teunissen 1998) with Phi from scipy, to 1e-14
    assert bootstrap_success_rate(np.array([0.01])) == pytest.approx(
        2.0 * stats.norm.cdf(5.0) - 1.0, abs=1e-14)
    d = np.array([0.04, 0.09, 0.25])
    ref = float(np.prod(2.0 * stats.norm.cdf(1.0 / (2.0 * np.sqrt(d))) - 1.0))
    assert bootstrap_success_rate(d) == pytest.approx(ref, abs=1e-14)


def _bootstrap_mc(zhat: np.ndarray, Qz: np.ndarray) -> np.ndarray:
    """Integer bootstrapping (Teunissen 1998) written from Gaussian conditioning on Qz alone
    (no L, D): from the last ambiguity to the first, round z_i conditioned on the integers
    already fixed: zhat_{i|I} = zhat_i - Q_{i,I} Q_{I,I}^-1 (zhat_I - zcheck_I)."""
    n = Qz.shape[0]
    out = np.zeros_like(zhat)
    for i in range(n - 1, -1, -1):
        rest = np.arange(i + 1, n)
        cond = zhat[:, i].copy()
        if rest.size:
            c = np.linalg.solve(Qz[np.ix_(rest, rest)], Qz[rest, i])
            cond -= (zhat[:, rest] - out[:, rest]) @ c
        out[:, i] = np.floor(cond + 0.5)
    return out


@pytest.mark.parametrize("scale", [0.02, 0.06, 0.15], ids=["P~0.997", "P~0.89", "P~0.55"])
def test_bootstrap_success_rate_matches_monte_carlo(scale):
    # GIVEN a correlated n = 4 covariance (scaled to success rates ~0.55 .. 0.997) and 20000
    # seeded float draws around the integer truth 0, in the decorrelated space z = Z^T a
    rng = np.random.default_rng(42)
    B = rng.normal(size=(4, 4))
    Q = scale * (B @ B.T / 4.0 + 0.2 * np.eye(4))
    Z, _, D = decorrelate(Q)
    Qz = Z.T @ Q @ Z
    N = 20000
    zhat = rng.multivariate_normal(np.zeros(4), Qz, size=N)
    # WHEN bootstrapping is simulated (independently of the module, _bootstrap_mc)
    hits = np.all(_bootstrap_mc(zhat, Qz) == 0.0, axis=1).mean()
    # THEN the closed form is the Monte Carlo rate within 4.5 binomial sigmas
    # (sqrt(P (1 - P) / N) <= 0.0036 here; 4.5 sigma: false alarm ~7e-6 per case)
    P = bootstrap_success_rate(D)
    sigma = math.sqrt(P * (1.0 - P) / N)
    assert abs(hits - P) <= 4.5 * sigma, (hits, P, sigma)


def test_bootstrap_success_rate_bounds_ils_success_rate_from_below():
    # GIVEN a correlated n = 3 covariance with bootstrap success rate ~0.76, and 1500 seeded
    # float draws around the integer truth (3, -2, 7)
    rng = np.random.default_rng(8)
    B = rng.normal(size=(3, 3))
    Q = 0.06 * (B @ B.T / 3.0 + 0.2 * np.eye(3))
    truth = np.array([3, -2, 7])
    _, _, D = decorrelate(Q)
    P_b = bootstrap_success_rate(D)
    N = 1500
    draws = rng.multivariate_normal(truth.astype(float), Q, size=N)
    # WHEN ILS fixes each draw
    ok = np.mean([np.array_equal(ils(x, Q, ncands=1)[0][0], truth) for x in draws])
    # THEN the ILS success rate is at least the bootstrap rate (Teunissen 1999), within
    # 4.5 binomial sigmas (sqrt(P (1 - P) / N) ~ 0.01)
    assert ok >= P_b - 4.5 * math.sqrt(P_b * (1.0 - P_b) / N), (ok, P_b)


# ---------------------------------------------------------------- resolve


def _good_cov(n: int, sigma2_cyc2: float = 2e-3) -> np.ndarray:
    """A well-determined DD-like covariance: sigma^2 (I + 0.5 1 1^T) [cycles^2]."""
    return sigma2_cyc2 * (np.eye(n) + 0.5 * np.ones((n, n)))


def test_resolve_fixes_a_well_conditioned_problem():
    # GIVEN 8 ambiguities with sigma ~0.055 cycle, correlated 1/3, and a seeded float draw
    rng = np.random.default_rng(1)
    truth = rng.integers(-1000, 1000, 8)
    Q = _good_cov(8)
    a = rng.multivariate_normal(truth.astype(float), Q)
    # WHEN resolved
    fix = resolve(a, Q)
    # THEN all are fixed, to the truth (integers exactly), with both gates passed and reported
    assert isinstance(fix, FixResult) and fix.fixed and fix.reason == ""
    assert fix.index.tolist() == list(range(8)) and fix.values.tolist() == truth.tolist()
    assert fix.n_float == 0 and fix.ratio >= 3.0 and fix.success_rate >= 0.999
    # and the reported ratio is ILS's second / best norm (1e-12 relative)
    _, norms = ils(a, Q, ncands=2)
    assert fix.ratio == pytest.approx(norms[1] / norms[0], rel=1e-12)


def test_resolve_refuses_two_near_equal_candidates():
    # GIVEN 6 precise ambiguities (sigma 0.03 cycle: success rate ~1) whose first float value
    # sits 0.499 cycle from one integer and 0.501 from the next
    truth = np.array([10, -3, 4, 8, 0, 2])
    Q = 1e-3 * np.eye(6)
    a = truth + np.array([0.499, 0.01, -0.02, 0.0, 0.015, -0.01])
    # WHEN resolved without partial fixing
    fix = resolve(a, Q, partial=False)
    # THEN the ratio test refuses it: ratio = (0.501^2 + r) / (0.499^2 + r), r the other
    # components' norm (hand computation: ~1.008 < 3), the success rate itself passing
    r = np.sum(np.array([0.01, -0.02, 0.0, 0.015, -0.01]) ** 2)
    assert not fix.fixed and fix.index.size == 0 and fix.values.size == 0 and fix.n_float == 6
    assert fix.ratio == pytest.approx((0.501**2 + r) / (0.499**2 + r), rel=1e-9)
    assert fix.success_rate >= 0.999
    assert "ratio" in fix.reason and "success rate" not in fix.reason


def test_resolve_refuses_when_every_subset_is_ambiguous():
    # GIVEN 6 ambiguities all halfway between integers (to 0.002 cycle)
    Q = 1e-3 * np.eye(6)
    a = np.array([0.5, 1.499, -2.501, 3.5, 4.502, 5.498])
    # WHEN resolved with partial fixing
    fix = resolve(a, Q, partial=True, min_fixed=4)
    # THEN nothing is fixed, and the reason names both the full set and the partial search
    assert not fix.fixed and fix.n_float == 6
    assert "full set of 6" in fix.reason and "partial" in fix.reason


def _one_poor_problem() -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """7 ambiguities: 6 well determined (_good_cov), one (index 3) with sigma 2 cycles, weakly
    correlated with the rest (0.01 cycles^2): a newly risen, low satellite."""
    rng = np.random.default_rng(3)
    n, poor = 7, 3
    Q = np.zeros((n, n))
    good = [i for i in range(n) if i != poor]
    Q[np.ix_(good, good)] = _good_cov(6)
    Q[poor, :] = Q[:, poor] = 0.01
    Q[poor, poor] = 4.0
    truth = rng.integers(-500, 500, n)
    a = rng.multivariate_normal(truth.astype(float), Q)
    return a, Q, truth, poor


def test_partial_fixing_drops_the_poorly_determined_ambiguity():
    # GIVEN 6 good ambiguities and a very poor one (sigma 2 cycles)
    a, Q, truth, poor = _one_poor_problem()
    # WHEN resolved without partial fixing THEN the full set fails the success-rate gate
    # (its bootstrapped rate is below 0.5: the poor one's own factor erf(1/(2 sqrt(8))) ~ 0.2)
    full = resolve(a, Q, partial=False)
    assert not full.fixed and full.success_rate < 0.5 and "success rate" in full.reason
    # WHEN resolved with partial fixing (default drop order: largest conditional variance)
    fix = resolve(a, Q)
    # THEN the other six are fixed to the truth and the poor one is left float
    good = [i for i in range(7) if i != poor]
    assert fix.fixed and fix.index.tolist() == good and fix.values.tolist() == truth[good].tolist()
    assert fix.n_float == 1 and fix.ratio >= 3.0 and fix.success_rate >= 0.999
    # and a caller's order (e.g. by elevation) starting with the poor one does the same
    by_order = resolve(a, Q, order=[poor, 0, 1, 2])
    assert by_order.fixed and by_order.index.tolist() == good
    # while an order that never drops it (0, 1, 2 only) finds no passing subset of >= 4
    never = resolve(a, Q, order=[0, 1, 2])
    assert not never.fixed and "partial" in never.reason


def test_min_fixed_gates_small_sets():
    # GIVEN 3 well-determined ambiguities
    rng = np.random.default_rng(4)
    truth = np.array([1, 2, 3])
    Q = _good_cov(3)
    a = rng.multivariate_normal(truth.astype(float), Q)
    # THEN with the default min_fixed = 4 nothing is fixed (reason says so); with 3 all are
    refused = resolve(a, Q)
    assert not refused.fixed and "min_fixed" in refused.reason
    fix = resolve(a, Q, min_fixed=3)
    assert fix.fixed and fix.values.tolist() == truth.tolist()


def test_fixed_solution_against_information_form_conditioning():
    # GIVEN a state [position (3) | 7 ambiguities] with a seeded random covariance, and the
    # partial fix of the one-poor problem (6 of 7 fixed) placed at state indices 3..9
    a, Qa, _, _ = _one_poor_problem()
    fix = resolve(a, Qa)
    assert fix.fixed and fix.index.size == 6
    # (joint covariance of pos = K a + w, w ~ N(0, S): P_aa = Qa, P_xa = K Qa, P_xx = K Qa K^T + S,
    # positive definite by construction; K [m/cycle] ~ 0.19 m like an L1 wavelength)
    rng = np.random.default_rng(9)
    K = 0.19 * rng.normal(size=(3, 7))
    Cs = rng.normal(size=(3, 3))
    S = 0.01 * (Cs @ Cs.T + np.eye(3))
    P = np.block([[K @ Qa @ K.T + S, K @ Qa], [Qa @ K.T, Qa]])
    P = 0.5 * (P + P.T)  # exactly symmetric (the module symmetrises its copies)
    x = np.concatenate([rng.normal(size=3), a])
    idx_amb = np.arange(3, 10)
    # WHEN the state is conditioned on the fixed integers
    xf, Pf = fixed_solution(x, P, idx_amb, fix)
    # THEN it equals the conditional of the Gaussian computed in information form, independent
    # of the covariance form used by the module: with Lambda = P^-1 and r the free states,
    # x_r|a = x_r - Lambda_rr^-1 Lambda_ra (a_check - a), P_r|a = Lambda_rr^-1 (Schur
    # complement identity), to 1e-9 relative
    sel = idx_amb[fix.index]
    r = np.setdiff1d(np.arange(10), sel)
    Lam = np.linalg.inv(P)
    Lrr_inv = np.linalg.inv(Lam[np.ix_(r, r)])
    ref_x = x[r] - Lrr_inv @ Lam[np.ix_(r, sel)] @ (fix.values - x[sel])
    np.testing.assert_allclose(xf[r], ref_x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(Pf[np.ix_(r, r)], Lrr_inv, rtol=1e-9, atol=1e-12)
    # and the fixed states are the integers with (numerically) zero variance and covariance,
    # to 1e-9 of the largest variance
    np.testing.assert_array_equal(xf[sel], fix.values.astype(float))
    assert np.max(np.abs(Pf[sel, :])) <= 1e-9 * np.max(np.diag(P))
    # and a refused fix leaves the state as it was
    x0, P0 = fixed_solution(x, P, idx_amb, resolve(a, Qa, partial=False))
    np.testing.assert_array_equal(x0, x)
    np.testing.assert_array_equal(P0, P)


# ---------------------------------------------------------------- bad input

_Q_OK = _good_cov(3)
_A_OK = np.array([0.1, 1.2, -0.3])


@pytest.mark.parametrize(("a", "Q", "match"), [
    (_A_OK, _Q_OK + np.triu(np.full((3, 3), 1e-3), 1), "not symmetric"),
    (_A_OK, np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), "positive definite"),
    (_A_OK, np.zeros((3, 3)), "positive definite"),
    (np.array([0.1, np.nan, 0.2]), _Q_OK, "NaN"),
    (_A_OK, np.where(np.eye(3) > 0, np.nan, _Q_OK), "NaN"),
    (_A_OK, _good_cov(4), "4x4"),
    (_A_OK, np.ones(3), "square"),
    (np.zeros(0), np.zeros((0, 0)), "empty"),
    (np.ones((3, 1)), _Q_OK, "1-D"),
    (np.array([1e17, 0.0, 0.0]), _Q_OK, "2\\^52"),
    (_A_OK, np.diag([1.0, 1.0, 1e-14]), "numerically singular"),
], ids=["asymmetric", "indefinite", "zero", "nan_a", "nan_Q", "shape", "Q_1d", "n0", "a_2d",
        "huge", "cond_1e14"])
def test_bad_input_raises_value_error(a, Q, match):
    # GIVEN a malformed problem THEN ils and resolve raise ValueError naming the problem
    with pytest.raises(ValueError, match=match):
        ils(a, Q)
    with pytest.raises(ValueError, match=match):
        resolve(a, Q)


def test_bad_arguments_of_the_other_entry_points():
    # GIVEN well-formed problems with one bad argument THEN each raises ValueError
    Z, L, D = decorrelate(_Q_OK)
    for call in (
        lambda: decorrelate(np.array([[1.0, 0.0], [0.0, -1.0]])),
        lambda: search(np.zeros(2), L, D),
        lambda: search(np.zeros(3), L.T, D),
        lambda: search(np.zeros(3), L, -D),
        lambda: ils(_A_OK, _Q_OK, ncands=0),
        lambda: resolve(_A_OK, _Q_OK, ratio_threshold=0.5),
        lambda: resolve(_A_OK, _Q_OK, min_fixed=0),
        lambda: resolve(_A_OK, _Q_OK, order=[0, 0]),
        lambda: resolve(_A_OK, _Q_OK, order=[5]),
        lambda: bootstrap_success_rate(np.array([0.1, 0.0])),
        lambda: fixed_solution(np.zeros(3), _Q_OK, [0, 1, 7], resolve(_A_OK, _Q_OK, min_fixed=1)),
        lambda: fixed_solution(np.zeros(3), _Q_OK, [0, 1], resolve(_A_OK, _Q_OK, min_fixed=1)),
    ):
        with pytest.raises(ValueError):
            call()


def test_box_of_brute_force_is_exact_on_a_known_case():
    # GIVEN a diagonal Q (the ILS solution is componentwise rounding, by hand)
    Q = np.diag([0.3, 2.0, 0.05])
    a = np.array([0.4, -1.7, 2.2])
    # THEN the test's brute force finds rounding (0, -2, 2) as best with its hand-computed norm
    # 0.4^2/0.3 + 0.3^2/2 + 0.2^2/0.05, to 1e-12; ILS agrees
    bf, bf_norms = _brute_force(a, Q, chi2=4.0, m=1)
    assert bf[0].tolist() == [0, -2, 2]
    assert bf_norms[0] == pytest.approx(0.16 / 0.3 + 0.09 / 2.0 + 0.04 / 0.05, abs=1e-12)
    assert ils(a, Q, ncands=1)[0][0].tolist() == [0, -2, 2]
    # (and enumerating with itertools over the same box gives the same minimum)
    half = np.sqrt(4.0 * np.diag(Q))
    pts = itertools.product(*[range(math.ceil(ai - h), math.floor(ai + h) + 1)
                              for ai, h in zip(a, half, strict=True)])
    assert min(pts, key=lambda p: float(_sqnorm(a, np.array([p]), Q)[0])) == (0, -2, 2)
