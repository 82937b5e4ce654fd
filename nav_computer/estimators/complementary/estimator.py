"""``complementary``: the seed's complementary Kalman filter (chapter IV) as an Estimator.

How it runs (the seed's continuous design made discrete, seed V.A):
- Design (``complementary_design``): the Appendix A synthesis model linearised at the current
  geometry (C rows = d range / d position = -line of sight), Rw of eq. 4.7, Rv of eq. 4.9
  (``comp_rv_diag``) or ``comp_rv_default`` * (sigma_i / min sigma)^2 for a non-seed set, gain of
  eq. 4.5-4.6, closed loop A - HC (eq. 4.3) discretised by exact ZOH at the IMU period.  Designs
  are cached by satellite set and redone when the set changes or a line of sight has turned by
  ``comp_redesign_angle_rad`` (seed V.C).  More than ``comp_max_sats`` (6) in view: the 6 of best
  GDOP (greedy backward elimination) are blended, the others recorded as not fused.
- Driving signal: pseudorange errors, the linearisation of seed IV.C: dz_i = rho_i - (|s_i - p| +
  clk) at the *nominal* state.  The nominal x_nom (bias, clock, drift, velocity, position) is the
  model's open loop (A, B2) driven by u = the seed INS's inertial acceleration (eq. 2.34); the
  filter's deviation dx runs eq. 4.3 as dx <- Phi dx + Gamma dz with dz held between epochs, and at
  each epoch dx is folded into x_nom (exact: the model is linear) before the new dz is formed.
  Because x_nom moves with the INS, the held dz is the pseudorange error extrapolated by the INS.
  If no epoch arrives for 1.5 epoch intervals, dz is dropped and the estimate coasts on x_nom.
- Discretisation: eq. 4.3 run at the IMU rate with the pseudorange errors held (exact ZOH) is the
  seed's filter as designed, but sampled at the GNSS epoch interval T its loop is only stable for
  small T: on the seed's geometry the spectral radius of the sampled loop is 0.91 at T = 0.5 s,
  0.998 at T = 1 s and 1.23 at T = 2 s.  So (``comp_discretisation = "auto"``) the ZOH form runs
  when that radius is below ``comp_zoh_max_radius`` (0.95), otherwise the seed's own V.A remedy:
  the discrete Riccati gain of the same model at T (``complementary_design.discrete_gain``),
  applied at each epoch.  "zoh" / "dare" force one form.
- Lever arm: the pseudoranges measure the antenna, so the filter's position and velocity are the
  antenna's (the INS acceleration at the centre of gravity drives them; the lever arm's rotational
  acceleration, |w|^2 l ~ 0.01 m/s^2 at 1.3 m, is left to the bias states).  The solution is
  moved to the centre of gravity: p_cg = p_ant - C l, v_cg = v_ant - C (w x l), C the seed INS's
  attitude (eq. 2.34's matrix), l = ``lever_arm_body_m`` (body FRD), w the gyro rate.
- Reported accuracy: the design's Rw/Rv are tuning values, not physical, so the covariance comes
  from the *fixed-gain* error recursion at epochs, e+ = (Phi_A(T) - S(T) C) e + w - S(T) v with
  S(T) the closed loop's response to a held dz over the interval, fed with physical noise (the
  observation sigmas; u-error and bias-walk PSDs of the config), between epochs the same at the
  elapsed time (the ZOH loop corrects all through the interval), and the open-loop growth
  Phi_A P Phi_A' + Qd while coasting or after a discrete-gain update.  Two of them: the gates'
  and NIS's with each pseudorange's whole sigma, and the output's with its white part only, to
  which the consider covariance of the time-correlated part is added
  (``geometry.consider_position_cov``).  The filter's time constant is under a second, so it
  averages nothing down: with the whole sigma in its recursion as well, the correlated part was
  counted twice (approach, 20 seeds: ANEES 1.88, below its 95 % bound of 2.02).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from archytas.frames import C_MPS, TangentPlane
from nav_computer.estimators.checks import test_ratio
from nav_computer.estimators.complementary import design as cd
from nav_computer.estimators.config import SEED_RW_DIAG, EstimatorConfig
from nav_computer.estimators.geometry import (
    EpochSats,
    best_subset,
    consider_position_cov,
    ranges_los,
)
from nav_computer.estimators.gnss_control import GnssControl
from nav_computer.ins.earth import LocalLevelEarth
from nav_computer.ins.seed_ins import SeedStrapdown, dcm_body_to_enu, inertial_accel_enu
from nav_computer.types import GnssEpoch, ImuSample, InnovationRecord, NavSolution

# (position ENU, clock): the order of the snapshot fix's states (checks.position_consistency)
_POS_CLK = [cd.IDX_POS.start, cd.IDX_POS.start + 1, cd.IDX_POS.start + 2, cd.IDX_CLK]


@dataclass
class _Design:
    prns: tuple[int, ...]
    los: np.ndarray  # (n, 3) at design time
    design: cd.FilterDesign
    dt_s: float
    phi: np.ndarray
    gamma: np.ndarray
    interval_s: float = 1.0
    k_discrete: np.ndarray | None = None  # set when the ZOH loop is not stable at this interval
    zoh_radius: float = 0.0
    zoh_by_dt: dict = field(default_factory=dict)  # step length (0.1 us) -> (phi, gamma)
    held_by_tau: dict = field(default_factory=dict)  # time since the epoch (0.1 ms) -> S(tau)


def open_loop_phi_qd(tau: float, q_bias: float, q_acc: float, q_clk: float, q_drift: float):
    """Closed-form Phi_A(tau) and Qd(tau) of the Appendix A model (A is nilpotent: per axis the
    chain bias -> velocity -> position, and the clock pair).  Both are polynomials in tau,
    Phi = I + tau A + tau^2 A^2 / 2 and Qd = sum_k tau^k Q_k (k = 1..5), whose coefficient
    matrices are built once per noise set (``_open_loop_coefficients``)."""
    a1, a2, qk = _open_loop_coefficients(q_bias, q_acc, q_clk, q_drift)
    phi = _EYE11 + tau * a1 + (tau * tau) * a2
    t = tau
    qd = t * qk[0]
    for k in range(1, 5):
        t *= tau
        qd = qd + t * qk[k]
    return phi, qd


_EYE11 = np.eye(cd.N_STATES)


@lru_cache(maxsize=16)
def _open_loop_coefficients(q_bias: float, q_acc: float, q_clk: float, q_drift: float):
    n = cd.N_STATES
    a1, a2 = np.zeros((n, n)), np.zeros((n, n))
    qk = [np.zeros((n, n)) for _ in range(5)]  # coefficients of tau^1 .. tau^5
    for k in range(3):
        b, v, p = k, 5 + k, 8 + k
        a1[v, b] = 1.0
        a2[p, b] = 0.5
        a1[p, v] = 1.0
        blk = {
            (b, b): [(1, q_bias)], (b, v): [(2, q_bias / 2)], (b, p): [(3, q_bias / 6)],
            (v, v): [(3, q_bias / 3), (1, q_acc)], (v, p): [(4, q_bias / 8), (2, q_acc / 2)],
            (p, p): [(5, q_bias / 20), (3, q_acc / 3)],
        }
        for (i, j), terms in blk.items():
            for power, val in terms:
                qk[power - 1][i, j] = qk[power - 1][j, i] = val
    c, d = cd.IDX_CLK, cd.IDX_DRIFT
    a1[c, d] = 1.0
    qk[0][c, c] = q_clk
    qk[2][c, c] = q_drift / 3
    qk[1][c, d] = qk[1][d, c] = q_drift / 2
    qk[0][d, d] = q_drift
    for m in (a1, a2, *qk):
        m.setflags(write=False)
    return a1, a2, tuple(qk)


class ComplementaryEstimator:
    name = "complementary"

    def __init__(self, config: EstimatorConfig, origin_lat_rad: float, origin_lon_rad: float,
                 origin_alt_m: float) -> None:
        self.cfg = config
        self.tangent = TangentPlane(origin_lat_rad, origin_lon_rad, origin_alt_m)
        self._gravity = LocalLevelEarth(origin_lat_rad, origin_lon_rad, origin_alt_m).gravity_fn()
        self.ins = SeedStrapdown(config.ins_crossover_radps)
        self.control = GnssControl(config, self.tangent)
        self._rw = (config.comp_rw_accel_bias,) * 3 + SEED_RW_DIAG[3:]
        self._x = np.zeros(cd.N_STATES)  # nominal, metre units
        self._dx = np.zeros(cd.N_STATES)
        self._gz: np.ndarray | None = None  # Gamma @ dz, held
        self._active: _Design | None = None
        self._cache: dict[tuple[int, ...], _Design] = {}
        self._initialised = False
        self._t_s: float | None = None
        self._imu_dt_s = 0.005
        self._p = np.eye(cd.N_STATES)  # physical covariance at the last epoch (gates, NIS)
        self._p_out = np.eye(cd.N_STATES)  # the same with the white ranging noise only (output)
        self._p_t_s: float | None = None
        self._last_epoch_fused_t_s: float | None = None
        # design, C, R and R's white part of the last fuse
        self._prev: tuple[_Design, np.ndarray, np.ndarray, np.ndarray] | None = None
        q_acc = config.comp_accel_error_psd_m2ps3 if config.use_accelerometers else 1.0
        self._q = (config.comp_accel_bias_rw_m2ps5, q_acc, C_MPS**2 * config.clock_s1_s,
                   C_MPS**2 * config.clock_s2_per_s)
        self._sats_used: tuple[int, ...] = ()
        self.redesigns = 0
        self.clock_resets = 0
        self._w_body = np.zeros(3)  # the last gyro rate (lever-arm velocity)
        self._consider = np.zeros((3, 3))  # correlated ranging errors (geometry.consider_position_cov)

    def set_config(self, config: EstimatorConfig) -> None:
        """PARAM_SET: the gate and integrity settings from the next epoch; the INS crossover from
        the next sample; design parameters (eq. 4.7 / 4.9 entries, discretisation) by a redesign at
        the next epoch (the running design keeps filtering until then); the reported-accuracy
        noise densities from now."""
        self.cfg = config
        self.ins.crossover_radps = config.ins_crossover_radps
        self.control.set_config(config)
        self._rw = (config.comp_rw_accel_bias,) * 3 + SEED_RW_DIAG[3:]
        q_acc = config.comp_accel_error_psd_m2ps3 if config.use_accelerometers else 1.0
        self._q = (config.comp_accel_bias_rw_m2ps5, q_acc, C_MPS**2 * config.clock_s1_s,
                   C_MPS**2 * config.clock_s2_per_s)
        self._cache.clear()

    # ---------------------------------------------------------------- the node's interface
    # The seed's design models neither IMU gaps nor gyro/accelerometer biases as the EKF does:
    # its covariance comes from its own design (eq. 4.7 / 4.9), not from a strapdown error model.
    def mark_unmeasured(self, dt_s: float, accel_hold_s: float, gyro_hold_s: float) -> None:
        return None

    def unmeasured_s(self) -> float | None:
        return None

    def bias_estimates(self) -> tuple[np.ndarray, np.ndarray] | None:
        return None

    def raise_bias_uncertainty(self, accel_sigma_mps2: float, gyro_sigma_radps: float) -> bool:
        return False

    def last_clock_jump_m(self) -> float:
        return self.control.last_clock_jump_m

    def report_extra(self, start_gps_s: float = 0.0) -> dict:
        return {"clock_resets": self.control.clock_reset_counts()}

    # ---------------------------------------------------------------- predict (IMU rate)
    def predict(self, imu: ImuSample) -> None:
        dt = imu.dt_s
        self._t_s = imu.t_s
        if dt <= 0.0:
            return
        self._imu_dt_s = dt
        g = imu.gyro_body_radps
        self._w_body = np.asarray(g, dtype=float)
        ang = self.ins.update(dt, (float(g[0]), float(g[1]), float(g[2])), imu.incl_roll_rad,
                              imu.incl_pitch_rad, imu.heading_rad)
        x = self._x
        if self.cfg.use_accelerometers:
            a = imu.accel_body_mps2
            grav = self._gravity(x[8], x[9], x[10])
            u = inertial_accel_enu((float(a[0]), float(a[1]), float(a[2])), ang.roll_rad,
                                   ang.pitch_rad, ang.yaw_rad, grav)  # seed eq. 2.34
        else:
            u = (0.0, 0.0, 0.0)
        # nominal: exact ZOH of the model's open loop (A, B2) over dt
        for k in range(3):
            acc = u[k] + x[k]
            v = x[5 + k]
            x[8 + k] = x[8 + k] + v * dt + 0.5 * acc * dt * dt
            x[5 + k] = v + acc * dt
        x[cd.IDX_CLK] += x[cd.IDX_DRIFT] * dt
        if self._gz is not None:
            d = self._active
            hold = 1.5 * self.control.epoch_interval_s
            if self._last_epoch_fused_t_s is None or imu.t_s - self._last_epoch_fused_t_s > hold:
                self._fold()
                self._gz = None
            else:
                if abs(dt - d.dt_s) > 0.05 * d.dt_s:
                    self._rediscretise(d, dt)
                self._dx = d.phi @ self._dx + self._gz  # seed eq. 4.3, ZOH

    def _rediscretise(self, d: _Design, dt: float) -> None:
        """The ZOH of eq. 4.3 for another step length (split steps at GNSS epochs, a lost
        sample); the few lengths seen are kept per design (an expm each)."""
        key = round(dt * 1e7)
        hit = d.zoh_by_dt.get(key)
        if hit is None:
            if len(d.zoh_by_dt) > 32:
                d.zoh_by_dt.clear()
            hit = d.zoh_by_dt[key] = cd.zoh_closed_loop(d.design.a_cl, d.design.h, dt)
        d.phi, d.gamma = hit
        d.dt_s = dt
        if self._gz is not None and hasattr(self, "_dz"):
            self._gz = d.gamma @ self._dz

    def _fold(self) -> None:
        self._x += self._dx
        self._dx[:] = 0.0

    # ---------------------------------------------------------------- fuse (GNSS epochs)
    def fuse_gnss(self, epoch: GnssEpoch) -> list[InnovationRecord]:
        t = epoch.t_s
        if self._t_s is None:
            self._t_s = t
        sats = self.control.sats_of(epoch)
        if not self._initialised:
            fix = self.control.init.offer(t, sats, self.control.clock_reset_announced)
            if fix is not None:
                self._start(fix)
            return []
        self._fold()
        # the integrity stage both filters share (gnss_control), where it applies to this one:
        # a receiver clock jump first (every pseudorange stepped alike), then RAIM
        if self._reset_clock_on_jump(t, sats, self._covariance_at(t)):
            self.clock_resets += 1
        p_now = self._covariance_at(t)
        x = self._x
        sats = self.control.raim(t, sats, x[cd.IDX_POS], x[cd.IDX_CLK])
        rng, los = ranges_los(x[cd.IDX_POS], sats.pos_enu_m)
        dz = sats.pr_m - rng - x[cd.IDX_CLK]  # pseudorange errors (seed IV.C)
        # innovation test against the reported (physical) covariance
        c_all = np.zeros((len(sats.prns), cd.N_STATES))
        c_all[:, cd.IDX_CLK] = 1.0
        c_all[:, cd.IDX_POS] = -los
        s_all = np.einsum("ij,jk,ik->i", c_all, p_now, c_all) + sats.sigma_m**2
        ratios = [test_ratio(float(dz[i]), float(s_all[i]), self.cfg.gate_sigma)
                  for i in range(len(dz))]
        accepted = [i for i, r in enumerate(ratios) if r <= 1.0]
        for i, r in enumerate(ratios):
            if r > 1.0:
                self.control.exclusions.note_rejected(sats.prns[i], t)
        used: list[int] = []
        if len(accepted) >= 4:
            used = sorted(self._choose(sats, los, accepted), key=lambda i: sats.prns[i])
        records = []
        for i, prn in enumerate(sats.prns):
            fused = i in used
            if fused:
                self.control.exclusions.note_fused(prn)
            records.append(InnovationRecord(t, f"pr:G{prn:02d}", float(sats.pr_m[i]),
                                            float(sats.sigma_m[i] ** 2), float(dz[i]),
                                            float(s_all[i]), float(ratios[i]), fused,
                                            ratios[i] > 1.0))
        if not used:
            self._gz = None
            return records
        sub = sats.take(used)
        d = self._design_for(sub, los[used])
        self._active = d
        c_sub = c_all[used]
        r_sub = np.diag(sub.sigma_m**2)
        # the output's recursion takes the white part only: the correlated part is the consider
        # covariance added to the output (below), which a filter this fast does not average down
        white = sub.sigma_m**2 - (0.0 if sub.sigma_corr_m is None else sub.sigma_corr_m**2)
        self._advance_covariance(t, d, c_sub, r_sub, np.diag(np.maximum(white, 0.0)))
        self._dz = dz[used]
        if d.k_discrete is not None:  # seed V.A discrete gain, applied at the epoch
            self._x += d.k_discrete @ self._dz
            self._gz = None
        else:
            self._gz = d.gamma @ self._dz
        self._last_epoch_fused_t_s = t
        self._sats_used = sub.prns
        self._consider = consider_position_cov(los[used], sub.sigma_m, sub.sigma_corr_m)
        self.control.coast.fused(t)
        self.control.consistency.add_epoch(self._epoch_nis(p_now, c_sub, r_sub, dz[used]),
                                           len(used))
        return records

    @staticmethod
    def _epoch_nis(p: np.ndarray, c: np.ndarray, r: np.ndarray, dz: np.ndarray) -> float:
        """The epoch's NIS with the full innovation covariance, dz' (C P C' + R)^-1 dz: all
        pseudoranges are innovated at one prior, so they share its error and the sum of their
        scalar NIS is no chi-square(m) (half-doublet seed 1994: innovations' common mode 3.5 m,
        the prior 80 % of each S, lag-1 autocorrelation -0.44; "NIS high" in 9 of 20 nominal
        runs).  The full form is chi-square(m) for a consistent filter (Bar-Shalom et al. 2001,
        5.4.2) -- the EKF's sequential scalar updates give it by construction."""
        s = c @ p @ c.T + r
        try:
            return float(dz @ np.linalg.solve(s, dz))
        except np.linalg.LinAlgError:
            return float(np.sum(dz * dz / np.diag(s)))

    def _reset_clock_on_jump(self, t: float, sats: EpochSats, p_now: np.ndarray) -> bool:
        """A receiver clock jump (``GnssControl.clock_jump``: the snapshot fix's clock part
        significant alone, at the prior): the clock state moves by it, its covariance restarts
        at twice the fix's clock variance, uncorrelated with the rest (as the EKF does).
        Without it a 1 ms step (300 km on every range) fails every innovation gate: measured on
        the estimator simulator, the filter coasted from then on, 488 m off after 30 s."""
        pos = self._x[cd.IDX_POS]
        rng, _ = ranges_los(pos, sats.pos_enu_m)
        prefit = sats.pr_m - rng - self._x[cd.IDX_CLK]
        # the seed's design reports a covariance from its fixed gains, not one it estimates, so a
        # clock test against it fires on SA-sized common errors too (measured: 2 resets in 60 s
        # of the thesis half-doublet, V95 11.4 -> 13.3 m); a jump is reset only when it would
        # otherwise fail this filter's own innovation gate on most satellites
        _, los = ranges_los(pos, sats.pos_enu_m)
        c = np.zeros((len(sats.prns), cd.N_STATES))
        c[:, cd.IDX_CLK] = 1.0
        c[:, cd.IDX_POS] = -los
        s_all = np.einsum("ij,jk,ik->i", c, p_now, c) + sats.sigma_m**2
        gated = prefit**2 > self.cfg.gate_sigma**2 * s_all
        if 2 * int(gated.sum()) < len(sats.prns):
            return False
        jump = self.control.clock_jump(t, sats, pos, prefit, p_now[np.ix_(_POS_CLK, _POS_CLK)])
        if jump is None:
            return False
        k = cd.IDX_CLK
        self._x[k] += float(jump.dx[3])
        for p in (self._p, self._p_out):
            p[k, :] = 0.0
            p[:, k] = 0.0
            p[k, k] = 2.0 * float(jump.fix_cov[3, 3])
        return True

    def _start(self, fix) -> None:
        x = self._x
        x[:] = 0.0
        x[cd.IDX_POS] = fix.pos_enu_m
        x[cd.IDX_VEL] = fix.vel_enu_mps
        x[cd.IDX_CLK] = fix.clock_m
        x[cd.IDX_DRIFT] = fix.drift_mps
        p = np.zeros((cd.N_STATES, cd.N_STATES))
        p[0:3, 0:3] = np.eye(3) * self.cfg.accel_bias_sigma_mps2**2
        p[5:8, 5:8] = fix.vel_cov  # differenced fixes (TwoEpochInit)
        blk = [8, 9, 10, cd.IDX_CLK]
        p[np.ix_(blk, blk)] = fix.pos_clock_cov
        p[cd.IDX_DRIFT, cd.IDX_DRIFT] = fix.drift_var
        self._p = p
        self._p_out = p.copy()
        self._p_t_s = fix.t_s
        self._prev = None
        self._initialised = True
        self._last_epoch_fused_t_s = fix.t_s
        self.control.coast.fused(fix.t_s)

    def _choose(self, sats: EpochSats, los: np.ndarray, accepted: list[int]) -> list[int]:
        k = self.cfg.comp_max_sats
        if len(accepted) <= k:
            return accepted
        act = self._active
        if act is not None:
            prn_idx = {sats.prns[i]: i for i in accepted}
            if all(p in prn_idx for p in act.prns):
                return [prn_idx[p] for p in act.prns]
        sub = best_subset(los[accepted], k)
        return [accepted[j] for j in sub]

    def _design_for(self, sub: EpochSats, los: np.ndarray) -> _Design:
        interval = round(self.control.epoch_interval_s, 3)
        key = (sub.prns, interval)  # callers pass the subset sorted by PRN
        d = self._cache.get(key)
        los_sorted = los
        if d is not None:
            cosang = np.einsum("ij,ij->i", d.los, los_sorted)
            if np.min(cosang) < math.cos(self.cfg.comp_redesign_angle_rad):
                d = None
        if d is None:
            d = self._new_design(key, los_sorted, sub.sigma_m)
            self._cache[key] = d
        return d

    def _new_design(self, key, los_sorted: np.ndarray, sigma_sorted: np.ndarray) -> _Design:
        rv = self.cfg.comp_rv_diag
        if rv is None or len(rv) != len(key):
            rv = self.cfg.comp_rv_default * (sigma_sorted / np.min(sigma_sorted)) ** 2
        design = cd.design_filter(-los_sorted, self._rw, rv)  # C rows: d range / d position
        phi, gamma = cd.zoh_closed_loop(design.a_cl, design.h, self._imu_dt_s)
        self.redesigns += 1
        prns, interval = key
        d = _Design(prns, los_sorted, design, self._imu_dt_s, phi, gamma, interval)
        mode = self.cfg.comp_discretisation
        if mode != "zoh":
            k, rho = cd.discrete_gain(design, interval)
            d.zoh_radius = rho
            if mode == "dare" or rho > self.cfg.comp_zoh_max_radius:
                d.k_discrete = k
        return d

    # ---------------------------------------------------------------- reported covariance
    def _advance_covariance(self, t: float, d: _Design, c: np.ndarray, r: np.ndarray,
                            r_white: np.ndarray) -> None:
        """P at epoch t from P at the previous epoch: fixed-gain recursion (module doc), for the
        gates' covariance (R) and the output's (R's white part)."""
        self._p = self._advanced(t, d, c, r, out=False)
        self._p_out = self._advanced(t, d, c, r_white, out=True)
        self._p_t_s = t
        self._prev = (d, c, r, r_white)

    def _advanced(self, t: float, d: _Design, c: np.ndarray, r: np.ndarray,
                  out: bool) -> np.ndarray:
        p0 = self._p_out if out else self._p
        if d.k_discrete is not None:
            p_prior = self._covariance_at(t, out)
            ikc = np.eye(cd.N_STATES) - d.k_discrete @ c
            return ikc @ p_prior @ ikc.T + d.k_discrete @ r @ d.k_discrete.T
        if self._prev is None or self._p_t_s is None or self._prev[0].k_discrete is not None:
            return self._covariance_at(t, out)
        return self._held_dz_covariance(p0, max(t - self._p_t_s, 1e-6), self._prev, out)

    def _covariance_at(self, t: float, out: bool = False) -> np.ndarray:
        """P at t after the last epoch (``out``: the output's, else the gates').  ZOH form while
        the held dz still acts (1.5 epoch intervals): the same fixed-gain recursion as at the
        next epoch, at the elapsed time (the loop corrects all through the interval; at tau = T
        it is the next epoch's prior).  Otherwise (discrete gain: the correction was applied at
        the epoch; coasting) the open loop, which is then exact."""
        p0 = self._p_out if out else self._p
        tau = 0.0 if self._p_t_s is None else max(t - self._p_t_s, 0.0)
        if tau == 0.0:
            return p0
        prev = self._prev
        if self._gz is None or prev is None or prev[0].k_discrete is not None:
            phi, qd = open_loop_phi_qd(tau, *self._q)
            return phi @ p0 @ phi.T + qd
        return self._held_dz_covariance(p0, tau, prev, out)

    def _held_dz_covariance(self, p0: np.ndarray, tau: float, prev, out: bool) -> np.ndarray:
        """The fixed-gain recursion over tau on the dz held since the epoch of ``prev`` (design,
        C, R, R's white part): (Phi_A - S C) P (Phi_A - S C)' + Qd + S R S', S = S(tau) up to
        the hold limit (1.5 epoch intervals), then carried by the open loop."""
        d, c = prev[0], prev[1]
        r = prev[3] if out else prev[2]
        phi, qd = open_loop_phi_qd(tau, *self._q)
        hold = 1.5 * self.control.epoch_interval_s
        s = self._held_response(d, min(tau, hold))
        if tau > hold:  # the correction stopped at the hold limit, then open loop
            s = open_loop_phi_qd(tau - hold, *self._q)[0] @ s
        m = phi - s @ c
        return m @ p0 @ m.T + qd + s @ r @ s.T

    @staticmethod
    def _held_response(d: _Design, tau: float) -> np.ndarray:
        """S(tau): the closed loop's state after tau on a held unit dz (eq. 4.3's ZOH Gamma),
        cached per design at 0.1 ms (the output times repeat from one interval to the next)."""
        key = round(tau * 1e4)
        hit = d.held_by_tau.get(key)
        if hit is None:
            if len(d.held_by_tau) > 1024:
                d.held_by_tau.clear()
            hit = d.held_by_tau[key] = cd.zoh_closed_loop(d.design.a_cl, d.design.h, tau)[1]
        return hit

    # ---------------------------------------------------------------- output
    def solution(self) -> NavSolution:
        t = self._t_s if self._t_s is not None else 0.0
        xe = self._x + self._dx
        ang = self.ins.angles
        p = self._covariance_at(t, out=True) * self.control.consistency.covariance_scale()
        flags = self.control.flags(t, self._initialised)
        c = np.array(dcm_body_to_enu(ang.roll_rad, ang.pitch_rad, ang.yaw_rad))
        lever = np.asarray(self.cfg.lever_arm_body_m, dtype=float)
        pos_cg = xe[cd.IDX_POS] - c @ lever  # antenna -> centre of gravity (module doc)
        vel_cg = xe[cd.IDX_VEL] - c @ np.cross(self._w_body, lever)
        return NavSolution(
            t_s=t,
            pos_ecef_m=self.tangent.pos_ecef(pos_cg),
            vel_ecef_mps=self.tangent.vec_ecef(vel_cg),
            roll_rad=ang.roll_rad,
            pitch_rad=ang.pitch_rad,
            yaw_rad=ang.yaw_rad,
            pos_cov_enu_m2=p[8:11, 8:11] + self._consider,
            vel_cov_enu_m2ps2=p[5:8, 5:8].copy(),
            pos_vel_cov_enu_m2ps=p[8:11, 5:8].copy(),
            clock_bias_m=float(xe[cd.IDX_CLK]),
            clock_drift_mps=float(xe[cd.IDX_DRIFT]),
            flags=frozenset(flags),
            sats_used=self._sats_used if "coasting" not in flags else (),
            sats_excluded=self.control.exclusions.excluded(t),
        )


__all__ = ["ComplementaryEstimator", "open_loop_phi_qd"]
