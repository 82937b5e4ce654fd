"""Integer ambiguity resolution: LAMBDA decorrelation, MLAMBDA search, validation, partial fixing.

The float solution of a carrier-phase estimator gives real-valued ambiguities ``a`` [cycles] and
their covariance ``Q`` [cycles^2].  Integer least squares (ILS, Teunissen 1995) looks for

    a_check = argmin_{z in Z^n} (a - z)^T Q^-1 (a - z)

in two steps (Teunissen 1995, J. Geodesy 70:65-82; de Jonge & Tiberius 1996, LGR series 12):

1. ``decorrelate``: Q = L^T diag(D) L (L unit lower triangular), then integer Gauss
   transformations and permutations give a unimodular integer Z with Z^T Q Z = L'^T diag(D') L'
   and the conditional variances D' flattened (de Jonge & Tiberius 1996 sec. 3.5-3.7; the
   reduction order of Chang, Yang & Zhou 2005, J. Geodesy 79:552-565, "MLAMBDA").
2. ``search``: depth-first enumeration of the ellipsoid in the decorrelated space with the
   Schnorr-Euchner zig-zag order and a shrinking radius (MLAMBDA's search).

``ils`` puts both together and returns the best ``ncands`` integer vectors in the original space.
``resolve`` validates the best one with the ratio test (second-best / best squared norm, the
RTKLIB convention) and the bootstrapped success rate (Teunissen 1998, J. Geodesy 72:606-612), and
falls back to partial ambiguity resolution (fix a subset) when the full set fails.
``fixed_solution`` conditions a filter state on the fixed integers (de Jonge & Tiberius 1996
eq. 2.7; RTKLIB's resamb_LAMBDA).

Written from the papers; RTKLIB's lambda.c, the TU Delft LAMBDA Matlab and the MLAMBDA paper's
pseudo-code were read to compare conventions, none of their code is copied.  Pure numpy (and
``math.erf`` from the standard library).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "FixResult",
    "bootstrap_success_rate",
    "decorrelate",
    "fixed_solution",
    "ils",
    "resolve",
    "search",
]

# Relative asymmetry of Q accepted as round-off (then Q is symmetrised).
_SYMMETRY_RTOL = 1e-9
# A permutation is applied only if it lowers d_{k+1} by more than this [cycles^2]: stops the
# reduction from cycling on ties (the same guard as RTKLIB's lambda.c reduction).
_SWAP_EPS_CYC2 = 1e-6
# Floats above this [cycles] have no fractional part left in float64.
_MAX_ABS_CYC = 2.0**52
# Largest accepted condition number of Q: float64 carries ~16 digits, so the smallest conditional
# variance of the LtDL keeps ~4 of them at 1e12; beyond ~1e13 the decorrelated D is round-off
# (measured: D left unflattened, the search then takes seconds).  DD float covariances of the
# bench (1-epoch L1 code + phase) stay below ~2e5.
_MAX_COND = 1e12


# ---------------------------------------------------------------- input checks


def _check_vector(a: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(a, dtype=float)
    if v.ndim != 1:
        raise ValueError(f"{name} must be a 1-D vector, got shape {v.shape}")
    if v.size == 0:
        raise ValueError(f"{name} is empty (n = 0 ambiguities)")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} contains NaN or infinite values")
    if np.max(np.abs(v)) >= _MAX_ABS_CYC:
        raise ValueError(f"{name} has values beyond 2^52: no integer resolution left in float64")
    return v


def _check_cov(Q: np.ndarray, n: int | None, name: str = "Q") -> np.ndarray:
    """Square, finite, symmetric (to ``_SYMMETRY_RTOL`` relative), positive definite; returns
    the symmetrised copy."""
    m = np.asarray(Q, dtype=float)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise ValueError(f"{name} must be a square matrix, got shape {m.shape}")
    if m.shape[0] == 0:
        raise ValueError(f"{name} is empty (n = 0 ambiguities)")
    if n is not None and m.shape[0] != n:
        raise ValueError(f"{name} is {m.shape[0]}x{m.shape[0]} but the vector has {n} elements")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{name} contains NaN or infinite values")
    scale = float(np.max(np.abs(m)))
    if float(np.max(np.abs(m - m.T))) > _SYMMETRY_RTOL * scale:
        raise ValueError(f"{name} is not symmetric")
    m = 0.5 * (m + m.T)
    try:
        np.linalg.cholesky(m)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} is not positive definite") from None
    return m


def _check_amb_cov(Q: np.ndarray, n: int | None) -> np.ndarray:
    """``_check_cov`` and a condition number below ``_MAX_COND`` (an ambiguity covariance)."""
    m = _check_cov(Q, n)
    cond = float(np.linalg.cond(m))
    if not cond <= _MAX_COND:
        raise ValueError(f"Q is numerically singular (condition number {cond:.3g} > {_MAX_COND:g})")
    return m


def _check_ltdl(L: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lm = np.asarray(L, dtype=float)
    d = _check_vector(D, "D")
    n = d.size
    if lm.shape != (n, n):
        raise ValueError(f"L must be {n}x{n} to match D, got shape {lm.shape}")
    if not np.all(np.isfinite(lm)):
        raise ValueError("L contains NaN or infinite values")
    if not np.allclose(np.diag(lm), 1.0, rtol=0.0, atol=1e-12) or np.any(np.triu(lm, 1) != 0.0):
        raise ValueError("L must be unit lower triangular")
    if np.any(d <= 0.0):
        raise ValueError("D must be positive (conditional variances)")
    return lm, d


def _check_ncands(ncands: int) -> int:
    if isinstance(ncands, bool) or not isinstance(ncands, int | np.integer) or ncands < 1:
        raise ValueError(f"ncands must be a positive integer, got {ncands!r}")
    return int(ncands)


# ---------------------------------------------------------------- decorrelation


def _ltdl(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Q = L^T diag(D) L with L unit lower triangular, from the last row up (de Jonge & Tiberius
    1996 eq. 3.8 case 3: d_n is the unconditional variance of a_n, d_1 = sigma^2_{1|2..n})."""
    n = Q.shape[0]
    A = Q.copy()
    L = np.zeros((n, n))
    D = np.zeros(n)
    for i in range(n - 1, -1, -1):
        D[i] = A[i, i]  # sigma^2_{i | i+1..n}
        if not D[i] > 0.0:
            raise ValueError("Q is not positive definite (non-positive conditional variance)")
        row = A[i, : i + 1] / D[i]
        L[i, : i + 1] = row
        # remove a_i's contribution: A_{jk} -= A_{ij} A_{ik} / A_{ii}  (j, k < i)
        A[:i, :i] -= np.outer(row[:i], A[i, :i])
    return L, D


def _reduce(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The LAMBDA Z-transformation in the order of MLAMBDA's reduction (Chang, Yang & Zhou
    2005).  Returns (Z, L, D, Zinv) with Z^T Q Z = L^T diag(D) L; Zinv = Z^-1 is kept exactly
    in integers alongside Z (each step is an elementary integer matrix with a known inverse).

    Works on Python lists (n <= ~30: per-element numpy calls would cost more than the
    arithmetic), column-major: Lc[j][r] = L[r, j], Zc[j] = column j of Z, Zi[i] = row i of Z^-1.
    """
    L0, D0 = _ltdl(Q)
    n = D0.size
    Lc: list[list[float]] = L0.T.tolist()
    D: list[float] = D0.tolist()
    Zc: list[list[int]] = [[int(r == c) for r in range(n)] for c in range(n)]
    Zi: list[list[int]] = [[int(r == c) for c in range(n)] for r in range(n)]

    k = n - 2
    k1 = n - 2
    while k >= 0:
        if k <= k1:
            ck = Lc[k]
            for i in range(k + 1, n):
                # integer Gauss transformation Z_ik = I - mu e_i e_k^T, mu = nint(l_ik)
                # (de Jonge & Tiberius 1996 eqs. 3.23-3.24, algorithm ZTRAN): column k of L
                # and Z minus mu times column i
                mu = math.floor(ck[i] + 0.5)
                if mu != 0:
                    ci = Lc[i]
                    for r in range(i, n):
                        ck[r] -= mu * ci[r]
                    Zc[k] = [x - mu * y for x, y in zip(Zc[k], Zc[i], strict=True)]
                    # (I - mu e_i e_k^T)^-1 = I + mu e_i e_k^T: row i of Z^-1 += mu row k
                    Zi[i] = [x + mu * y for x, y in zip(Zi[i], Zi[k], strict=True)]
        lk = Lc[k][k + 1]  # l_{k+1,k}
        # d'_{k+1} after swapping k and k+1 (de Jonge & Tiberius 1996 eq. 3.32)
        delta = D[k] + lk * lk * D[k + 1]
        if delta + _SWAP_EPS_CYC2 < D[k + 1]:  # swap condition eq. 3.36
            eta = D[k] / delta
            lam = D[k + 1] * lk / delta  # l'_{k+1,k}, eq. 3.34
            D[k] = eta * D[k + 1]  # d'_k = d_k d_{k+1} / d'_{k+1}, eq. 3.33
            D[k + 1] = delta
            # rows k, k+1 of the columns left of k, eq. 3.35
            for c in range(k):
                col = Lc[c]
                a0, a1 = col[k], col[k + 1]
                col[k] = -lk * a0 + a1
                col[k + 1] = eta * a0 + lam * a1
            Lc[k][k + 1] = lam
            # the columns below the 2x2 block trade places, eq. 3.28
            ck, ck1 = Lc[k], Lc[k + 1]
            ck[k + 2 :], ck1[k + 2 :] = ck1[k + 2 :], ck[k + 2 :]
            Zc[k], Zc[k + 1] = Zc[k + 1], Zc[k]
            Zi[k], Zi[k + 1] = Zi[k + 1], Zi[k]
            k1 = k
            k = n - 2
        else:
            k -= 1
    L = np.array(Lc, dtype=float).T.copy()
    return (np.array(Zc, dtype=np.int64).T.copy(), L, np.array(D, dtype=float),
            np.array(Zi, dtype=np.int64))


def decorrelate(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """LAMBDA's decorrelating Z-transformation of the ambiguity covariance ``Q`` [cycles^2].

    Returns (Z, L, D): Z integer (int64) and unimodular (|det Z| = 1), L unit lower triangular,
    D > 0 the conditional variances [cycles^2], with Z^T Q Z = L^T diag(D) L.  The decorrelated
    ambiguities are z = Z^T a.
    """
    Z, L, D, _ = _reduce(_check_amb_cov(Q, None))
    return Z, L, D


# ---------------------------------------------------------------- search


def _search(zs: np.ndarray, L: np.ndarray, D: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """MLAMBDA search (Chang, Yang & Zhou 2005, after Schnorr & Euchner 1994): the m
    integer vectors z minimising sum_i (zc_i - z_i)^2 / d_i, zc_i = zs_i - sum_{j>i} l_ji
    (zc_j - z_j) the conditional centre, i.e. (zs - z)^T (L^T diag(D) L)^-1 (zs - z)."""
    n = zs.size
    Lr = L.tolist()
    d = D.tolist()
    zsl = zs.tolist()
    dist = [0.0] * n  # partial squared norm of the levels above k
    zc = [0.0] * n  # conditional centres
    z = [0.0] * n  # current integers (kept as floats for the arithmetic)
    step = [0.0] * n
    S = [[0.0] * n for _ in range(n)]  # S[k][j] = sum_{i>k} l_ij (z_i - zc_i)
    found: list[tuple[float, list[float]]] = []
    maxdist = math.inf

    k = n - 1
    zc[k] = zsl[k]
    z[k] = math.floor(zc[k] + 0.5)
    y = zc[k] - z[k]
    step[k] = 1.0 if y > 0.0 else -1.0
    while True:
        newdist = dist[k] + y * y / d[k]
        if newdist < maxdist:
            if k != 0:
                # go down a level: the centre of z_{k-1} conditioned on z_k..z_n
                k -= 1
                dist[k] = newdist
                dz = z[k + 1] - zc[k + 1]
                Sk, Sk1, Lk1 = S[k], S[k + 1], Lr[k + 1]
                for j in range(k + 1):
                    Sk[j] = Sk1[j] + dz * Lk1[j]
                zc[k] = zsl[k] + Sk[k]
                z[k] = math.floor(zc[k] + 0.5)
                y = zc[k] - z[k]
                step[k] = 1.0 if y > 0.0 else -1.0
            else:
                # a full candidate inside the ellipsoid
                if len(found) < m:
                    found.append((newdist, z.copy()))
                else:
                    imax = max(range(m), key=lambda i: found[i][0])
                    found[imax] = (newdist, z.copy())
                if len(found) == m:
                    maxdist = max(f[0] for f in found)  # shrink the ellipsoid
                # next integer of level 0 in zig-zag order around its centre
                z[0] += step[0]
                y = zc[0] - z[0]
                step[0] = -step[0] - (1.0 if step[0] > 0.0 else -1.0)
        else:
            if k == n - 1:
                break
            # back up a level and take its next integer in zig-zag order
            k += 1
            z[k] += step[k]
            y = zc[k] - z[k]
            step[k] = -step[k] - (1.0 if step[k] > 0.0 else -1.0)
    found.sort(key=lambda f: f[0])
    cands = np.array([f[1] for f in found], dtype=np.int64)
    norms = np.array([f[0] for f in found], dtype=float)
    return cands, norms


def search(
    z_float: np.ndarray, L: np.ndarray, D: np.ndarray, ncands: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """The ``ncands`` best integer vectors for the decorrelated float ambiguities ``z_float``
    with covariance L^T diag(D) L (as from ``decorrelate``).  Returns (candidates (ncands, n)
    int64, squared norms (ncands,) ascending)."""
    lm, d = _check_ltdl(L, D)
    zs = _check_vector(z_float, "z_float")
    if zs.size != d.size:
        raise ValueError(f"z_float has {zs.size} elements but D has {d.size}")
    return _search(zs, lm, d, _check_ncands(ncands))


def ils(a_float: np.ndarray, Q: np.ndarray, ncands: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Integer least squares: the ``ncands`` integer vectors a closest to ``a_float`` [cycles]
    in the metric of ``Q`` [cycles^2], as (candidates (ncands, n) int64, squared norms
    (a - a_check)^T Q^-1 (a - a_check) ascending)."""
    a = _check_vector(a_float, "a_float")
    Qs = _check_amb_cov(Q, a.size)
    m = _check_ncands(ncands)
    # shift by an integer vector so the search works on fractions (an integer translation
    # changes no norm; de Jonge's LAMBDA4 routine does the same)
    shift = np.floor(a + 0.5)
    Z, L, D, Zi = _reduce(Qs)
    zhat = Z.T.astype(float) @ (a - shift)  # z = Z^T a
    zc, norms = _search(zhat, L, D, m)
    # back to the original space: a = Z^-T z, row-wise a^T = z^T Z^-1 (exact in integers)
    cands = zc @ Zi + shift.astype(np.int64)
    return cands, norms


# ---------------------------------------------------------------- validation and fixing


def bootstrap_success_rate(D: np.ndarray) -> float:
    """Success rate of integer bootstrapping with conditional variances ``D`` [cycles^2]
    (Teunissen 1998, "Success probability of integer GPS ambiguity rounding and bootstrapping",
    J. Geodesy 72:606-612):

        P = prod_i (2 Phi(1 / (2 sqrt(d_i))) - 1) = prod_i erf(1 / (2 sqrt(2 d_i)))

    With the decorrelated D it is a lower bound of the ILS success rate (ILS is optimal:
    Teunissen 1999, "An optimality property of the integer least-squares estimator", J. Geodesy
    73:587-593).
    """
    d = _check_vector(D, "D")
    if np.any(d <= 0.0):
        raise ValueError("D must be positive (conditional variances)")
    return float(np.prod([math.erf(1.0 / (2.0 * math.sqrt(2.0 * di))) for di in d]))


@dataclass(frozen=True)
class FixResult:
    """The outcome of ``resolve``.

    ``index``: the fixed ambiguities, as indices into the input vector (ascending, int64);
    ``values`` their integers [cycles] (int64); ``ratio`` second-best / best squared norm and
    ``success_rate`` the bootstrapped success rate of the fixed set (of the full set when nothing
    was fixed);
    ``n_float`` the ambiguities left float; ``reason`` why nothing was fixed ("" when fixed).
    """

    fixed: bool
    index: np.ndarray
    values: np.ndarray
    ratio: float
    success_rate: float
    n_float: int
    reason: str


@dataclass(frozen=True)
class _Attempt:
    index: np.ndarray
    values: np.ndarray
    ratio: float
    success_rate: float
    passed: bool
    why: str


def _attempt(
    a: np.ndarray, Q: np.ndarray, idx: np.ndarray, ratio_threshold: float,
    min_success_rate: float, always_search: bool,
) -> _Attempt:
    """ILS on the subset ``idx`` with both gates."""
    sub_a = a[idx]
    sub_Q = Q[np.ix_(idx, idx)]
    shift = np.floor(sub_a + 0.5)
    Z, L, D, Zi = _reduce(sub_Q)
    ps = bootstrap_success_rate(D)
    ps_ok = ps >= min_success_rate
    if not ps_ok and not always_search:
        return _Attempt(idx, np.zeros(0, np.int64), math.nan, ps, False,
                        f"success rate {ps:.4g} < {min_success_rate:g}")
    zc, norms = _search(Z.T.astype(float) @ (sub_a - shift), L, D, 2)
    # ratio test: ||a - a_2||^2 / ||a - a_1||^2 >= threshold (RTKLIB convention)
    ratio = math.inf if norms[0] <= 0.0 else float(norms[1] / norms[0])
    ratio_ok = ratio >= ratio_threshold
    why = []
    if not ratio_ok:
        why.append(f"ratio {ratio:.3g} < {ratio_threshold:g}")
    if not ps_ok:
        why.append(f"success rate {ps:.4g} < {min_success_rate:g}")
    best = zc[0] @ Zi + shift.astype(np.int64)
    return _Attempt(idx, best, ratio, ps, ratio_ok and ps_ok, " and ".join(why))


def resolve(
    a_float: np.ndarray,
    Q: np.ndarray,
    *,
    ratio_threshold: float = 3.0,
    min_success_rate: float = 0.999,
    min_fixed: int = 4,
    partial: bool = True,
    order: Sequence[int] | np.ndarray | None = None,
) -> FixResult:
    """Fix the float ambiguities ``a_float`` [cycles] with covariance ``Q`` [cycles^2].

    Full ILS first; it is accepted if the ratio test (second-best / best squared norm >=
    ``ratio_threshold``) and the bootstrapped success rate (>= ``min_success_rate``) both pass.
    Otherwise, with ``partial``, ambiguities are dropped one at a time and the remaining subset is
    tried again, until one passes or fewer than ``min_fixed`` would remain.  A fix always has at
    least ``min_fixed`` ambiguities (a full set smaller than that is not fixed).

    Drop order: ``order``, if given, lists input indices in the order they are to be dropped
    (e.g. ascending elevation; indices not listed are never dropped).  Otherwise the ambiguity
    with the largest variance conditioned on the others still in the set, 1 / (Q_S^-1)_ii, goes
    first: det(Q_S without i) = det(Q_S) / sigma^2_{i|rest} (a Schur complement), so it is the
    single drop that leaves the smallest determinant, i.e. ADOP (Teunissen's det^(1/2n)).
    """
    a = _check_vector(a_float, "a_float")
    Qs = _check_amb_cov(Q, a.size)
    n = a.size
    if not ratio_threshold >= 1.0:
        raise ValueError(f"ratio_threshold must be >= 1, got {ratio_threshold}")
    if not 0.0 <= min_success_rate <= 1.0:
        raise ValueError(f"min_success_rate must be in [0, 1], got {min_success_rate}")
    if isinstance(min_fixed, bool) or not isinstance(min_fixed, int | np.integer) or min_fixed < 1:
        raise ValueError(f"min_fixed must be a positive integer, got {min_fixed!r}")
    drop_order: list[int] | None = None
    if order is not None:
        o = np.asarray(order)
        if o.ndim != 1 or (o.size and not np.issubdtype(o.dtype, np.integer)):
            raise ValueError("order must be a 1-D sequence of integer indices")
        drop_order = [int(i) for i in o]
        if any(i < 0 or i >= n for i in drop_order) or len(set(drop_order)) != len(drop_order):
            raise ValueError(f"order must hold distinct indices in 0..{n - 1}")

    def refused(why: str, ratio: float, ps: float) -> FixResult:
        return FixResult(False, np.zeros(0, np.int64), np.zeros(0, np.int64), ratio, ps, n, why)

    full_idx = np.arange(n)
    full = _attempt(a, Qs, full_idx, ratio_threshold, min_success_rate, always_search=True)
    if n < min_fixed:
        return refused(f"{n} ambiguities < min_fixed {min_fixed}", full.ratio, full.success_rate)
    if full.passed:
        return FixResult(True, full_idx, full.values, full.ratio, full.success_rate, 0, "")
    why_full = f"full set of {n}: {full.why}"
    if not partial:
        return refused(why_full, full.ratio, full.success_rate)

    keep = list(range(n))
    pending = list(drop_order) if drop_order is not None else None
    while len(keep) - 1 >= min_fixed:
        if pending is not None:
            if not pending:
                return refused(f"{why_full}; partial: the given order ran out at {len(keep)}",
                               full.ratio, full.success_rate)
            drop = pending.pop(0)
        else:
            # largest conditional variance given the rest of the set: 1 / (Q_S^-1)_ii
            info = np.linalg.inv(Qs[np.ix_(keep, keep)])
            drop = keep[int(np.argmax(1.0 / np.diag(info)))]
        keep.remove(drop)
        idx = np.array(keep)
        att = _attempt(a, Qs, idx, ratio_threshold, min_success_rate, always_search=False)
        if att.passed:
            return FixResult(True, idx, att.values, att.ratio, att.success_rate, n - idx.size, "")
    return refused(f"{why_full}; partial: no subset of >= {min_fixed} passed", full.ratio,
                   full.success_rate)


def fixed_solution(
    x_float: np.ndarray, P: np.ndarray, idx_amb: Sequence[int] | np.ndarray, fix: FixResult
) -> tuple[np.ndarray, np.ndarray]:
    """The state conditioned on the fixed integers (de Jonge & Tiberius 1996 eq. 2.7; RTKLIB's
    resamb_LAMBDA):

        x_check = x - P_xa P_aa^-1 (a - a_check),   P_check = P - P_xa P_aa^-1 P_ax

    ``x_float`` / ``P`` the filter's state and covariance, ``idx_amb`` the state indices of the
    ambiguity vector that was passed to ``resolve`` (so ``idx_amb[fix.index]`` are the fixed
    states).  Returns new arrays (P symmetrised); x and P unchanged when ``fix.fixed`` is False.
    """
    x = np.asarray(x_float, dtype=float)
    if x.ndim != 1 or x.size == 0 or not np.all(np.isfinite(x)):
        raise ValueError("x_float must be a non-empty finite 1-D vector")
    Pm = _check_cov(P, x.size, "P")
    ia = np.asarray(idx_amb)
    if ia.ndim != 1 or ia.size == 0 or not np.issubdtype(ia.dtype, np.integer):
        raise ValueError("idx_amb must be a non-empty 1-D sequence of integer state indices")
    if np.any(ia < 0) or np.any(ia >= x.size) or np.unique(ia).size != ia.size:
        raise ValueError(f"idx_amb must hold distinct indices in 0..{x.size - 1}")
    if not fix.fixed:
        return x.copy(), Pm.copy()
    fi = np.asarray(fix.index)
    if fi.size != np.asarray(fix.values).size or np.any(fi < 0) or np.any(fi >= ia.size):
        raise ValueError("fix.index does not index idx_amb (a FixResult of another problem?)")
    sel = ia[fi]
    Paa = Pm[np.ix_(sel, sel)]
    Pxa = Pm[:, sel]
    c = np.linalg.cholesky(Paa)
    # K = P_xa P_aa^-1 through the Cholesky factor C of P_aa = C C^T (P_aa^-1 = C^-T C^-1)
    K = np.linalg.solve(c.T, np.linalg.solve(c, Pxa.T)).T
    innov = x[sel] - np.asarray(fix.values, dtype=float)
    xf = x - K @ innov
    Pf = Pm - K @ Pxa.T
    Pf = 0.5 * (Pf + Pf.T)
    xf[sel] = np.asarray(fix.values, dtype=float)  # exactly the integers (removes round-off)
    return xf, Pf
