"""``ekf``: the seed's future work V.A-V.C done -- a discrete, extended (re-linearised at every
step), tightly coupled error-state Kalman filter on the DGPS-corrected pseudoranges of every
satellite in view, with position, velocity, attitude error, accelerometer and gyro biases and
receiver clock bias and drift (17 error states, ``ekf_predict``).

Per IMU sample (``predict``): bias-corrected rates and specific force drive the quaternion
strapdown (``nav_computer.ins.quaternion``); the covariance is propagated every
``ekf_cov_period_s`` (20 ms default) with the period's mean specific force.
Per epoch (``fuse_gnss``): the pending covariance step is flushed, RAIM FDE runs on the prefit
residuals (``checks``), then one gated scalar Joseph update per satellite (``ekf_fuse``), each
filling one InnovationRecord; the error state is injected into the nominal and reset.
Start: attitude from the inclinometers and heading at the first IMU sample (tilt 0.02 rad,
yaw 0.1 rad 1-sigma); position, velocity, clock from two snapshot fixes (``gnss_control``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from archytas.frames import TangentPlane
from nav_computer.estimators.checks import PositionConsistency
from nav_computer.estimators.config import EstimatorConfig
from nav_computer.estimators.ekf.fuse import (
    doppler_records,
    pseudorange_jacobian,
    scalar_update,
    velocity_innovation,
    velocity_update,
)
from nav_computer.estimators.ekf.predict import BA, BG, CLK, DRF, P_, TH, V_, CovariancePredictor, N
from nav_computer.estimators.geometry import (
    consider_position_cov,
    doppler_velocity,
    ranges_los,
)
from nav_computer.estimators.gnss_control import (
    INS_ERROR_MAX_ACCEL_MPS2,
    DopplerCheck,
    GnssControl,
    PositionCheck,
)
from nav_computer.ins.earth import LocalLevelEarth
from nav_computer.ins.quaternion import (
    QuaternionStrapdown,
    quat_from_euler_ned,
    quat_from_rotvec,
    quat_mul,
    quat_normalise,
)
from nav_computer.types import GnssEpoch, ImuSample, InnovationRecord, NavSolution

_B4 = [0, 1, 2, CLK]
# caps of the INS-error covariance inflation (``EkfEstimator._inflate_ins``): 1-sigma added
INS_INFLATE_ACCEL_MPS2 = INS_ERROR_MAX_ACCEL_MPS2  # the INS-error judgement's bound
INS_INFLATE_TILT_RAD = 0.05
INS_INFLATE_GYRO_RADPS = 0.02  # position (ENU) and clock: the snapshot fix's states


@dataclass(frozen=True)
class _Prior:
    """The nominal state at an epoch, before its fusion."""

    c_body_to_enu: np.ndarray
    pos_enu_m: np.ndarray  # the IMU's (centre of gravity)
    ant_enu_m: np.ndarray  # the antenna's: + C l
    v_ant_enu_mps: np.ndarray  # the antenna's velocity: v + C (w x l)


def _floats3(v) -> list[float]:
    """A 3-vector as Python floats (``ndarray.tolist`` is one call, indexing is three)."""
    return v.tolist() if type(v) is np.ndarray else [float(v[0]), float(v[1]), float(v[2])]


class EkfEstimator:
    name = "ekf"

    def __init__(self, config: EstimatorConfig, origin_lat_rad: float, origin_lon_rad: float,
                 origin_alt_m: float) -> None:
        self.cfg = config
        self.tangent = TangentPlane(origin_lat_rad, origin_lon_rad, origin_alt_m)
        earth = LocalLevelEarth(origin_lat_rad, origin_lon_rad, origin_alt_m)
        self.ins = QuaternionStrapdown(earth)
        self.cov = CovariancePredictor(config, earth.omega_ie_enu_radps)
        self.control = GnssControl(config, self.tangent)
        self.lever_body_m = np.array(config.lever_arm_body_m, dtype=float)
        self.ba = [0.0, 0.0, 0.0]
        self.bg = [0.0, 0.0, 0.0]
        self.clock_m = 0.0
        self.drift_mps = 0.0
        self.p = np.zeros((N, N))
        self._aligned = False
        self._initialised = False
        self._t_s: float | None = None
        self._sats_used: tuple[int, ...] = ()
        # correlated ranging errors (geometry.consider_position_cov)
        self._consider = np.zeros((3, 3))
        self._w_body = (0.0, 0.0, 0.0)  # the last bias-corrected angular rate (lever-arm velocity)

    def set_config(self, config: EstimatorConfig) -> None:
        """PARAM_SET: gate, noise densities, integrity settings, lever arm from the next step on
        (the state and covariance are kept)."""
        self.cfg = config
        self.cov.set_config(config)
        self.control.set_config(config)
        self.lever_body_m = np.array(config.lever_arm_body_m, dtype=float)

    # ---------------------------------------------------------------- the node's interface
    def mark_unmeasured(self, dt_s: float, accel_hold_s: float, gyro_hold_s: float) -> None:
        self.cov.unmeasured(dt_s, accel_hold_s, gyro_hold_s)

    def unmeasured_s(self) -> float | None:
        return self.cov.unmeasured_s

    def bias_estimates(self) -> tuple[np.ndarray, np.ndarray] | None:
        return np.array(self.ba, dtype=float), np.array(self.bg, dtype=float)

    def raise_bias_uncertainty(self, accel_sigma_mps2: float, gyro_sigma_radps: float) -> bool:
        """The bias watch's request (bias_watch.py), refused while the Doppler fix agrees with
        the INS velocity: an IMU error that drives the range innovations past the watch's
        ratio moves the INS velocity by more than the Doppler's 0.05 m/s first, so with the
        velocity confirmed the disagreement is the ranges' (a GNSS fault) -- raising the bias
        uncertainty then lets the filter learn the GNSS error into the biases (run G: at the
        iono storm's onset, accelerometer biases of 0.3-0.95 m/s^2 and a z gyro bias of
        0.0145 rad/s learned, 30-100 x the tactical IMU's 1 mg / 1 deg/h).  Refused too while
        RAIM's residual test of the latest epoch fails unresolved: that test is the ranges'
        own consistency (Brown 1992), blind to the INS -- an IMU error moves the prior, which a
        consistent set of ranges explains as one position and clock offset."""
        ctl = self.control
        if self._t_s is not None and ctl.doppler_confirms_ins(self._t_s):
            return False
        if ctl.last_raim is not None and not ctl.last_raim.passed:
            return False
        self.cov.inflate_biases(accel_sigma_mps2, gyro_sigma_radps)
        return True

    def last_clock_jump_m(self) -> float:
        return self.control.last_clock_jump_m

    def report_extra(self, start_gps_s: float = 0.0) -> dict:
        return {"clock_resets": self.control.clock_reset_counts()}

    # ---------------------------------------------------------------- predict
    def predict(self, imu: ImuSample) -> None:
        self._t_s = imu.t_s
        if not self._aligned:
            self.ins.q = quat_from_euler_ned(imu.incl_roll_rad, imu.incl_pitch_rad, imu.heading_rad)
            self._aligned = True
        dt = imu.dt_s
        if dt <= 0.0:
            return
        ba, bg = self.ba, self.bg
        gx, gy, gz = _floats3(imu.gyro_body_radps)
        w = (gx - bg[0], gy - bg[1], gz - bg[2])
        self._w_body = w
        if self.cfg.use_accelerometers:
            ax, ay, az = _floats3(imu.accel_body_mps2)
            f = (ax - ba[0], ay - ba[1], az - ba[2])
            self.ins.step(dt, w, f)
        else:  # GNSS-only: constant velocity between epochs (the seed's "without accelerometers")
            self.ins.step_constant_velocity(dt, w)
        self.clock_m += self.drift_mps * dt
        if self._initialised and self.cov.accumulate(dt, self.ins.f_enu_mps2):
            self.p = self.cov.step(self.p, np.array(self.ins.dcm()))

    # ---------------------------------------------------------------- fuse
    def fuse_gnss(self, epoch: GnssEpoch) -> list[InnovationRecord]:
        t = epoch.t_s
        if self._t_s is None:
            self._t_s = t
        ctl = self.control
        sats = ctl.sats_of(epoch)
        if not self._initialised:
            fix = ctl.init.offer(t, sats, ctl.clock_reset_announced)
            if fix is not None:
                self._start(fix)
            return []
        self.p = self.cov.step(self.p, np.array(self.ins.dcm()))  # flush to the epoch
        c = np.array(self.ins.dcm())
        pos = np.array(self.ins.pos_enu_m)
        prior = _Prior(c, pos, pos + c @ self.lever_body_m,
                       np.array(self.ins.vel_enu_mps) + c @ np.cross(np.array(self._w_body),
                                                                     self.lever_body_m))
        dchk, pchk = self._integrity(t, sats, prior)
        pc = pchk.consistency
        if not pchk.fuse and pc is not None and ctl.reset_due(t):
            return self._reset_epoch(t, pchk, pc, dchk, prior)
        return self._update(t, pchk, dchk, prior)

    def _integrity(self, t: float, sats, prior: _Prior) -> tuple[DopplerCheck, PositionCheck]:
        """The epoch's integrity at the prior (gnss_control docstring), in order: clock jump,
        Doppler velocity vs the INS, RAIM, GNSS position vs the INS."""
        ctl = self.control
        ant = prior.ant_enu_m
        jump = ctl.clock_jump(t, sats, ant, self._prefit(ant, sats), self.p[np.ix_(_B4, _B4)])
        if jump is not None:
            self._reset_clock(float(jump.dx[3]), float(jump.fix_cov[3, 3]))
        # an INS error (growing velocity disagreement) raises the velocity / position / bias
        # uncertainty before anything else, so that neither RAIM nor the position test blames
        # the satellites for it
        dchk = ctl.doppler(t, sats, ant, prior.v_ant_enu_mps, self.p[V_, V_])
        if dchk.ins_error and dchk.innovation_mps is not None:  # ins_error implies a fix
            self._inflate_ins(dchk.innovation_mps, ctl.epoch_interval_s)
        sats = ctl.raim(t, sats, ant, self.clock_m)
        pchk = ctl.check_position(t, sats, ant, self._prefit(ant, sats),
                                  self.p[np.ix_(_B4, _B4)])
        if pchk.fuse and ctl.pos_inflate_m is not None:
            d = ctl.pos_inflate_m
            self.p[P_, P_] += np.eye(3) * float(d @ d)
        return dchk, pchk

    def _reset_epoch(self, t: float, pchk: PositionCheck, pc: PositionConsistency,
                     dchk: DopplerCheck, prior: _Prior) -> list[InnovationRecord]:
        """GNSS and INS disagreed for the reset timeout: the state to GNSS, nothing fused."""
        ctl = self.control
        sats, residual = pchk.sats, pchk.prefit_m
        dop_rec = self._doppler_unfused(t, dchk.fix, prior.v_ant_enu_mps, rejected=False)
        self._reset_to_gnss(pc, doppler_velocity(sats, prior.ant_enu_m))
        ctl.note_gnss_reset(t)
        ctl.coast.fused(t)
        self._sats_used = tuple(sats.prns)
        return dop_rec + [InnovationRecord(t, f"pr:G{prn:02d}", float(sats.pr_m[i]),
                                           float(sats.sigma_m[i] ** 2), float(residual[i]),
                                           0.0, 0.0, False, False)
                          for i, prn in enumerate(sats.prns)]

    def _update(self, t: float, pchk: PositionCheck, dchk: DopplerCheck,
                prior: _Prior) -> list[InnovationRecord]:
        """The Doppler velocity update, then one gated scalar update per pseudorange."""
        ctl = self.control
        sats, residual, pc, fuse = pchk.sats, pchk.prefit_m, pchk.consistency, pchk.fuse
        dop, dv = dchk.fix, dchk.innovation_mps
        # RAIM detected but could not isolate (noise on many satellites): de-weight the epoch by
        # its a-posteriori variance factor (the ranges are that much noisier than modelled)
        raim = ctl.last_raim
        r_scale = pc.variance_factor if (pc is not None and raim is not None
                                         and not raim.passed) else 1.0
        p = self.p
        n = p.shape[0]  # 17, or more with the RTK estimator's ambiguities
        dx = np.zeros(n)
        records: list[InnovationRecord] = []
        used: list[int] = []
        rejected: list[int] = []
        nis_sum = 0.0
        if fuse and dv is not None and dop is not None:  # dv implies dop
            p, dx, nu3, s3 = velocity_update(p, dx, dv, dop.cov)
            ctl.doppler_fused += 1
            records += doppler_records(t, dop.vel_enu_mps, dop.cov, nu3, s3,
                                       self.cfg.gate_sigma, True, False)
        else:  # not consistent with the prior (dv None), or the epoch is not fused
            records += self._doppler_unfused(t, dop, prior.v_ant_enu_mps, rejected=True)
        code_var = self._code_variance(sats)
        for i, prn in enumerate(sats.prns):
            h = pseudorange_jacobian(prior.pos_enu_m, prior.c_body_to_enu, self.lever_body_m,
                                     sats.pos_enu_m[i], n)
            r = float(code_var[i]) * r_scale
            p, dx, nu, s, ratio, fused = scalar_update(p, dx, h, float(residual[i]), r,
                                                       self.cfg.gate_sigma, fuse=fuse)
            if fused:
                used.append(prn)
                ctl.exclusions.note_fused(prn)
                nis_sum += nu * nu / s
            elif fuse:
                rejected.append(prn)
            records.append(InnovationRecord(t, f"pr:G{prn:02d}", float(sats.pr_m[i]), r, nu, s,
                                            ratio, fused, not fused))
        # single-fault hypothesis: only a lone rejection blames its satellite
        if len(rejected) == 1:
            ctl.exclusions.note_rejected(rejected[0], t)
        self.p = p
        if len(used) >= 1:
            self._inject(dx)
            ctl.coast.fused(t)
            ctl.consistency.add_epoch(nis_sum, len(used))
        self._sats_used = tuple(used)
        if used:
            k = [i for i, prn in enumerate(sats.prns) if prn in set(used)]
            _, los = ranges_los(prior.ant_enu_m, sats.pos_enu_m[k])
            sc = None if sats.sigma_corr_m is None else sats.sigma_corr_m[k]
            self._consider = consider_position_cov(los, sats.sigma_m[k], sc)
        return records

    def _code_variance(self, sats) -> np.ndarray:
        """R of each pseudorange: its modelled 1-sigma squared (the time-correlated part is
        carried by the consider covariance of the output, ``geometry.consider_position_cov``)."""
        return sats.sigma_m**2

    def _doppler_unfused(self, t: float, dop, v_ant: np.ndarray,
                         rejected: bool) -> list[InnovationRecord]:
        """The records of a Doppler fix that is not fused (none without a fix)."""
        if dop is None:
            return []
        nu3, s3 = velocity_innovation(self.p, np.zeros(self.p.shape[0]), dop.vel_enu_mps - v_ant,
                                      dop.cov)
        return doppler_records(t, dop.vel_enu_mps, dop.cov, nu3, s3, self.cfg.gate_sigma,
                               False, rejected)

    def _prefit(self, ant: np.ndarray, sats) -> np.ndarray:
        """z - h(x_nominal) of every satellite (pseudorange minus range minus clock)."""
        rng, _ = ranges_los(ant, sats.pos_enu_m)
        return sats.pr_m - rng - self.clock_m

    def _inflate_ins(self, dv_mps: np.ndarray, interval_s: float) -> None:
        """The INS velocity disagrees with Doppler by ``dv`` and the disagreement grows: an IMU
        error the bias states were too sure to learn.  Add to the variances what could have made
        it within one epoch interval T (PX4 EKF2's covariance inflation / bias uncertainty raise):
        velocity |dv|^2, position (|dv| T)^2, accelerometer bias (|dv| / T)^2, tilt
        (|dv| / (g T))^2 and gyro bias (tilt / T)^2, the last two capped (INS_INFLATE_*)."""
        t = max(interval_s, 0.2)
        a = float(np.linalg.norm(dv_mps))
        tilt = min(a / (9.81 * t), INS_INFLATE_TILT_RAD)
        add = ((V_, 3, a * a), (P_, 3, (a * t) ** 2),
               (BA, 3, min(a / t, INS_INFLATE_ACCEL_MPS2) ** 2),
               (TH, 2, tilt * tilt),  # roll and pitch: the tilt gravity acts through
               (BG, 3, min(tilt / t, INS_INFLATE_GYRO_RADPS) ** 2))
        p = self.p
        for block, n, var in add:
            for i in range(block.start, block.start + n):
                p[i, i] += var

    def _reset_clock(self, jump_m: float, fix_var_m2: float) -> None:
        """A receiver clock jump: the clock state moves by the snapshot fix's clock part, its
        covariance restarts at twice the fix's clock variance (the epoch is fused next with the
        same data) and uncorrelated with the rest (PX4 EKF2's state-reset habit)."""
        self.clock_m += jump_m
        self.p[CLK, :] = 0.0
        self.p[:, CLK] = 0.0
        self.p[CLK, CLK] = 2.0 * fix_var_m2

    def _reset_to_gnss(self, pc, vel=None) -> None:
        """GNSS and INS disagreed for gnss_reset_after_s: position and clock to the snapshot fix
        (its covariance, scaled by the a-posteriori variance factor), velocity to the Doppler fix
        when there is one (else its uncertainty back to the initial one), cross-covariances of
        both cleared (PX4 EKF2's reset to GPS position and velocity)."""
        e, n, u = self.ins.pos_enu_m
        self.ins.pos_enu_m = (e + float(pc.dx[0]), n + float(pc.dx[1]), u + float(pc.dx[2]))
        self.clock_m += float(pc.dx[3])
        p = self.p
        for idx in (_B4, list(range(V_.start, V_.stop))):
            p[idx, :] = 0.0
            p[:, idx] = 0.0
        p[np.ix_(_B4, _B4)] = pc.fix_cov
        if vel is not None:
            ve, vn, vu = (float(v) for v in vel[0])
            self.ins.vel_enu_mps = (ve, vn, vu)
            p[V_, V_] = vel[1] + np.eye(3) * 0.05  # + the lever arm's rotation rate, ~0.2 m/s
        else:
            p[V_, V_] = np.eye(3) * self.cfg.init_vel_sigma_mps**2

    def _inject(self, dx: np.ndarray) -> None:
        """Error-state reset (reset Jacobian ~ I for small dtheta)."""
        e, n, u = self.ins.pos_enu_m
        self.ins.pos_enu_m = (e + dx[0], n + dx[1], u + dx[2])
        ve, vn, vu = self.ins.vel_enu_mps
        self.ins.vel_enu_mps = (ve + dx[3], vn + dx[4], vu + dx[5])
        self.ins.q = quat_normalise(quat_mul(quat_from_rotvec(dx[6], dx[7], dx[8]), self.ins.q))
        self.ba = [self.ba[k] + dx[9 + k] for k in range(3)]
        self.bg = [self.bg[k] + dx[12 + k] for k in range(3)]
        self.clock_m += dx[CLK]
        self.drift_mps += dx[DRF]

    def _start(self, fix) -> None:
        cfg = self.cfg
        c = np.array(self.ins.dcm())
        self.ins.pos_enu_m = tuple(fix.pos_enu_m - c @ self.lever_body_m)
        self.ins.vel_enu_mps = tuple(fix.vel_enu_mps)
        self.clock_m, self.drift_mps = fix.clock_m, fix.drift_mps
        p = np.zeros((N, N))
        blk = [0, 1, 2, CLK]
        p[np.ix_(blk, blk)] = fix.pos_clock_cov
        # the differenced fixes' covariance, never tighter than the configured initial sigma
        p[V_, V_] = fix.vel_cov + np.eye(3) * max(
            0.0, cfg.init_vel_sigma_mps**2 - float(np.min(np.linalg.eigvalsh(fix.vel_cov))))
        p[TH, TH] = np.diag([cfg.init_tilt_sigma_rad**2] * 2 + [cfg.init_yaw_sigma_rad**2])
        p[BA, BA] = np.eye(3) * cfg.accel_bias_sigma_mps2**2
        p[BG, BG] = np.eye(3) * cfg.gyro_bias_sigma_radps**2
        p[DRF, DRF] = max(fix.drift_var, cfg.init_clock_drift_sigma_mps**2)
        self.p = p
        self._initialised = True
        self.control.coast.fused(fix.t_s)

    # ---------------------------------------------------------------- output
    def solution(self) -> NavSolution:
        t = self._t_s if self._t_s is not None else 0.0
        roll, pitch, yaw = self.ins.euler_ned()
        scale = self.control.consistency.covariance_scale()
        p = self.p
        tau = self.cov.pending_s  # covariance not yet propagated: bound the growth
        pp = p[P_, P_] + tau * (p[P_, V_] + p[V_, P_]) + tau * tau * p[V_, V_]
        flags = self.control.flags(t, self._initialised)
        if not self._initialised:
            big = np.eye(3) * 1e10
            pp, pv = big, big
        else:
            pv = p[V_, V_]
        return NavSolution(
            t_s=t,
            pos_ecef_m=self.tangent.pos_ecef(np.array(self.ins.pos_enu_m)),
            vel_ecef_mps=self.tangent.vec_ecef(np.array(self.ins.vel_enu_mps)),
            roll_rad=roll,
            pitch_rad=pitch,
            yaw_rad=yaw,
            pos_cov_enu_m2=pp * scale + (self._consider if self._initialised else 0.0),
            vel_cov_enu_m2ps2=pv * scale,
            clock_bias_m=self.clock_m,
            clock_drift_mps=self.drift_mps,
            flags=frozenset(flags),
            sats_used=self._sats_used if "coasting" not in flags else (),
            sats_excluded=self.control.exclusions.excluded(t),
            pos_vel_cov_enu_m2ps=(p[P_, V_] + tau * p[V_, V_]) * scale
            if self._initialised
            else None,
        )
