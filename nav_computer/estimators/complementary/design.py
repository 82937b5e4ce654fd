"""The seed's complementary Kalman filter design (seed IV.A-B, Appendix A), as functions.

Synthesis model (seed Fig. 4.1, linearised in Appendix A, eq. A.1), 11 states in the seed's order

    x = [b_x, b_y, b_z, clk_s, drift, v_x, v_y, v_z, p_x, p_y, p_z]
        accelerometer-bias integrators (driven by w1..w3), clock difference [s] and drift
        (w4, w5: the two-state clock of seed eq. 2.26), velocity, position (tangent plane),
    u = inertial acceleration (seed eq. 2.34), z = n pseudorange errors,
    A, B1 (noise), B2 (input), C = [0 0 0 c 0 0 0 0 d(range)/d(position)].

Gain: the algebraic Riccati equation in estimator form (seed eq. 4.5)
    A P + P A' - P C' Rv^-1 C P + B1 Rw B1' = 0,     H = P C' Rv^-1     (seed eq. 4.6;
the seed prints a minus sign there, which with its eq. 4.2-4.3 would give an unstable A - HC; the
standard Kalman-Bucy gain is positive).  Filter (seed eq. 4.3): x_dot = (A - HC) x + B2 u + H z.

Numerically the clock states are carried in metres (c*clk, c*drift): the similarity transform
T = diag(1,1,1,c,c,1,...) leaves the filter's input/output behaviour unchanged and removes the
1e-19 / 3e8 scaling that would otherwise ruin the Riccati solver's conditioning.  ``seed_units``
maps P back for the residual check of eq. 4.5 in the seed's own units.

Discretisation for running at the IMU rate (seed V.A): the exact zero-order-hold of eq. 4.3's
closed loop, [Phi Gamma; 0 I] = expm([A-HC  H; 0 0] dt), the pseudorange errors held between
samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from archytas.frames import C_MPS
from archytas.gnss.seed_sky import SEED_LOS_ROWS, seed_los_rows  # noqa: F401  (Appendix A, re-exported)

N_STATES = 11
IDX_BIAS = slice(0, 3)
IDX_CLK = 3
IDX_DRIFT = 4
IDX_VEL = slice(5, 8)
IDX_POS = slice(8, 11)

SEED_C_MPS = 3.0e8  # Appendix A writes 3 x 10^8
SEED_TABLE_4_1_RADPS = (3.10, 3.15, 3.00, 3.15, 3.10, 3.125)


@dataclass(frozen=True)
class SynthesisModel:
    a: np.ndarray  # (11, 11)
    b1: np.ndarray  # (11, 5) noise inputs w1..w5
    b2: np.ndarray  # (11, 3) inertial acceleration
    c: np.ndarray  # (n, 11)
    c_mps: float  # the clock column's scale: 1.0 when clocks are in metres


def synthesis_model(los_rows: np.ndarray, c_mps: float = 1.0) -> SynthesisModel:
    """Appendix A's A, B = [B1 B2], C for the given line-of-sight rows (n >= 4).

    ``c_mps = SEED_C_MPS`` gives the seed's units (clock in seconds); 1.0 gives metres."""
    los = np.asarray(los_rows, dtype=float)
    a = np.zeros((N_STATES, N_STATES))
    a[IDX_CLK, IDX_DRIFT] = 1.0  # clock difference' = drift (+ w4)
    a[5, 0] = a[6, 1] = a[7, 2] = 1.0  # velocity' = bias (+ u)
    a[8, 5] = a[9, 6] = a[10, 7] = 1.0  # position' = velocity
    b1 = np.zeros((N_STATES, 5))
    b1[0, 0] = b1[1, 1] = b1[2, 2] = 1.0
    b1[IDX_CLK, 3] = 1.0
    b1[IDX_DRIFT, 4] = 1.0
    b2 = np.zeros((N_STATES, 3))
    b2[5, 0] = b2[6, 1] = b2[7, 2] = 1.0
    c = np.zeros((los.shape[0], N_STATES))
    c[:, IDX_CLK] = c_mps
    c[:, IDX_POS] = los
    return SynthesisModel(a, b1, b2, c, c_mps)


@dataclass(frozen=True)
class FilterDesign:
    model: SynthesisModel  # metre units
    rw: np.ndarray
    rv: np.ndarray
    p: np.ndarray  # Riccati solution (metre units)
    h: np.ndarray  # (11, n) Kalman gain
    a_cl: np.ndarray  # A - HC


def design_filter(los_rows: np.ndarray, rw_diag: tuple[float, ...], rv_diag) -> FilterDesign:
    """Solve eq. 4.5 and eq. 4.6 (metre units).  ``rw_diag`` in the seed's units (eq. 4.7)."""
    model = synthesis_model(los_rows, 1.0)
    rw = np.diag(np.array(rw_diag, dtype=float))
    rw[3, 3] *= C_MPS**2
    rw[4, 4] *= C_MPS**2
    rv = np.diag(np.asarray(rv_diag, dtype=float))
    q = model.b1 @ rw @ model.b1.T
    # eq. 4.5 is the dual (filter) Riccati equation: scipy's A'X + XA - XBR^-1B'X + Q = 0 with
    # A -> A', B -> C'.
    p = scipy.linalg.solve_continuous_are(model.a.T, model.c.T, q, rv)
    p = 0.5 * (p + p.T)
    h = p @ model.c.T @ np.linalg.inv(rv)  # eq. 4.6
    return FilterDesign(model, rw, rv, p, h, model.a - h @ model.c)


def seed_units(design: FilterDesign, c_mps: float = C_MPS) -> tuple[np.ndarray, ...]:
    """(A, B1, C, Rw, Rv, P) of the design in the seed's units (clock in seconds)."""
    t_inv = np.ones(N_STATES)
    t_inv[IDX_CLK] = t_inv[IDX_DRIFT] = 1.0 / c_mps
    m = design.model
    p_s = design.p * np.outer(t_inv, t_inv)
    c_s = m.c.copy()
    c_s[:, IDX_CLK] = c_mps
    rw_s = design.rw.copy()
    rw_s[3, 3] /= C_MPS**2
    rw_s[4, 4] /= C_MPS**2
    return m.a, m.b1, c_s, rw_s, design.rv, p_s


def riccati_residual(a, b1, c, rw, rv, p) -> float:
    """Relative residual of seed eq. 4.5: ||res|| / (sum of the norms of its four terms)."""
    ap = a @ p
    pcrcp = p @ c.T @ np.linalg.solve(rv, c @ p)
    q = b1 @ rw @ b1.T
    res = ap + ap.T - pcrcp + q
    scale = 2 * np.linalg.norm(ap) + np.linalg.norm(pcrcp) + np.linalg.norm(q)
    return float(np.linalg.norm(res) / scale)


def frequency_response(a_cl: np.ndarray, b: np.ndarray, c: np.ndarray,
                       w_radps: float) -> np.ndarray:
    """C (jwI - A_cl)^-1 B (eq. 4.8 with B = H, or B = B2 for the accelerometer inputs)."""
    n = a_cl.shape[0]
    return c @ np.linalg.solve(1j * w_radps * np.eye(n) - a_cl, b.astype(complex))


def _modal(a_cl: np.ndarray):
    lam, v = np.linalg.eig(a_cl)
    return lam, v, np.linalg.inv(v)


def bandwidths_radps(design: FilterDesign) -> np.ndarray:
    """3 dB bandwidth of each pseudorange input to its own estimate, relative to its DC gain
    (seed IV.B: "the bandwidth is three decibels less than the steady state gain"), eq. 4.8.

    G_ii(jw) = c_i V diag(1/(jw - lambda)) V^-1 h_i (modal form, cheap per frequency); the first
    frequency, going up, where |G_ii| falls to |G_ii(0)|/sqrt(2)."""
    return _bandwidths(design.a_cl, design.h, design.model.c)


def _bandwidths(a_cl: np.ndarray, h: np.ndarray, c: np.ndarray) -> np.ndarray:
    lam, v, vinv = _modal(a_cl)
    left = c @ v  # (n, 11)
    right = vinv @ h  # (11, n)
    n = c.shape[0]
    out = np.empty(n)
    ws = np.logspace(-3, 3, 361)
    for i in range(n):
        coef = left[i] * right[:, i]

        def mag(w: float) -> float:
            return float(abs(np.sum(coef / (1j * w - lam))))  # noqa: B023 -- this pass only

        target = mag(0.0) / np.sqrt(2.0)
        mags = np.abs((coef[None, :] / (1j * ws[:, None] - lam[None, :])).sum(axis=1))
        below = np.nonzero(mags < target)[0]
        if below.size == 0:
            out[i] = np.inf
            continue
        k = below[0]
        lo, hi = (ws[k - 1], ws[k]) if k > 0 else (1e-6, ws[0])
        for _ in range(50):
            mid = np.sqrt(lo * hi)
            if mag(mid) < target:
                hi = mid
            else:
                lo = mid
        out[i] = np.sqrt(lo * hi)
    return out


def tune_rv_for_bandwidth(
    los_rows: np.ndarray,
    rw_diag: tuple[float, ...],
    target_radps,
    rv0=None,
    tol: float = 0.01,
    max_iter: int = 40,
) -> tuple[FilterDesign, np.ndarray]:
    """The seed's design loop (IV.A, last step): "adjust Rv to increase or decrease the bandwidths
    as required and iterate", automated.  Start from Rv = I (the seed's first iteration) or rv0;
    each pass scales Rv_ii by (bw_i / target_i)^4 (bandwidth ~ Rv^-1/4 locally) until every
    bandwidth is within ``tol`` of its target.  Returns (design, bandwidths)."""
    n = np.asarray(los_rows).shape[0]
    target = np.broadcast_to(np.asarray(target_radps, dtype=float), (n,))
    rv = np.ones(n) if rv0 is None else np.array(rv0, dtype=float)
    design = design_filter(los_rows, rw_diag, rv)
    bw = bandwidths_radps(design)
    for _ in range(max_iter):
        ratio = bw / target
        if np.all(np.abs(ratio - 1.0) < tol):
            break
        rv = rv * np.clip(ratio, 0.5, 2.0) ** 4
        design = design_filter(los_rows, rw_diag, rv)
        bw = bandwidths_radps(design)
    return design, bw


def zoh_closed_loop(a_cl: np.ndarray, h: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH of eq. 4.3's closed loop: x_{k+1} = Phi x_k + Gamma z_k (z held over dt)."""
    n, m = h.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = a_cl
    blk[:n, n:] = h
    e = scipy.linalg.expm(blk * dt_s)
    return e[:n, :n], e[:n, n:]


def van_loan(a: np.ndarray, qc: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Phi = expm(A dt), Qd = int_0^dt Phi(s) Qc Phi(s)' ds (Van Loan 1978)."""
    n = a.shape[0]
    blk = np.zeros((2 * n, 2 * n))
    blk[:n, :n] = -a
    blk[:n, n:] = qc
    blk[n:, n:] = a.T
    e = scipy.linalg.expm(blk * dt_s)
    phi = e[n:, n:].T
    qd = phi @ e[:n, n:]
    return phi, 0.5 * (qd + qd.T)


def discrete_gain(design: FilterDesign, t_s: float) -> tuple[np.ndarray, float]:
    """Seed V.A ("the solution of the discrete, rather than the continuous, Riccati equation"):
    the steady-state gain of the same synthesis model sampled at the epoch interval T, with
    Qd = int Phi B1 Rw B1' Phi' (Van Loan) and Rd = Rv / T (the sampled equivalent of the
    continuous sensor noise).  Returns (K, spectral radius of the sampled ZOH loop) -- the latter
    says whether eq. 4.3 run at the IMU rate with held pseudorange errors is stable at this T."""
    m = design.model
    phi, qd = van_loan(m.a, m.b1 @ design.rw @ m.b1.T, t_s)
    rd = design.rv / t_s
    p = scipy.linalg.solve_discrete_are(phi.T, m.c.T, qd, rd)
    k = p @ m.c.T @ np.linalg.inv(m.c @ p @ m.c.T + rd)
    s = zoh_closed_loop(design.a_cl, design.h, t_s)[1]
    rho = float(np.max(np.abs(np.linalg.eigvals(phi - s @ m.c))))
    return k, rho
