"""Double-differenced carrier-phase fusion of the RTK/INS estimator.

Measurement (one epoch, satellites i with a single-differenced carrier sd_i and an ambiguity
state a_i; reference r = the highest of them):

    z_i = sd_i - sd_r = (rho_i(p + C l) - rho_r(p + C l)) + (a_i - a_r) + e_i - e_r

a_i the single-differenced ambiguity in metres (lambda N_i plus both receivers' phase biases,
which are common to every satellite and cancel in a_i - a_r, an integer number of cycles).
Both receivers' clocks cancel.  Jacobian: the pseudorange's position / attitude rows of i minus
r (``ekf.fuse.pseudorange_jacobian``), +1 on a_i, -1 on a_r.  Covariance R = D diag(sigma^2) D'
(D the differencing matrix): the common reference makes the z_i correlated, so they are fused as
one vector (Joseph form).
"""

from __future__ import annotations

import numpy as np

from nav_computer.estimators.ekf.fuse import pseudorange_jacobian


def dd_model(ant_enu: np.ndarray, c_body_to_enu: np.ndarray, lever_body: np.ndarray,
             sat_enu: np.ndarray, sd_m: np.ndarray, sigma_m: np.ndarray, amb_m: np.ndarray,
             amb_index: np.ndarray, pos_enu: np.ndarray, ref: int, n: int):
    """(residual z - h(x), H, R) of the double differences against satellite ``ref`` (an index
    into the arrays; every other satellite gives one row).  ``amb_index``: each satellite's
    ambiguity state index in the error state of size ``n``."""
    d = sat_enu - ant_enu
    rng = np.sqrt(np.einsum("ij,ij->i", d, d))
    others = [k for k in range(len(sd_m)) if k != ref]
    m = len(others)
    res = np.empty(m)
    h = np.zeros((m, n))
    h_ref = pseudorange_jacobian(pos_enu, c_body_to_enu, lever_body, sat_enu[ref], n)
    for row, k in enumerate(others):
        res[row] = (sd_m[k] - sd_m[ref]) - (rng[k] - rng[ref]) - (amb_m[k] - amb_m[ref])
        h[row] = pseudorange_jacobian(pos_enu, c_body_to_enu, lever_body, sat_enu[k], n) - h_ref
        h[row, amb_index[k]] += 1.0
        h[row, amb_index[ref]] -= 1.0
    var = sigma_m**2
    r = np.full((m, m), var[ref]) + np.diag(var[others])  # D diag(sigma^2) D'
    return res, h, r, others


def vector_update(p: np.ndarray, dx: np.ndarray, h: np.ndarray, residual: np.ndarray,
                  r: np.ndarray):
    """One vector update: innovation nu = residual - H dx, S = H P H' + R, K = P H' S^-1,
    dx += K nu, P = (I-KH)P(I-KH)' + KRK'.  Returns (P, dx, nu, S)."""
    nu = residual - h @ dx
    ph = p @ h.T
    s = h @ ph + r
    s = 0.5 * (s + s.T)
    k = np.linalg.solve(s, ph.T).T
    dx = dx + k @ nu
    ikh = np.eye(p.shape[0]) - k @ h
    p = ikh @ p @ ikh.T + k @ r @ k.T
    return 0.5 * (p + p.T), dx, nu, s


def condition_on_integers(x: np.ndarray, p: np.ndarray, a_rows: np.ndarray,
                          target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The fixed solution: the float state conditioned on the linear combinations a_rows x
    taking the values ``target`` exactly (Teunissen 1995; RTKLIB's resamb_LAMBDA):
        x_fix = x - P A' (A P A')^-1 (A x - target),  P_fix = P - P A' (A P A')^-1 A P."""
    pa = p @ a_rows.T
    qa = a_rows @ pa
    qa = 0.5 * (qa + qa.T)
    k = np.linalg.solve(qa, pa.T).T
    x_fix = x - k @ (a_rows @ x - target)
    p_fix = p - k @ pa.T
    return x_fix, 0.5 * (p_fix + p_fix.T)
