"""GNSS control shared by the estimators (PX4 EKF2's per-sensor control: start / continue / stop):
initialisation from two snapshot fixes, satellite exclusion, RAIM FDE, coasting and the flags
each NavSolution carries.

Epoch integrity at the prior (``assess``, used by the EKF; see ``checks`` for the tests):

1. receiver clock jump: the snapshot fix's clock part significant (> gate sigma, > clock_jump_min_m)
   -> the estimator resets its clock state to it (flag ``clock_reset`` for flag_hold_s);
   a u-blox steering its clock by whole milliseconds moves every pseudorange by 300 km alike,
   which must never exclude a satellite; a jump the receiver announces (RXM-RAWX clkReset) is
   reset without the flag (expected, not a fault), as is one at a standalone <-> DGPS change;
2. RAIM residual FDE (one exclusion per epoch);
3. position consistency: snapshot fix vs prior; failing with self-consistent ranges -> solution
   separation names one bad satellite (excluded) or the epoch is ``gnss_inconsistent``: not
   fused, no satellite blamed; after gnss_reset_after_s of that, reset to the GNSS fix
   (flag ``gnss_reset`` for flag_hold_s).  A fault on many satellites at once (multipath burst)
   is gated per satellite and blames none: a gate rejection counts toward a satellite's
   exclusion only when it is the only one of its epoch (single-fault hypothesis)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from dataclasses import replace as dc_replace

import numpy as np

from archytas.frames import TangentPlane
from nav_computer.estimators.checks import (
    CoastMonitor,
    ConsistencyMonitor,
    ExclusionList,
    PositionConsistency,
    RaimResult,
    TrendMonitor,
    chi2_threshold,
    position_consistency,
    raim_fde,
    solution_separation,
)
from nav_computer.estimators.config import EstimatorConfig
from nav_computer.estimators.geometry import (
    DopplerFix,
    EpochSats,
    design_matrix,
    doppler_fix,
    epoch_sats,
    ranges_los,
    snapshot_fix,
)
from nav_computer.types import GnssEpoch

# the Doppler fix is used only when its range rates agree to within this a-posteriori variance
# factor (SA's dither moves each range rate differently by ~0.1-0.5 m/s: measured factors >> 3)
DOPPLER_MAX_VARIANCE_FACTOR = 3.0
# ... judged on the epoch's own factor and on the factor pooled over the last epochs (sum of the
# weighted residual sums over the sum of their degrees of freedom): one epoch has 4-5 degrees of
# freedom, so under SA (true factor ~28: 0.5 m/s of dither at 0.1 m/s modelled) one epoch in 50
# passes the gate by chance -- and was fused as a velocity known to 0.17 m/s that was 1-2 m/s off
# (measured: half-doublet, thesis-1994, seeds 2002/2006/2007/2011, EKF NEES 8-19).  Ten epochs
# pool ~40: a factor >= 9 pooling under 3 has probability ~1e-4 (chi-square(40) <= 13.3).  The
# fix's covariance is scaled by the larger of the two factors.
DOPPLER_POOL_EPOCHS = 10
# the largest INS error growth the INS-error judgement accepts (``GnssControl.doppler``), as an
# acceleration error: what the covariance inflation can represent (its accelerometer-bias cap,
# ekf.estimator.INS_INFLATE_ACCEL_MPS2 = this; a tilt capped at 0.05 rad adds g x 0.05 = 0.5).
# 1 m/s^2 is twice the catalogue's 0.5 m/s^2 accelerometer bias step (~50 sigma of the tactical
# bias model) and 10 x what a 0.01 rad/s gyro step tilts in 1 s; a velocity disagreement that
# grows faster than that in one epoch is not an IMU the filter can follow but a GNSS velocity
# error (SA's dither at its onset: 8 m/s in one epoch, measured run G t = 45 s)
INS_ERROR_MAX_ACCEL_MPS2 = 1.0


@dataclass(frozen=True)
class InitialFix:
    t_s: float
    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray
    clock_m: float
    drift_mps: float
    pos_clock_cov: np.ndarray  # (4, 4) of the second fix
    vel_cov: np.ndarray  # (3, 3) of the velocity (the two fixes' covariances over dt^2)
    drift_var: float  # of the drift, likewise


# no receiver oscillator drifts faster: 10 ppm (a poor crystal; a TCXO is 0.5 ppm, 150 m/s),
# while a 1 ms clock jump between two fixes 1 s apart reads 300 km/s
MAX_INIT_DRIFT_MPS = 3000.0


class TwoEpochInit:
    """Start: a snapshot fix at two epochs gives position, velocity, clock and drift.

    The velocity and drift are differences of two fixes whose errors are taken as independent
    (code noise, and the white part of the corrections' errors, dominate over one epoch), so
    their covariance is (P_0 + P_1) / dt^2 per axis and with its correlations: the vertical's
    is about VDOP^2 / HDOP^2 times the horizontal's, which a single east variance for all
    three axes understated 3.5 times (measured: half-doublet, thesis-1994, seed 1994, a
    vertical velocity 11.4 m/s off at 1.75 m/s sigma, after which every epoch was rejected).

    A receiver clock jump between the two fixes (announced by clkReset, or a clock difference
    no oscillator drifts: above ``MAX_INIT_DRIFT_MPS``) would start the drift at 300 km/s for a
    1 ms jump; the pair is refused and the start begins again from the second fix (measured:
    approach seed 21, the receiver's ms jump 2 s into the run, between the two fixes: every one
    of the run's 258 epochs then reset the clock state)."""

    def __init__(self, min_sats: int) -> None:
        self.min_sats = min_sats
        self._first: tuple[float, np.ndarray, float, np.ndarray] | None = None
        self.refused_clock_jumps = 0

    def offer(self, t_s: float, sats: EpochSats, clock_reset: bool = False) -> InitialFix | None:
        """``clock_reset``: the receiver announced a clock jump at this epoch (clkReset)."""
        if len(sats.prns) < max(4, self.min_sats):
            return None
        fix = snapshot_fix(sats)
        if self._first is None or t_s - self._first[0] < 0.05 or t_s - self._first[0] > 5.0:
            self._first = (t_s, fix.pos_enu_m, fix.clock_m, fix.cov)
            return None
        if clock_reset or abs(fix.clock_m - self._first[2]) > MAX_INIT_DRIFT_MPS * (
                t_s - self._first[0]):
            self.refused_clock_jumps += 1
            self._first = (t_s, fix.pos_enu_m, fix.clock_m, fix.cov)
            return None
        t0, p0, c0, cov0 = self._first
        dt = t_s - t0
        diff_cov = (cov0 + fix.cov) / (dt * dt)
        return InitialFix(t_s, fix.pos_enu_m, (fix.pos_enu_m - p0) / dt, fix.clock_m,
                          (fix.clock_m - c0) / dt, fix.cov, diff_cov[:3, :3].copy(),
                          float(diff_cov[3, 3]))


@dataclass(frozen=True)
class PositionCheck:
    """The GNSS-vs-INS decision of one epoch (``GnssControl.check_position``)."""

    sats: EpochSats  # the satellites left (one named by solution separation is dropped)
    prefit_m: np.ndarray  # their z - h(prior)
    consistency: PositionConsistency | None  # None: too few satellites to judge
    fuse: bool  # False: the epoch disagrees with the INS (``reset_due`` says when to reset)


@dataclass(frozen=True)
class DopplerCheck:
    """The Doppler velocity of one epoch against the INS (``GnssControl.doppler``)."""

    fix: DopplerFix | None  # None: no usable fix
    innovation_mps: np.ndarray | None  # fix - prior, when the fix is to be fused
    ins_error: bool  # the disagreement grows: the INS is wrong (its covariance to be raised)


class GnssControl:
    def __init__(self, cfg: EstimatorConfig, tangent: TangentPlane) -> None:
        self.cfg = cfg
        self.tangent = tangent
        self.exclusions = ExclusionList(cfg.exclusion_hold_s)
        self.coast = CoastMonitor(cfg.coast_after_s)
        self.consistency = ConsistencyMonitor(cfg.consistency_window,
                                              cfg.consistency_p_false_alarm)
        self.init = TwoEpochInit(cfg.min_sats)
        self.differential: bool | None = None
        self.last_raim: RaimResult | None = None
        self.last_epoch_t_s: float | None = None
        self.epoch_interval_s: float = 1.0
        # epoch integrity (module docstring): counters, and when each event was last seen
        self.clock_resets = 0
        self.mode_change_clock_resets = 0  # clock state reset at a standalone <-> DGPS change
        self.announced_clock_resets = 0  # at a jump the receiver announced (clkReset)
        self.clock_reset_announced = False  # the current epoch's clkReset
        self.correction_mode_changed = False
        self.gnss_resets = 0
        self.inconsistent_epochs = 0
        self.last_clock_reset_t_s: float | None = None
        self.last_gnss_reset_t_s: float | None = None
        self.inconsistent_since_t_s: float | None = None
        self.last_clock_jump_m = 0.0
        self.trend = TrendMonitor(cfg.trend_window)
        self._last_excluded: tuple[int, ...] = ()
        self._trend_settle_until_t_s = -1.0e18
        self.trend_alarms = 0
        self.last_trend_alarm_t_s: float | None = None
        # Doppler vs INS velocity (``doppler``): the last epoch's (t, innovation, fix covariance)
        self._dv_last: tuple[float, np.ndarray, np.ndarray, bool] | None = None
        # (weighted residual sum, dof) of the last Doppler solves (DOPPLER_POOL_EPOCHS)
        self._dop_pool: deque[tuple[float, int]] = deque(maxlen=DOPPLER_POOL_EPOCHS)
        self.ins_errors = 0
        self.last_ins_error_t_s: float | None = None
        self.doppler_fused = 0
        self.pos_inflate_m: np.ndarray | None = None  # set by check_position for the estimator

    def set_config(self, cfg: EstimatorConfig) -> None:
        """New settings; the monitors keep their history (exclusions, NIS window, coasting)."""
        self.cfg = cfg
        self.exclusions.hold_s = cfg.exclusion_hold_s
        self.coast.coast_after_s = cfg.coast_after_s
        self.consistency.resize(cfg.consistency_window)
        self.consistency.p_false_alarm = cfg.consistency_p_false_alarm
        if cfg.trend_window != self.trend._dx.maxlen:
            self.trend = TrendMonitor(cfg.trend_window)
        self.init.min_sats = cfg.min_sats

    def clock_reset_counts(self) -> dict[str, int]:
        """Clock state resets by cause: an unannounced jump (flagged), the receiver's announced
        ms jump (clkReset) and a standalone <-> DGPS change (both expected, no flag)."""
        return {"unannounced": self.clock_resets, "announced": self.announced_clock_resets,
                "correction_mode_change": self.mode_change_clock_resets}

    def sats_of(self, epoch: GnssEpoch) -> EpochSats:
        """The epoch's satellites in ENU, minus the excluded ones."""
        if self.last_epoch_t_s is not None and epoch.t_s > self.last_epoch_t_s:
            self.epoch_interval_s = min(epoch.t_s - self.last_epoch_t_s, 5.0)
        self.last_epoch_t_s = epoch.t_s
        # the error model changed (standalone <-> DGPS): every pseudorange moves by its
        # correction, whose common part is a clock step that is expected, not a fault
        self.correction_mode_changed = (self.differential is not None
                                        and epoch.differential != self.differential)
        if self.correction_mode_changed:
            self._trend_restart(epoch.t_s)
        self.differential = epoch.differential
        self.clock_reset_announced = bool(epoch.clock_reset)
        sats = epoch_sats(self.tangent, epoch, self.cfg.use_carrier_smoothing,
                                       self.cfg.pr_sigma_floor_m)
        keep = [i for i, p in enumerate(sats.prns) if not self.exclusions.is_excluded(p, epoch.t_s)]
        excluded = self.exclusions.excluded(epoch.t_s)
        if excluded != self._last_excluded:
            # a satellite newly excluded: the state still carries what its fault did to it
            # before the exclusion; the trend test starts again on the new set.  A readmission
            # (the hold expired, the satellite gated again) carries no fault into the state and
            # does not restart it: restarting there blinds the test for two windows (10 s) at
            # whatever starts then (run G: G05 readmitted 0.02 s after the spoofer's onset,
            # alarm 15 s after it instead of within 10 s)
            if set(excluded) - set(self._last_excluded):
                self._trend_restart(epoch.t_s)
            self._last_excluded = excluded
        return sats.take(keep)

    def raim(self, t_s: float, sats: EpochSats, ant_enu_m: np.ndarray, clock_m: float) -> EpochSats:
        """Residual FDE at the prior; identified satellites are excluded (and dropped)."""
        if not self.cfg.raim_enabled or len(sats.prns) < 5:
            self.last_raim = None
            return sats
        rng, los = ranges_los(ant_enu_m, sats.pos_enu_m)
        res = raim_fde(design_matrix(los), sats.pr_m - rng - clock_m, sats.sigma_m,
                       self.cfg.raim_p_false_alarm, self.cfg.raim_min_sats,
                       self.cfg.raim_max_exclusions)
        self.last_raim = res
        for i in res.excluded:
            self.exclusions.exclude(sats.prns[i], t_s)
        return sats.take([i for i in range(len(sats.prns)) if i not in res.excluded])

    # ---------------------------------------------------------------- epoch integrity (EKF)
    def clock_jump(self, t_s: float, sats: EpochSats, ant_enu_m: np.ndarray, prefit_m: np.ndarray,
                   prior_cov4: np.ndarray) -> PositionConsistency | None:
        """Step 1: the snapshot fix's clock part; returned when it is a jump to reset to."""
        if len(sats.prns) < 4:
            return None
        _, los = ranges_los(ant_enu_m, sats.pos_enu_m)
        pc = position_consistency(design_matrix(los), prefit_m, sats.sigma_m, prior_cov4,
                                  self.cfg.raim_p_false_alarm)
        if pc is None:
            return None
        dclk = float(pc.dx[3])
        if pc.clock_test > self.cfg.gate_sigma**2 and abs(dclk) > self.cfg.clock_jump_min_m:
            if self.correction_mode_changed:  # standalone <-> DGPS: reset, no alarm
                self.mode_change_clock_resets += 1
                return pc
            if self.clock_reset_announced:
                # the receiver's own ms jump, flagged on the wire: expected, reset without an
                # alarm (RTKLIB and u-blox's own navigation absorb it the same way); an
                # unannounced jump is the fault case below
                self.announced_clock_resets += 1
                return pc
            self.clock_resets += 1
            self.last_clock_reset_t_s = t_s
            self.last_clock_jump_m = dclk
            self._trend_restart(t_s)
            return pc
        return None

    def doppler(self, t_s: float, sats: EpochSats, ant_enu_m: np.ndarray, v_ant_prior: np.ndarray,
                p_vv: np.ndarray) -> DopplerCheck:
        """The Doppler velocity fix against the prior.  The fix
        is fused when consistent with the prior (chi-square(3) at P_fa); when not, the INS
        velocity is judged wrong (an IMU bias step: the error GROWS epoch to epoch) when the
        disagreement grew significantly since the previous epoch -- a GNSS velocity step (a
        spoofer's onset) is a step, constant from one epoch to the next, and is not fused.
        The innovation is None when the fix must not be fused."""
        if not self.cfg.use_doppler:
            return DopplerCheck(None, None, False)
        stats: list[tuple[float, int]] = []
        fix = doppler_fix(sats, ant_enu_m, self.cfg.doppler_sigma_mps, self.cfg.raim_p_false_alarm,
                          stats)
        if stats:
            self._dop_pool.append(stats[-1])
        dof = sum(d for _, d in self._dop_pool)
        pooled = sum(w for w, _ in self._dop_pool) / dof if dof > 0 else 1.0
        last = self._dv_last
        if fix is not None and max(fix.variance_factor, pooled) > DOPPLER_MAX_VARIANCE_FACTOR:
            fix = None  # range rates noisier than modelled (SA dither): not a velocity to trust
        elif fix is not None and pooled > fix.variance_factor:
            fix = dc_replace(fix, cov=fix.cov * (pooled / fix.variance_factor),
                             variance_factor=pooled)
        if fix is None:
            self._dv_last = None
            return DopplerCheck(None, None, False)
        dv = fix.vel_enu_mps - v_ant_prior
        thr = chi2_threshold(3, self.cfg.raim_p_false_alarm)
        try:
            nis = float(dv @ np.linalg.solve(p_vv + fix.cov, dv))
        except np.linalg.LinAlgError:
            nis = 0.0
        self._dv_last = (t_s, dv, fix.cov, nis > thr)
        if nis <= thr:
            return DopplerCheck(fix, dv, False)
        # a step (GNSS) and a ramp (INS) look alike at their first epoch: judged at the second
        # consecutive inconsistent epoch, on the change between the two
        if last is None or not last[3] or t_s - last[0] > 1.5 * self.epoch_interval_s:
            return DopplerCheck(fix, None, False)
        d = dv - last[1]
        # the change of the disagreement: both fixes' noise + the INS velocity noise over 1 s
        c = fix.cov + last[2] + np.eye(3) * (self.cfg.doppler_sigma_mps**2)
        growth = float(d @ np.linalg.solve(c, d))
        # physically possible for an INS: |d| within what INS_ERROR_MAX_ACCEL_MPS2 makes in the
        # interval, + the gate on the change's own noise (its largest 1-sigma)
        dt = max(t_s - last[0], 1e-3)
        plausible = (float(np.linalg.norm(d)) <= INS_ERROR_MAX_ACCEL_MPS2 * dt
                     + self.cfg.gate_sigma * float(np.sqrt(np.linalg.eigvalsh(c)[-1])))
        if (growth > thr and plausible and float(d @ dv) > 0.0
                and float(dv @ dv) > float(last[1] @ last[1])):
            if not self._recent(self.last_ins_error_t_s, t_s):
                self.ins_errors += 1
            self.last_ins_error_t_s = t_s
            return DopplerCheck(fix, dv, True)
        return DopplerCheck(fix, None, False)

    def doppler_confirms_ins(self, t_s: float) -> bool:
        """The latest epoch's Doppler fix (within 1.5 epoch intervals) agreed with the INS
        velocity (chi-square(3) at P_fa, ``doppler``)."""
        last = self._dv_last
        return (last is not None and not last[3]
                and 0.0 <= t_s - last[0] <= 1.5 * self.epoch_interval_s)

    def ins_error_active(self, t_s: float) -> bool:
        t = self.last_ins_error_t_s
        return t is not None and 0.0 <= t_s - t <= self.cfg.ins_error_hold_s

    def check_position(self, t_s: float, sats: EpochSats, ant_enu_m: np.ndarray,
                       prefit_m: np.ndarray, prior_cov4: np.ndarray
                       ) -> PositionCheck:
        """Step 3: a single bad satellite named by solution separation is excluded and dropped;
        a disagreement of the whole epoch is not fused, and ``reset_due`` tells when to reset to
        GNSS."""
        if len(sats.prns) < 4:
            return PositionCheck(sats, prefit_m, None, True)
        _, los = ranges_los(ant_enu_m, sats.pos_enu_m)
        g = design_matrix(los)
        p_fa = self.cfg.raim_p_false_alarm
        pc = position_consistency(g, prefit_m, sats.sigma_m, prior_cov4, p_fa)
        self.pos_inflate_m = None
        if (pc is not None and not pc.pos_consistent and self.ins_error_active(t_s)
                and pc.variance_factor < 2.0):
            # GNSS and INS disagree because the INS is wrong (the Doppler said so): every range
            # moved together, no satellite is to blame; keep fusing on an inflated prior (PX4
            # EKF2's covariance inflation) instead of stopping and resetting
            self.inconsistent_since_t_s = None
            self.trend.clear()
            self.pos_inflate_m = np.asarray(pc.dx[:3], float)
            return PositionCheck(sats, prefit_m, pc, True)
        if pc is not None and self.reset_due(t_s):
            # disagreed for the timeout: reset now, even if the grown prior would now accept the
            # offset (fusing a jump through coasting correlations would throw the velocity)
            return PositionCheck(sats, prefit_m, pc, False)
        if pc is None or pc.pos_consistent:
            self.inconsistent_since_t_s = None
            if pc is not None:
                self._trend(t_s, pc, prior_cov4)
            return PositionCheck(sats, prefit_m, pc, True)
        self.trend.clear()
        bad = solution_separation(g, prefit_m, sats.sigma_m, prior_cov4, p_fa)
        if bad is not None and len(sats.prns) - 1 >= max(4, self.cfg.min_sats):
            self.exclusions.exclude(sats.prns[bad], t_s)
            keep = [i for i in range(len(sats.prns)) if i != bad]
            self.inconsistent_since_t_s = None
            sats, prefit_m = sats.take(keep), prefit_m[keep]
            return PositionCheck(sats, prefit_m, position_consistency(
                g[keep], prefit_m, sats.sigma_m, prior_cov4, p_fa), True)
        self.inconsistent_epochs += 1
        if self.inconsistent_since_t_s is None:
            self.inconsistent_since_t_s = t_s
        return PositionCheck(sats, prefit_m, pc, False)

    def _trend_restart(self, t_s: float) -> None:
        """A change the state has to settle from (satellite set, standalone <-> DGPS, a clock or
        GNSS reset): the trend window restarts after one window of settling, so that the
        filter's own transient is not taken for a spoofer's drift."""
        self.trend.clear()
        self._trend_settle_until_t_s = t_s + self.cfg.trend_window * self.epoch_interval_s

    def _trend(self, t_s: float, pc: PositionConsistency, prior_cov4: np.ndarray) -> None:
        """The INS-vs-GNSS innovation trend (spoofing) test, on DGPS epochs only (standalone
        errors are biases that drift over minutes: not zero-mean innovations)."""
        if (not self.differential or t_s < self._trend_settle_until_t_s - 1e-3
                or self.ins_error_active(t_s)):  # an INS error's drift is not a spoofer's
            self.trend.clear()
            return
        c = prior_cov4[:3, :3] + pc.fix_cov[:3, :3]
        if self.trend.add(pc.dx[:3], c) > chi2_threshold(3, self.cfg.trend_p_false_alarm):
            if not self._recent(self.last_trend_alarm_t_s, t_s):
                self.trend_alarms += 1
            self.last_trend_alarm_t_s = t_s

    def reset_due(self, t_s: float) -> bool:
        since = self.inconsistent_since_t_s
        # half an epoch of tolerance: receiver time tags drift with the receiver clock (~us/s)
        return (since is not None
                and t_s - since >= self.cfg.gnss_reset_after_s - 0.5 * self.epoch_interval_s)

    def note_gnss_reset(self, t_s: float) -> None:
        self.gnss_resets += 1
        self.last_gnss_reset_t_s = t_s
        self.inconsistent_since_t_s = None
        self._trend_restart(t_s)

    def _recent(self, t_event: float | None, t_s: float) -> bool:
        return t_event is not None and 0.0 <= t_s - t_event < self.cfg.flag_hold_s

    def flags(self, t_s: float, initialised: bool) -> set[str]:
        f: set[str] = set()
        if not initialised:
            f.add("initialising")
        if self.differential is True:
            f.add("dgps")
        elif self.differential is False:
            f.add("standalone")
        if self.coast.coasting(t_s):
            f.add("coasting")
        for prn in self.exclusions.excluded(t_s):
            f.add(f"sat_excluded:{prn}")
        if self.last_raim is not None and not self.last_raim.passed:
            f.add("raim_fault_unresolved")
        if self.consistency.inconsistent():
            f.add("inconsistent")
        if self.inconsistent_since_t_s is not None:
            f.add("gnss_inconsistent")
        if self._recent(self.last_clock_reset_t_s, t_s):
            f.add("clock_reset")
        if self._recent(self.last_gnss_reset_t_s, t_s):
            f.add("gnss_reset")
        if self._recent(self.last_trend_alarm_t_s, t_s):
            f.add("spoof_suspected")
        if self._recent(self.last_ins_error_t_s, t_s):
            f.add("ins_error")
        if not self.cfg.use_accelerometers:
            f.add("no_accelerometers")
        return f
