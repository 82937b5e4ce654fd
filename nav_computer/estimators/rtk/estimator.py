"""``rtk``: the seed's future work V.D in full -- carrier-phase RTK tightly coupled with the INS.

The EKF of ``estimators.ekf`` (17 error states: position, velocity, attitude, accelerometer and
gyro biases, clock bias and drift; the DGPS code and the Doppler velocity fused as there, with
its integrity stage) plus one float single-differenced ambiguity a_i (metres) per satellite
carrier arc, and per epoch:

1. ambiguity bookkeeping: a state whose satellite is gone or whose carrier arc changed (either
   receiver lost lock: RXM-RAWX lock time / half-cycle flags, RTCM lock-time indicator) is
   removed; a new arc's state starts from the epoch's double difference against the reference
   satellite, a_i = a_r + (sd_i - sd_r) - (rho_i - rho_r)(x), its covariance carried through
   that linear map (so it is correlated with the position it was formed from);
2. the code and Doppler updates and checks of the EKF (the ambiguities follow through their
   correlation with position);
3. the double-differenced carriers as one vector update (``rtk.fuse``), gated per satellite:
   a carrier that disagrees with the INS-predicted range change (test ratio > 1, the EKF's gate)
   is a slip the receivers did not flag -- its ambiguity is reset (the reference's, when most
   disagree);
4. integer ambiguity resolution of the double differences (a_i - a_r) / lambda by LAMBDA
   (``rtk.ambiguity.resolve``: ratio test, bootstrapped success rate, partial fixing), then the
   fixed solution by conditioning the float state on the integers (``rtk.fuse``) and a check of
   the epoch's carriers against it (wrong fix -> the fix refused).  The float filter goes on
   unchanged ("continuous" mode, RTKLIB's default) unless ``rtk_fix_and_hold``: then a fix
   validated for ``RTK_HOLD_AFTER_EPOCHS`` epochs is fed back as tight pseudo-measurements, and a
   held fix the carriers contradict resets every ambiguity (wrong-fix recovery).

Output: the fixed solution while fixed (flag ``rtk_fixed``), else the float (``rtk_float`` when
carriers were fused this epoch); MAVLink GPS_RAW_INT fix_type 6 / 5 from those flags.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace

import numpy as np
from scipy.stats import chi2

from nav_computer.estimators.config import EstimatorConfig
from nav_computer.estimators.ekf import EkfEstimator
from nav_computer.estimators.ekf.fuse import pseudorange_jacobian
from nav_computer.estimators.ekf.predict import P_, V_, N
from nav_computer.estimators.geometry import consider_position_cov, ranges_los
from nav_computer.estimators.hatch import L1_WAVELENGTH_M
from nav_computer.estimators.rtk.ambiguity import resolve
from nav_computer.estimators.rtk.fuse import condition_on_integers, dd_model, vector_update
from nav_computer.types import GnssEpoch, InnovationRecord, NavSolution

RTK_HOLD_AFTER_EPOCHS = 5  # fix-and-hold: consecutive validated fixes before the fix is fed back
HOLD_SIGMA_CYCLES = 0.01  # fix-and-hold pseudo-measurement 1-sigma (RTKLIB holdamb: var 0.001)
WRONG_FIX_PFA = 1e-3  # chi-square false-alarm probability of the fixed-carrier residual test
ANCHOR_SIGMA_M = 30.0  # the first ambiguity's 1-sigma (its absolute value is never observed)


class RtkEstimator(EkfEstimator):
    name = "rtk"

    def __init__(self, config: EstimatorConfig, origin_lat_rad: float, origin_lon_rad: float,
                 origin_alt_m: float) -> None:
        super().__init__(config, origin_lat_rad, origin_lon_rad, origin_alt_m)
        self._keys: list[tuple[int, int]] = []  # (prn, carrier arc) of state N + k
        self._amb_m: list[float] = []
        self._fix_dx: np.ndarray | None = None  # fixed minus float error state, last epoch
        self._fix_p: np.ndarray | None = None
        self._fix_consider = np.zeros((3, 3))  # the carrier's correlated part, while fixed
        self._fix_streak = 0
        self._held = False
        self.fix_state = "none"  # "none" | "float" | "fixed"
        self.stats: Counter[str] = Counter()
        self.history: list[tuple[float, str, int, float]] = []  # t, state, n fixed, ratio
        # t, bootstrapped success rate of the full float set (ambiguity.resolve's
        # FixResult.success_rate of a refused fix, of the fixed set of a fix): the float's own
        # statement of how fixable it is, so a report can show why a fix is (not) yet possible
        self.success_history: list[tuple[float, float]] = []
        self._first_fix_s: float | None = None
        self._first_carrier_s: float | None = None

    # ---------------------------------------------------------------- state bookkeeping
    def _drop(self, keep: list[int]) -> None:
        """Keep only the ambiguity states ``keep`` (indices into self._keys)."""
        idx = list(range(N)) + [N + k for k in keep]
        self.p = self.p[np.ix_(idx, idx)]
        self._keys = [self._keys[k] for k in keep]
        self._amb_m = [self._amb_m[k] for k in keep]

    def _reset_ambiguities(self, why: str) -> None:
        if self._keys:
            self.stats[f"reset_all:{why}"] += 1
        self._drop([])
        self._held = False
        self._fix_streak = 0

    def _add(self, key: tuple[int, int], value_m: float, j_row: np.ndarray | None,
             var_m2: float) -> None:
        """Append an ambiguity state a = value with error J dx + w (w of variance var_m2)."""
        n = self.p.shape[0]
        p = np.zeros((n + 1, n + 1))
        p[:n, :n] = self.p
        if j_row is not None:
            pj = self.p @ j_row
            p[:n, n] = p[n, :n] = pj
            p[n, n] = float(j_row @ pj) + var_m2
        else:
            p[n, n] = var_m2
        self.p = p
        self._keys.append(key)
        self._amb_m.append(value_m)

    def _inject(self, dx: np.ndarray) -> None:
        super()._inject(dx[:N])
        for k in range(len(self._amb_m)):
            self._amb_m[k] += float(dx[N + k])

    def _reset_to_gnss(self, pc, vel=None) -> None:
        super()._reset_to_gnss(pc, vel)
        self._reset_ambiguities("reset_to_gnss")

    def _code_variance(self, sats) -> np.ndarray:
        """The code's R with its time-correlated part (multipath, atmosphere over the baseline:
        ``SatObservation.sigma_correlated_m``) inflated by 2 tau / T (T the epoch interval, tau
        ``rtk_code_corr_time_s``): a filter that averages n epochs of an error correlated over
        tau gets the variance sigma_c^2 2 tau / (n T) for n T >> tau, and more for shorter
        spans, so the inflation never lets it believe the average beats the correlation.  In
        the EKF the averaged bias is only a position error (its consider covariance covers it);
        here it would go into the float ambiguities and make LAMBDA fix wrong integers with
        confidence."""
        var = sats.sigma_m**2
        sc = sats.sigma_corr_m
        if sc is None:
            return var
        k = max(2.0 * self.cfg.rtk_code_corr_time_s / max(self.control.epoch_interval_s, 1e-3),
                1.0)
        return var + (k - 1.0) * sc**2

    def set_config(self, config: EstimatorConfig) -> None:
        super().set_config(config)
        if not config.rtk_fix_and_hold:
            self._held = False

    # ---------------------------------------------------------------- fuse
    def fuse_gnss(self, epoch: GnssEpoch) -> list[InnovationRecord]:
        if not self._initialised:
            return super().fuse_gnss(epoch)
        carriers = {s.prn: s for s in epoch.sats if s.carrier_sd_m is not None
                    and math.isfinite(s.carrier_sd_m)}
        keep = [k for k, (prn, arc) in enumerate(self._keys)
                if prn in carriers and carriers[prn].carrier_arc == arc]
        self.stats["ambiguities_ended"] += len(self._keys) - len(keep)
        self._drop(keep)
        records = super().fuse_gnss(epoch)  # code + Doppler (and the EKF's checks)
        used = set(self._sats_used)
        self._fix_dx = None
        if not used or "coasting" in self.control.flags(epoch.t_s, True):
            self._set_state(epoch.t_s, "none", 0, 0.0)
            return records
        sats = [carriers[p] for p in sorted(carriers) if p in used]
        if len(sats) < 2:
            self._set_state(epoch.t_s, "none", 0, 0.0)
            return records
        if self._first_carrier_s is None:
            self._first_carrier_s = epoch.t_s
        records += self._fuse_carriers(epoch.t_s, sats)
        self._resolve(epoch.t_s, sats)
        return records

    def _geometry(self, sats):
        c = np.array(self.ins.dcm())
        pos = np.array(self.ins.pos_enu_m)
        ant = pos + c @ self.lever_body_m
        sat_enu = np.array([self.tangent.pos_enu(s.sat_pos_ecef_m) for s in sats])
        return c, pos, ant, sat_enu

    def _fuse_carriers(self, t: float, sats) -> list[InnovationRecord]:
        """Steps 1 and 3 of the module docstring."""
        c, pos, ant, sat_enu = self._geometry(sats)
        index = {key[0]: k for k, key in enumerate(self._keys)}
        sd = np.array([s.carrier_sd_m for s in sats])
        sig = np.array([math.hypot(s.carrier_sd_sigma_m, s.carrier_sd_corr_sigma_m) for s in sats])
        el = np.array([s.elevation_rad for s in sats])
        have = [k for k, s in enumerate(sats) if s.prn in index]
        d = sat_enu - ant
        rng = np.sqrt(np.einsum("ij,ij->i", d, d))
        if not have:  # the first arc: the anchor
            k0 = int(np.argmax(el))
            self._add((sats[k0].prn, sats[k0].carrier_arc), float(sd[k0] - rng[k0]), None,
                      ANCHOR_SIGMA_M**2)
            index[sats[k0].prn] = len(self._keys) - 1
            have = [k0]
        ref = max(have, key=lambda k: el[k])
        new = [k for k in range(len(sats)) if sats[k].prn not in index]
        for k in new:  # a_k = a_r + (sd_k - sd_r) - (rho_k - rho_r)(x)
            n = self.p.shape[0]
            j = np.zeros(n)
            j[:N] = -(pseudorange_jacobian(pos, c, self.lever_body_m, sat_enu[k], n)[:N]
                      - pseudorange_jacobian(pos, c, self.lever_body_m, sat_enu[ref], n)[:N])
            j[N + index[sats[ref].prn]] = 1.0
            val = self._amb_m[index[sats[ref].prn]] + float(sd[k] - sd[ref]) \
                - float(rng[k] - rng[ref])
            self._add((sats[k].prn, sats[k].carrier_arc), val, j, sig[k] ** 2 + sig[ref] ** 2)
            self.stats["ambiguities_started"] += 1
        if len(have) < 2:  # a new arc's own double difference made its state: not fused again
            return []
        return self._dd_update(t, [sats[k] for k in have], sd[have], sig[have], el[have])

    def _dd_update(self, t: float, sats, sd, sig, el) -> list[InnovationRecord]:
        c, pos, ant, sat_enu = self._geometry(sats)
        index = {key[0]: k for k, key in enumerate(self._keys)}
        amb_idx = np.array([N + index[s.prn] for s in sats])
        amb = np.array([self._amb_m[index[s.prn]] for s in sats])
        ref = int(np.argmax(el))
        n = self.p.shape[0]
        res, h, r, others = dd_model(ant, c, self.lever_body_m, sat_enu, sd, sig, amb, amb_idx,
                                     pos, ref, n)
        s_full = h @ self.p @ h.T + r
        gate2 = self.cfg.gate_sigma**2
        ratio = res**2 / (gate2 * np.diag(s_full))
        bad = [others[i] for i in np.flatnonzero(ratio > 1.0)]
        records: list[InnovationRecord] = []
        if bad:
            if len(bad) * 2 > len(others):  # most disagree: the reference slipped
                self.stats["slips_detected_ref"] += 1
                bad_prns = {sats[ref].prn}
            else:
                self.stats["slips_detected"] += len(bad)
                bad_prns = {sats[k].prn for k in bad}
            for i, k in enumerate(others):
                records.append(self._record(t, sats[k].prn, sd[k] - sd[ref], r[i, i], res[i],
                                            s_full[i, i], ratio[i], False, True))
            self._drop([j for j, key in enumerate(self._keys) if key[0] not in bad_prns])
            self._fix_streak = 0
            if self._held:
                self._reset_ambiguities("held_fix_contradicted")
                self.stats["wrong_fix_resets"] += 1
            return records
        p, dx, nu, s = vector_update(self.p, np.zeros(n), h, res, r)
        self.p = p
        self._inject(dx)
        self.stats["carrier_epochs"] += 1
        for i, k in enumerate(others):
            records.append(self._record(t, sats[k].prn, sd[k] - sd[ref], r[i, i], nu[i],
                                        s[i, i], ratio[i], True, False))
        return records

    def _record(self, t, prn, z, r, nu, s, ratio, fused, rejected) -> InnovationRecord:
        return InnovationRecord(t, f"cp:G{prn:02d}", float(z), float(r), float(nu), float(s),
                                float(ratio), fused, rejected)

    # ---------------------------------------------------------------- ambiguity resolution
    def _resolve(self, t: float, sats) -> None:
        """Step 4 of the module docstring."""
        index = {key[0]: k for k, key in enumerate(self._keys)}
        live = [s for s in sats if s.prn in index]
        if len(live) < 2:
            self._set_state(t, "float" if live else "none", 0, 0.0)
            return
        el = np.array([s.elevation_rad for s in live])
        ref = int(np.argmax(el))
        others = [k for k in range(len(live)) if k != ref]
        n = self.p.shape[0]
        a_rows = np.zeros((len(others), n))
        for i, k in enumerate(others):
            a_rows[i, N + index[live[k].prn]] = 1.0
            a_rows[i, N + index[live[ref].prn]] = -1.0
        amb = np.array([self._amb_m[index[s.prn]] for s in live])
        a_float = (amb[others] - amb[ref]) / L1_WAVELENGTH_M
        q = a_rows @ self.p @ a_rows.T / L1_WAVELENGTH_M**2
        cfg = self.cfg
        # partial fixing drops the lowest satellites first
        order = np.argsort(el[others])
        fix = resolve(a_float, 0.5 * (q + q.T), ratio_threshold=cfg.rtk_ratio_threshold,
                      min_success_rate=cfg.rtk_min_success_rate, min_fixed=cfg.rtk_min_fixed,
                      partial=True, order=order)
        self.success_history.append((t, fix.success_rate))
        if not fix.fixed:
            self.stats[f"float:{_reason_kind(fix.reason)}"] += 1
            self._fix_streak = 0
            self._set_state(t, "float", 0, fix.ratio)
            return
        rows = a_rows[fix.index]
        target = np.asarray(fix.values, float) * L1_WAVELENGTH_M
        # in error-state form the state is the nominal + dx (dx = 0 after injection)
        nominal = np.zeros(n)
        nominal[N:] = self._amb_m
        dx_fix, p_fix = condition_on_integers(np.zeros(n), self.p, rows, target - rows @ nominal)
        if not self._fixed_consistent(live, dx_fix):
            self.stats["fix_refused_residuals"] += 1
            self._fix_streak = 0
            self._set_state(t, "float", 0, fix.ratio)
            return
        self._fix_dx, self._fix_p = dx_fix, p_fix
        # the fixed solution's covariance treats the carrier's correlated residuals (the
        # atmosphere over the baseline) as white; their snapshot projection is added as a
        # consider term, as the EKF does for the code (geometry.consider_position_cov)
        _, _, ant, sat_enu = self._geometry(live)
        _, los = ranges_los(ant, sat_enu)
        sc = np.array([s.carrier_sd_corr_sigma_m for s in live])
        sw = np.array([math.hypot(s.carrier_sd_sigma_m, s.carrier_sd_corr_sigma_m) for s in live])
        self._fix_consider = consider_position_cov(los, sw, sc)
        self._fix_streak += 1
        self.stats["fixed_epochs"] += 1
        if self._first_fix_s is None:
            self._first_fix_s = t
        self._set_state(t, "fixed", len(fix.index), fix.ratio)
        if cfg.rtk_fix_and_hold and self._fix_streak >= RTK_HOLD_AFTER_EPOCHS:
            self._hold(rows, target - rows @ nominal)

    def _fixed_consistent(self, live, dx_fix: np.ndarray) -> bool:
        """The epoch's double-differenced carriers against the fixed solution: chi-square of
        the residuals with R (``WRONG_FIX_PFA``); a wrong integer set leaves cycle-sized ones."""
        index = {key[0]: k for k, key in enumerate(self._keys)}
        c, pos, ant, sat_enu = self._geometry(live)
        pos_f = pos + dx_fix[P_]
        ant_f = pos_f + c @ self.lever_body_m
        sd = np.array([s.carrier_sd_m for s in live])
        sig = np.array([math.hypot(s.carrier_sd_sigma_m, s.carrier_sd_corr_sigma_m)
                        for s in live])
        amb = np.array([self._amb_m[index[s.prn]] + dx_fix[N + index[s.prn]] for s in live])
        ref = int(np.argmax([s.elevation_rad for s in live]))
        n = self.p.shape[0]
        amb_idx = np.array([N + index[s.prn] for s in live])
        res, _, r, _ = dd_model(ant_f, c, self.lever_body_m, sat_enu, sd, sig, amb, amb_idx,
                                pos_f, ref, n)
        stat = float(res @ np.linalg.solve(r, res))
        return stat <= float(chi2.ppf(1.0 - WRONG_FIX_PFA, len(res)))

    def _hold(self, rows: np.ndarray, target_dx: np.ndarray) -> None:
        """Fix-and-hold: the fixed combinations as measurements of HOLD_SIGMA_CYCLES."""
        r = np.eye(len(rows)) * (HOLD_SIGMA_CYCLES * L1_WAVELENGTH_M) ** 2
        p, dx, _, _ = vector_update(self.p, np.zeros(self.p.shape[0]), rows, target_dx, r)
        self.p = p
        self._inject(dx)
        self._held = True
        self._fix_dx = np.zeros(self.p.shape[0])
        self._fix_p = self.p
        self.stats["hold_updates"] += 1

    def _set_state(self, t: float, state: str, n_fixed: int, ratio: float) -> None:
        self.fix_state = state
        self.history.append((t, state, n_fixed, float(ratio)))

    # ---------------------------------------------------------------- output
    def solution(self) -> NavSolution:
        sol = super().solution()
        flags = set(sol.flags)
        if self.fix_state == "fixed" and self._fix_dx is not None and self._fix_p is not None:
            tau = self.cov.pending_s
            dp = self._fix_dx[P_] + tau * self._fix_dx[V_]
            pf = self._fix_p
            pp = pf[P_, P_] + tau * (pf[P_, V_] + pf[V_, P_]) + tau * tau * pf[V_, V_] \
                + self._fix_consider
            flags.add("rtk_fixed")
            return replace(sol, pos_ecef_m=sol.pos_ecef_m + self.tangent.vec_ecef(dp),
                           vel_ecef_mps=sol.vel_ecef_mps + self.tangent.vec_ecef(
                               self._fix_dx[V_]),
                           pos_cov_enu_m2=pp, vel_cov_enu_m2ps2=pf[V_, V_],
                           flags=frozenset(flags))
        if self.fix_state == "float":
            flags.add("rtk_float")
            return replace(sol, flags=frozenset(flags))
        return sol

    def report_extra(self, start_gps_s: float = 0.0) -> dict:
        """Fix state over time (sim seconds from ``start_gps_s``) and the ambiguity
        bookkeeping, for the run's report."""
        states = Counter(h[1] for h in self.history)
        after = [h for h in self.history if self._first_fix_s is not None
                 and h[0] >= self._first_fix_s]
        return {
            "rtk": {
                "epochs": dict(states),
                "first_carrier_sim_s": None if self._first_carrier_s is None
                else round(self._first_carrier_s - start_gps_s, 3),
                "first_fix_sim_s": None if self._first_fix_s is None
                else round(self._first_fix_s - start_gps_s, 3),
                "fix_rate_after_first_fix": (sum(1 for h in after if h[1] == "fixed")
                                             / len(after)) if after else None,
                "stats": dict(self.stats),
                "history_sim_t_state_nfixed_ratio": [
                    [round(h[0] - start_gps_s, 3), h[1], h[2], round(h[3], 2)]
                    for h in self.history],
                "success_rate_sim_t": [[round(t - start_gps_s, 3), round(ps, 6)]
                                       for t, ps in self.success_history],
            }
        }


def _reason_kind(reason: str) -> str:
    """The kind of a refused fix, for counting (the reason text carries the numbers)."""
    kinds = [k for k, word in (("ratio", "ratio"), ("success_rate", "success rate"),
                               ("too_few", "min_fixed")) if word in reason]
    return "+".join(kinds) or "other"
