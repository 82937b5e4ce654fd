"""EKF prediction (seed V.A-V.B): the nominal state by the quaternion strapdown at every IMU
sample; the error-state covariance at the lower rate ``ekf_cov_period_s`` (PX4 EKF2 predicts its
covariance at the downsampled IMU rate too), with the specific force averaged over the period.

Error state (17): dp(0:3) dv(3:6) dtheta(6:9, ENU, C_true = (I + [dtheta x]) C) dba(9:12)
dbg(12:15) clock bias (15, m) clock drift (16, m/s).  Continuous error dynamics:
    dp' = dv
    dv' = -[f_enu x] dtheta - C dba - 2 [w_ie x] dv + w_a
    dtheta' = -[w_ie x] dtheta - C dbg + w_g
    dba' = w_ba,  dbg' = w_bg,  clk' = drift + w_c,  drift' = w_d      (seed eq. 2.26)
Discrete: Phi = I + F T + (F T)^2 / 2, Qd = G Qc G' T plus the position/velocity and clock
cross terms of the integrated white noise.

Unmeasured input: when the IMU input of an interval is not a measurement -- a gap in
the CAN stream spanned by holding the last sample, or a sensor the plausibility checks
(``imu_checks``) replaced by its last good value -- the specific force / angular rate error of
the held value is not the sensor's white noise but the vehicle's motion since the hold began.
``unmeasured(dt, accel_hold_s, gyro_hold_s)`` models it as extra white noise whose density grows
with the hold age tau: q_a = UNMEASURED_ACCEL_SIGMA_MPS2^2 tau, q_g = UNMEASURED_GYRO_SIGMA_RADPS^2
tau, so over a hold of T the velocity variance grows by sigma_a^2 T^2 / 2 and the attitude
variance by sigma_g^2 T^2 / 2 (a constant input error of sigma would give sigma^2 T^2: same order).
Sigmas: the approach's turbulence and manoeuvres (specific force within ~1 m/s^2 and rates within
~0.03 rad/s of a value held for a second or two, from the recorded tactical-grade run).
"""

from __future__ import annotations

import numpy as np

from archytas.frames import C_MPS
from nav_computer.estimators.config import EstimatorConfig

N = 17
UNMEASURED_ACCEL_SIGMA_MPS2 = 1.0
UNMEASURED_GYRO_SIGMA_RADPS = 0.03
P_, V_, TH, BA, BG = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
CLK, DRF = 15, 16


def skew(v) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class CovariancePredictor:
    """P <- Phi P Phi' + Qd at ``period_s``; the constant parts of F and the polynomial
    coefficients of Qd(T) = T Q1 + T^2 Q2 + T^3 Q3 are built once per configuration."""

    def __init__(self, cfg: EstimatorConfig, wie_enu: tuple[float, float, float]) -> None:
        self._wie_skew = skew(wie_enu)
        self._acc_dt = 0.0
        self._f_sum = [0.0, 0.0, 0.0]
        self._extra_va = 0.0  # unmeasured input accumulated this period: velocity variance
        self._extra_vg = 0.0  # attitude variance
        self.unmeasured_s = 0.0  # total time propagated on an unmeasured input (report)
        self._bias_infl = (0.0, 0.0)
        self.bias_inflations = 0
        self.set_config(cfg)

    def set_config(self, cfg: EstimatorConfig) -> None:
        """New noise densities / period; the accumulated interval is kept."""
        self.cfg = cfg
        self.period_s = cfg.ekf_cov_period_s
        q_a = cfg.accel_noise_mps2_rthz**2 if cfg.use_accelerometers else 1.0
        self._qc = np.array(
            [q_a] * 3 + [cfg.gyro_noise_radps_rthz**2] * 3 + [cfg.accel_bias_rw_mps2_rths**2] * 3
            + [cfg.gyro_bias_rw_radps_rths**2] * 3
            + [C_MPS**2 * cfg.clock_s1_s, C_MPS**2 * cfg.clock_s2_per_s]
        )
        qc = self._qc
        q1, q2, q3 = np.zeros((N, N)), np.zeros((N, N)), np.zeros((N, N))
        for k in range(3):
            # white accel noise on v (rotation-invariant: isotropic), integrated into p
            q3[k, k] = qc[k] / 3
            q2[k, 3 + k] = q2[3 + k, k] = qc[k] / 2
            q1[3 + k, 3 + k] = qc[k]
            q1[6 + k, 6 + k] = qc[3 + k]
            q1[9 + k, 9 + k] = qc[6 + k]
            q1[12 + k, 12 + k] = qc[9 + k]
        qcl, qdr = qc[12], qc[13]
        q1[CLK, CLK] = qcl
        q3[CLK, CLK] = qdr / 3
        q2[CLK, DRF] = q2[DRF, CLK] = qdr / 2
        q1[DRF, DRF] = qdr
        self._q123 = (q1, q2, q3)
        f0 = np.zeros((N, N))
        f0[P_, V_] = np.eye(3)
        f0[V_, V_] = -2.0 * self._wie_skew
        f0[TH, TH] = -self._wie_skew
        f0[CLK, DRF] = 1.0
        self._f0 = f0
        self._eye = np.eye(N)

    def accumulate(self, dt_s: float, f_enu: tuple[float, float, float]) -> bool:
        """Add one IMU sample; True when a covariance step is due."""
        self._acc_dt += dt_s
        fs = self._f_sum
        fs[0] += f_enu[0] * dt_s
        fs[1] += f_enu[1] * dt_s
        fs[2] += f_enu[2] * dt_s
        return self._acc_dt >= self.period_s - 1e-9

    def inflate_biases(self, accel_sigma_mps2: float, gyro_sigma_radps: float) -> None:
        """Add (sigma)^2 to the accelerometer / gyro bias variances at the next step (PX4 EKF2's
        answer to a bias the innovations contradict: raise the bias uncertainty so the filter
        can learn it; the nav computer calls it on consistently large innovations)."""
        self._bias_infl = (self._bias_infl[0] + accel_sigma_mps2**2,
                           self._bias_infl[1] + gyro_sigma_radps**2)
        self.bias_inflations += 1

    def unmeasured(self, dt_s: float, accel_hold_s: float = 0.0, gyro_hold_s: float = 0.0) -> None:
        """Mark the next ``dt_s`` of accumulated time as propagated on a held input (module
        docstring): ``accel_hold_s`` / ``gyro_hold_s`` = age of the hold at the end of the
        interval (0 = that sensor measured)."""
        if dt_s <= 0.0 or (accel_hold_s <= 0.0 and gyro_hold_s <= 0.0):
            return
        self._extra_va += UNMEASURED_ACCEL_SIGMA_MPS2**2 * accel_hold_s * dt_s
        self._extra_vg += UNMEASURED_GYRO_SIGMA_RADPS**2 * gyro_hold_s * dt_s
        self.unmeasured_s += dt_s

    @property
    def pending_s(self) -> float:
        return self._acc_dt

    def step(self, p: np.ndarray, c_body_to_enu: np.ndarray) -> np.ndarray:
        """P <- Phi P Phi' + Qd over the accumulated time (no-op when nothing accumulated).

        ``p`` may carry constant states after the 17 (the RTK estimator's float ambiguities:
        no dynamics, no process noise): their block is kept and their cross-covariance with the
        17 becomes Phi P_xa."""
        t = self._acc_dt
        if t <= 0.0:
            return p
        fs = self._f_sum
        f = (fs[0] / t, fs[1] / t, fs[2] / t)
        self._acc_dt = 0.0
        self._f_sum = [0.0, 0.0, 0.0]
        fm = self._f0.copy()
        if self.cfg.use_accelerometers:
            fm[V_, TH] = -skew(f)
            fm[V_, BA] = -c_body_to_enu
        fm[TH, BG] = -c_body_to_enu
        ft = fm * t
        phi = self._eye + ft + 0.5 * (ft @ ft)
        q1, q2, q3 = self._q123
        qd = t * q1 + (t * t) * q2 + (t * t * t) * q3
        va, vg = self._extra_va, self._extra_vg
        if va > 0.0 or vg > 0.0:  # the held input's error, as white noise over the period
            self._extra_va = self._extra_vg = 0.0
            for k in range(3):
                qd[3 + k, 3 + k] += va
                qd[k, k] += va * t * t / 3.0
                qd[k, 3 + k] += va * t / 2.0
                qd[3 + k, k] += va * t / 2.0
                qd[6 + k, 6 + k] += vg
        ia, ig = self._bias_infl
        if ia > 0.0 or ig > 0.0:
            self._bias_infl = (0.0, 0.0)
            for k in range(3):
                qd[9 + k, 9 + k] += ia
                qd[12 + k, 12 + k] += ig
        if p.shape[0] > N:  # [[Phi Pxx Phi' + Qd, Phi Pxa], [Pax Phi', Paa]]
            out = p.copy()
            pxx = phi @ p[:N, :N] @ phi.T + qd
            out[:N, :N] = 0.5 * (pxx + pxx.T)
            out[:N, N:] = phi @ p[:N, N:]
            out[N:, :N] = out[:N, N:].T
            return out
        p = phi @ p @ phi.T + qd
        return 0.5 * (p + p.T)
