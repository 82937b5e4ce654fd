"""EKF fusion of pseudoranges (seed V.B-V.C): tightly coupled, every satellite in view, moving
satellites, GNSS antenna lever arm, one scalar update per satellite (sequential), Joseph form;
and of the Doppler velocity fix (one 3-vector update).  Every measurement offered fills
``InnovationRecord``s, fused or not (``pr:Gnn`` per satellite, ``dop:vE|vN|vU`` per axis).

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
from nav_computer.types import InnovationRecord

DOPPLER_AXES = ("vE", "vN", "vU")


def pseudorange_h(p_enu: np.ndarray, c_body_to_enu: np.ndarray, lever_body: np.ndarray,
                  sat_enu: np.ndarray, clock_m: float) -> float:
    d = sat_enu - (p_enu + c_body_to_enu @ lever_body)
    return float(math.sqrt(d @ d) + clock_m)


def pseudorange_jacobian(p_enu: np.ndarray, c_body_to_enu: np.ndarray, lever_body: np.ndarray,
                         sat_enu: np.ndarray, n: int = N) -> np.ndarray:
    """H of one pseudorange over an error state of ``n`` (the 17, or more when the RTK
    estimator appends its ambiguities)."""
    cl = c_body_to_enu @ lever_body
    d = sat_enu - (p_enu + cl)
    e = d / math.sqrt(d @ d)
    h = np.zeros(n)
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
    ikh = np.eye(p.shape[0]) - np.outer(k, h)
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
    ikh = np.eye(p.shape[0])
    ikh[:, V_] -= k
    p = ikh @ p @ ikh.T + k @ r3 @ k.T
    return 0.5 * (p + p.T), dx, nu, s


def velocity_innovation(p: np.ndarray, dx: np.ndarray, residual3: np.ndarray,
                        r3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Doppler velocity's innovation and its covariance without an update (not fused)."""
    return residual3 - dx[V_], p[V_, V_] + r3


def doppler_records(t_s: float, vel_enu_mps: np.ndarray, r3: np.ndarray, nu3: np.ndarray,
                    s3: np.ndarray, gate_sigma: float, fused: bool,
                    rejected: bool) -> list[InnovationRecord]:
    """One record per ENU axis of the Doppler velocity fix (observation = the fix's antenna
    velocity; test ratio per axis on the diagonal of the innovation covariance)."""
    return [InnovationRecord(t_s, f"dop:{DOPPLER_AXES[k]}", float(vel_enu_mps[k]),
                             float(r3[k, k]), float(nu3[k]), float(s3[k, k]),
                             test_ratio(float(nu3[k]), float(s3[k, k]), gate_sigma), fused,
                             rejected) for k in range(3)]
