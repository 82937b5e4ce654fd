"""Satellite geometry in the scenario's ENU tangent plane: ranges, lines of sight, the snapshot
least-squares fix (seed II.C "solve a series of non-linear equations"), GDOP, best subset."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from archytas.frames import TangentPlane
from nav_computer.estimators.hatch import L1_WAVELENGTH_M
from nav_computer.types import GnssEpoch

DOPPLER_SIGMA_MPS = 0.2  # range-rate 1-sigma assumed for the Doppler velocity fix (L1, 1 Hz)


@dataclass(frozen=True)
class EpochSats:
    """One epoch's satellites as arrays, ENU, in the epoch's order."""

    prns: tuple[int, ...]
    pos_enu_m: np.ndarray  # (n, 3)
    vel_enu_mps: np.ndarray  # (n, 3)
    pr_m: np.ndarray  # (n,) the pseudorange fused (smoothed when configured and present)
    sigma_m: np.ndarray  # (n,)
    range_rate_mps: np.ndarray | None = None  # (n,) -lambda_L1 x Doppler (nan: none measured)
    sigma_corr_m: np.ndarray | None = None  # (n,) the time-correlated part of sigma_m

    def take(self, idx) -> EpochSats:
        idx = list(idx)
        rr = None if self.range_rate_mps is None else self.range_rate_mps[idx]
        sc = None if self.sigma_corr_m is None else self.sigma_corr_m[idx]
        return EpochSats(tuple(self.prns[i] for i in idx), self.pos_enu_m[idx],
                         self.vel_enu_mps[idx],
                         self.pr_m[idx], self.sigma_m[idx], rr, sc)


def epoch_sats(plane: TangentPlane, epoch: GnssEpoch, use_smoothed: bool,
               sigma_floor_m: float) -> EpochSats:
    """One epoch's satellites in the plane's ENU, as the filters use them."""
    sats = epoch.sats
    if not sats:
        z = np.zeros((0, 3))
        return EpochSats((), z, z, np.zeros(0), np.zeros(0))
    pos = plane.pos_enu(np.array([s.sat_pos_ecef_m for s in sats], dtype=float))
    vel = plane.vec_enu(np.array([s.sat_vel_ecef_mps for s in sats], dtype=float))
    pr = np.array(
        [
            s.smoothed_pseudorange_m
            if (use_smoothed and s.smoothed_pseudorange_m is not None)
            else s.pseudorange_m
            for s in sats
        ],
        dtype=float,
    )
    sig = np.maximum(np.array([s.sigma_m for s in sats], dtype=float), sigma_floor_m)
    # u-blox doMes: + for an approaching satellite, so range rate = -lambda x Doppler
    rr = np.array([-L1_WAVELENGTH_M * s.doppler_hz if s.doppler_hz is not None else np.nan
                   for s in sats], dtype=float)
    sc = np.minimum(np.array([s.sigma_correlated_m for s in sats], dtype=float), sig)
    return EpochSats(tuple(s.prn for s in sats), pos, vel, pr, sig, rr, sc)


def consider_position_cov(los: np.ndarray, sigma_m: np.ndarray,
                          sigma_corr_m: np.ndarray | None) -> np.ndarray:
    """Position covariance (ENU, 3x3) of the time-correlated ranging errors, which a filter
    fusing epoch after epoch treats as white and averages down although they are nearly constant
    over its time constant (minutes against seconds): their snapshot projection through the
    weighted least-squares solution, S diag(sigma_c^2) S', S the position rows of
    (G' W G)^-1 G' W, G = [-los, 1], W = diag(1 / sigma^2) -- a Schmidt "consider" covariance
    added to the reported one (Brown & Hwang 4th ed. 7.6: correlated measurement noise; the
    filter's gains are unchanged)."""
    n = len(sigma_m)
    if sigma_corr_m is None or n < 4 or not np.any(sigma_corr_m > 0.0):
        return np.zeros((3, 3))
    g = design_matrix(los)
    w = 1.0 / np.asarray(sigma_m, float) ** 2
    try:
        s = np.linalg.solve(g.T @ (g * w[:, None]), g.T * w)[:3]
    except np.linalg.LinAlgError:
        return np.zeros((3, 3))
    return (s * np.asarray(sigma_corr_m, float) ** 2) @ s.T


def ranges_los(p_enu_m: np.ndarray, sat_enu_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Geometric ranges and unit lines of sight from the receiver to each satellite."""
    d = sat_enu_m - p_enu_m
    rng = np.sqrt(np.einsum("ij,ij->i", d, d))
    return rng, d / rng[:, None]


def design_matrix(los: np.ndarray) -> np.ndarray:
    """d(pseudorange)/d(position, clock bias): [-e, 1]."""
    return np.hstack([-los, np.ones((los.shape[0], 1))])


@dataclass(frozen=True)
class SnapshotFix:
    pos_enu_m: np.ndarray
    clock_m: float
    cov: np.ndarray  # (4, 4) position + clock
    postfit_m: np.ndarray
    g: np.ndarray


def snapshot_fix(sats: EpochSats, p0_enu_m=None, clock0_m: float = 0.0,
                 iters: int = 6) -> SnapshotFix:
    """Weighted Gauss-Newton solution of the pseudorange equations (n >= 4)."""
    x = np.zeros(4) if p0_enu_m is None else np.r_[np.asarray(p0_enu_m, float), clock0_m]
    w = 1.0 / sats.sigma_m**2
    for _ in range(iters):
        rng, los = ranges_los(x[:3], sats.pos_enu_m)
        g = design_matrix(los)
        r = sats.pr_m - (rng + x[3])
        n = g.T @ (g * w[:, None])
        dx = np.linalg.solve(n, g.T @ (w * r))
        x = x + dx
        if np.max(np.abs(dx)) < 1e-4:
            break
    rng, los = ranges_los(x[:3], sats.pos_enu_m)
    g = design_matrix(los)
    post = sats.pr_m - (rng + x[3])
    cov = np.linalg.inv(g.T @ (g * w[:, None]))
    return SnapshotFix(x[:3], float(x[3]), cov, post, g)


def gdop(los: np.ndarray) -> float:
    g = design_matrix(los)
    try:
        return float(np.sqrt(np.trace(np.linalg.inv(g.T @ g))))
    except np.linalg.LinAlgError:
        return float("inf")


def best_subset(los: np.ndarray, k: int) -> list[int]:
    """Indices of k satellites of low GDOP: greedy backward elimination (drop, each time, the
    satellite whose removal raises GDOP least).  Deterministic; ties go to the lower index."""
    idx = list(range(los.shape[0]))
    while len(idx) > k:
        best_j, best_g = 0, float("inf")
        for j in range(len(idx)):
            rest = idx[:j] + idx[j + 1 :]
            gd = gdop(los[rest])
            if gd < best_g - 1e-12:
                best_j, best_g = j, gd
        idx.pop(best_j)
    return idx


def _range_rate_system(sats: EpochSats, rx_enu_m: np.ndarray):
    """The range-rate model rate_i = e_i . (v_sat,i - v_rx) + drift as a linear system
    y = G [v; d] (G = [-e_i, 1]): (G, y) for every satellite and the indices with a finite
    range rate, or None (no range rates, or fewer than 5)."""
    rr = sats.range_rate_mps
    if rr is None:
        return None
    ok = np.flatnonzero(np.isfinite(rr))
    if len(ok) < 5:
        return None
    _, los = ranges_los(rx_enu_m, sats.pos_enu_m)
    return design_matrix(los), rr - np.einsum("ij,ij->i", los, sats.vel_enu_mps), ok


def _solve_velocity(g: np.ndarray, y: np.ndarray, sigma_mps: float):
    """Least squares of y = G x: (x, (G^T G)^-1, residuals, weighted residual sum), or None."""
    try:
        ninv = np.linalg.inv(g.T @ g)
    except np.linalg.LinAlgError:
        return None
    x = ninv @ (g.T @ y)
    res = y - g @ x
    return x, ninv, res, float(res @ res) / sigma_mps**2


def doppler_velocity(sats: EpochSats, rx_enu_m: np.ndarray,
                     sigma_mps: float = DOPPLER_SIGMA_MPS) -> tuple[np.ndarray, np.ndarray] | None:
    """Receiver velocity from the Doppler range rates (least squares, n >= 5 for a variance
    factor): rate_i = e_i . (v_sat,i - v_rx) + drift, so rate_i - e_i . v_sat,i = [-e_i, 1] [v; d].
    Returns (v_enu (3,), covariance (3, 3) scaled by the a-posteriori variance factor >= 1)."""
    sys_ = _range_rate_system(sats, rx_enu_m)
    if sys_ is None:
        return None
    g_all, y_all, ok = sys_
    sol = _solve_velocity(g_all[ok], y_all[ok], sigma_mps)
    if sol is None:
        return None
    x, ninv, _, wssr = sol
    vf = max(1.0, wssr / (len(ok) - 4))
    return x[:3], ninv[:3, :3] * sigma_mps**2 * vf


@dataclass(frozen=True)
class DopplerFix:
    vel_enu_mps: np.ndarray  # (3,) antenna velocity
    cov: np.ndarray  # (3, 3), scaled by the a-posteriori variance factor (>= 1)
    variance_factor: float
    excluded: tuple[int, ...]  # PRNs left out by the one-step FDE


def doppler_fix(sats: EpochSats, rx_enu_m: np.ndarray, sigma_mps: float,
                p_false_alarm: float, stats: list | None = None) -> DopplerFix | None:
    """The receiver velocity from the range rates (``doppler_velocity``'s model, drift a
    nuisance), with one-step residual FDE (a satellite clock ramp moves one range rate): the
    weighted residual sum above chi-square(n - 4, 1 - P_fa) -> the largest normalised residual
    (w-test) left out once (n >= 6); still failing -> None (not used).  n >= 5.  ``stats``, when
    given, receives (weighted residual sum, degrees of freedom) of every solve, in order."""
    from nav_computer.estimators.checks import chi2_threshold

    sys_ = _range_rate_system(sats, rx_enu_m)
    if sys_ is None:
        return None
    g_all, y_all, ok = sys_
    idx = list(ok)
    excluded: list[int] = []
    while True:
        g = g_all[idx]
        sol = _solve_velocity(g, y_all[idx], sigma_mps)
        if sol is None:
            return None
        x, ninv, res, wssr = sol
        n = len(idx)
        if stats is not None:  # (weighted residual sum, its degrees of freedom) of each solve
            stats.append((float(wssr), n - 4))
        if wssr <= chi2_threshold(n - 4, p_false_alarm):
            vf = max(1.0, wssr / (n - 4))
            return DopplerFix(x[:3], ninv[:3, :3] * sigma_mps**2 * vf, vf, tuple(excluded))
        if excluded or n < 6:
            return None
        q = np.eye(n) - g @ ninv @ g.T
        wt = np.abs(res) / np.sqrt(np.maximum(np.diag(q), 1e-12))
        j = int(np.argmax(wt))
        excluded.append(sats.prns[idx.pop(j)])
