"""EKF fusion of pseudoranges (seed V.B-V.C): tightly coupled, every satellite in view, moving
satellites, GNSS antenna lever arm, one scalar update per satellite (sequential), Joseph form.

Measurement model (ENU, at the epoch):
    rho_i = | s_i - (p + C l) | + clk + v_i,         l = lever arm (body FRD)
Jacobian w.r.t. the error state (e_i = unit line of sight, receiver -> satellite):
    d rho / d dp = -e_i',   d rho / d dtheta = e_i' [(C l) x],   d rho / d clk = 1.
"""

from __future__ import annotations

import math

import numpy as np

from nav_computer.estimators.checks import test_ratio
from nav_computer.estimators.ekf.predict import CLK, P_, TH, V_, N


def pseudorange_h(p_enu: np.ndarray, c_body_to_enu: np.ndarray, lever_body: np.ndarray,
                  sat_enu: np.ndarray, clock_m: float) -> float:
    d = sat_enu - (p_enu + c_body_to_enu @ lever_body)
    return float(math.sqrt(d @ d) + clock_m)


def pseudorange_jacobian(p_enu: np.ndarray, c_body_to_enu: np.ndarray, lever_body: np.ndarray,
                         sat_enu: np.ndarray) -> np.ndarray:
    cl = c_body_to_enu @ lever_body
    d = sat_enu - (p_enu + cl)
    e = d / math.sqrt(d @ d)
    h = np.zeros(N)
    h[P_] = -e
    # d(C l)/d dtheta = -[(C l) x]  ->  d rho = -e' (-[(C l) x]) dtheta
    # e' [a x] dtheta = e . (a x dtheta) = (e x a) . dtheta
    h[TH] = np.cross(e, cl)
    h[CLK] = 1.0
    return h


def scalar_update(p: np.ndarray, dx: np.ndarray, h: np.ndarray, residual: float, r: float,
                  gate_sigma: float, fuse: bool = True):
    """One sequential scalar update of the error state.

    ``residual`` = z - h(x_nominal); the innovation is residual - H dx (dx accumulated so far in
    this epoch).  Returns (P, dx, innovation, innovation variance, test ratio, fused)."""
    ph = p @ h
    s = float(h @ ph) + r
    nu = residual - float(h @ dx)
    ratio = test_ratio(nu, s, gate_sigma)
    if not fuse or ratio > 1.0:
        return p, dx, nu, s, ratio, False
    k = ph / s
    dx = dx + k * nu
    ikh = np.eye(N) - np.outer(k, h)
    p = ikh @ p @ ikh.T + r * np.outer(k, k)  # P = (I-KH)P(I-KH)' + KRK'
    return 0.5 * (p + p.T), dx, nu, s, ratio, True


def velocity_update(p: np.ndarray, dx: np.ndarray, residual3: np.ndarray, r3: np.ndarray):
    """One vector update with the Doppler velocity fix (z = v_ant, H = [0 I 0 ...] on the
    velocity error; the lever arm's rotation term is in the residual, its attitude Jacobian
    neglected).  Joseph form.  Returns (P, dx, innovation (3,), innovation covariance (3, 3))."""
    nu = residual3 - dx[V_]
    s = p[V_, V_] + r3
    k = np.linalg.solve(s, p[V_, :]).T  # P H' S^-1  (S symmetric)
    dx = dx + k @ nu
    ikh = np.eye(N)
    ikh[:, V_] -= k
    p = ikh @ p @ ikh.T + k @ r3 @ k.T
    return 0.5 * (p + p.T), dx, nu, s
