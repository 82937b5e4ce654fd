"""Protection levels (nav_computer/integrity): the slope-based snapshot level against a brute
force, the detection threshold against a published table, p_bias against a closed form and a
Monte Carlo, the filter level against K * sigma, and a slow 10 m satellite ramp through both
estimators with the levels bounding the error.  GIVEN / WHEN / THEN; tolerances and the origin
of each reference value are stated per test."""

import dataclasses
import math

import numpy as np
import pytest
from scipy import optimize, stats

from archytas.contracts.integrity import OPERATIONS, alert_limits
from nav_computer.estimators import EstimatorConfig, make_estimator
from nav_computer.integrity import (
    K_H_PA,
    K_V_PA,
    P_FA,
    P_MD,
    IntegrityAlarm,
    IntegrityMonitor,
    SnapshotPL,
    detection_threshold,
    filter_protection_levels,
    p_bias,
    snapshot_for_epoch,
    snapshot_protection_levels,
)
from tests.helpers.estsim import ORIGIN, SimConfig, simulate


def _geometry(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` lines of sight above 10 deg elevation and sigma 0.4..1.5 m (seeded)."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(0.0, 2.0 * math.pi, n)
    el = rng.uniform(math.radians(10.0), math.radians(85.0), n)
    los = np.column_stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)])
    return los, rng.uniform(0.4, 1.5, n)


# ---------------------------------------------------------------- threshold and p_bias


def test_detection_threshold_matches_the_published_table():
    # GIVEN Pfa = 6.666667e-5 (RTCA DO-208's 1/15000) and 3.3333e-7 (DO-229 FDE per sample)
    # THEN sqrt(chi2.isf(Pfa, dof)) equals L3 Navigation's table "Determination of thresholds
    # used in RAIM/FDE evaluations" (www.l3nav.com/gps_example_11.htm: normalised thresholds
    # 3.98792 ... and parity-bias inputs td 5.10383 ...) to 5e-4 (the table's 6-digit rounding
    # of Pfa shifts its 4th decimal)
    table_667e5 = {1: 3.98792, 2: 4.38539, 3: 4.68560, 4: 4.93879, 8: 5.72792, 16: 6.86000}
    for dof, ref in table_667e5.items():
        assert detection_threshold(dof, 6.666667e-5) == pytest.approx(ref, abs=5e-4)
    table_333e7 = {1: 5.10383, 2: 5.46152, 3: 5.73854, 4: 5.97522, 10: 7.03383}
    for dof, ref in table_333e7.items():
        assert detection_threshold(dof, 3.3333e-7) == pytest.approx(ref, abs=5e-4)
    # and the module's constants are that pair
    assert P_FA == pytest.approx(3.3333e-7, rel=1e-4) and P_MD == 1e-3


def test_p_bias_one_dof_matches_the_closed_form():
    # GIVEN one degree of freedom: sqrt(WSSE) = |z + sqrt(lambda)|, z ~ N(0, 1), so the miss
    # probability is Phi(T - p) - Phi(-T - p) (no non-central chi-square involved)
    t = detection_threshold(1)

    def miss(p):
        return stats.norm.cdf(t - p) - stats.norm.cdf(-t - p) - P_MD

    ref = optimize.bisect(miss, t, t + 10.0, xtol=1e-12)
    # (and scipy.stats.ncx2, another route to the same CDF, agrees that p_bias misses Pmd)
    assert stats.ncx2.cdf(t * t, 1, p_bias(1) ** 2) == pytest.approx(P_MD, rel=1e-6)
    # THEN the module's root (scipy.special.chndtr, bisection) gives the same p_bias to 1e-7
    assert p_bias(1) == pytest.approx(ref, abs=1e-7)
    assert ref == pytest.approx(8.1938, abs=1e-3)  # ~ T + z(1 - Pmd) = 5.1036 + 3.0902


@pytest.mark.parametrize("dof", [2, 4])
def test_p_bias_matches_a_monte_carlo(dof):
    # GIVEN WSSE = |z + p e_1|^2 with z ~ N(0, I_dof) (seeded, 400 000 draws) and p = p_bias
    rng = np.random.default_rng(40 + dof)
    n = 400_000
    z = rng.standard_normal((n, dof))
    z[:, 0] += p_bias(dof)
    missed = np.mean((z**2).sum(axis=1) < detection_threshold(dof) ** 2)
    # THEN the share of missed detections is Pmd = 1e-3 within 4 binomial sigmas (+-0.2e-3)
    sd = math.sqrt(P_MD * (1 - P_MD) / n)
    assert abs(missed - P_MD) < 4 * sd


# ---------------------------------------------------------------- snapshot level


def _brute_force_pl(los: np.ndarray, sigma: np.ndarray) -> tuple[float, float]:
    """For each satellite: bisection on the bias b that drives the test statistic's
    non-centrality (WSSE of the bias alone, from a weighted least-squares solve) to p_bias^2,
    then the position error that bias causes (the same solve); the largest over satellites."""
    n = len(sigma)
    g = np.column_stack([-los, np.ones(n)])
    sw = 1.0 / sigma
    target = p_bias(n - 4) ** 2

    def solve(y):
        x, *_ = np.linalg.lstsq(g * sw[:, None], y * sw, rcond=None)
        r = (y - g @ x) * sw
        return x, float(r @ r)

    h_best = v_best = 0.0
    for i in range(n):
        e = np.zeros(n)
        e[i] = 1.0
        b = optimize.bisect(lambda b, e=e: solve(b * e)[1] - target, 0.0, 1e4, xtol=1e-10)
        x, _ = solve(b * e)
        h_best, v_best = max(h_best, math.hypot(x[0], x[1])), max(v_best, abs(x[2]))
    return h_best, v_best


@pytest.mark.parametrize("n,seed", [(5, 1), (7, 2), (10, 3)])
def test_snapshot_pl_matches_the_brute_force(n, seed):
    # GIVEN a seeded geometry of n satellites with unequal sigmas
    los, sigma = _geometry(n, seed)
    # WHEN the slope-based levels are computed (k = 0: the faulted term alone)
    pl = snapshot_protection_levels(los, sigma, k_h=0.0, k_v=0.0)
    h_ref, v_ref = _brute_force_pl(los, sigma)
    # THEN they equal the brute force to 1e-6 relative (bisection to 1e-10 m)
    assert pl.hpl_m == pytest.approx(h_ref, rel=1e-6)
    assert pl.vpl_m == pytest.approx(v_ref, rel=1e-6)
    # AND with the fault-free term it is the larger of that and K * sigma of the LS solution
    full = snapshot_protection_levels(los, sigma)
    assert full.hpl_m == pytest.approx(max(h_ref, full.hpl_fault_free_m), rel=1e-6)
    assert full.vpl_m == pytest.approx(max(v_ref, full.vpl_fault_free_m), rel=1e-6)


def test_fewer_than_five_satellites_is_not_available():
    # GIVEN 4 satellites (no redundancy) THEN both levels are inf (not available)
    los, sigma = _geometry(4, 7)
    pl = snapshot_protection_levels(los, sigma)
    assert math.isinf(pl.hpl_m) and math.isinf(pl.vpl_m) and pl.n_sats == 4


# ---------------------------------------------------------------- filter level


def test_filter_pl_is_k_times_sigma_on_a_known_covariance():
    # GIVEN cov with sigma_E 2, sigma_N 1 uncorrelated, sigma_U 3 (m)
    p = np.diag([4.0, 1.0, 9.0])
    f = filter_protection_levels(p)
    # THEN d_major = 2 and HPL = 6.0 * 2, VPL = 5.33 * 3 (DO-229D App. J), exact to 1e-12
    assert (K_H_PA, K_V_PA) == (6.0, 5.33)
    assert f.hpl_m == pytest.approx(12.0, abs=1e-12)
    assert f.vpl_m == pytest.approx(15.99, abs=1e-12)
    # GIVEN a correlated horizontal block [[3, 1], [1, 3]] (eigenvalues 4 and 2)
    p = np.array([[3.0, 1.0, 0.0], [1.0, 3.0, 0.0], [0.0, 0.0, 1.0]])
    # THEN d_major = sqrt(4) = 2 (the semi-major axis), HPL = 12
    assert filter_protection_levels(p).hpl_m == pytest.approx(12.0, abs=1e-12)


# ---------------------------------------------------------------- alarm


def test_alarm_changes_once_per_transition_with_its_texts():
    # GIVEN GBAS CAT I (VAL 10 m) and levels 8, 12, 13, 9 m vertical (HPL 5 m)
    lim = alert_limits("GBAS-CAT-I")
    assert (lim.hal_m, lim.val_m) == (40.0, 10.0)
    assert (OPERATIONS["LPV-200"].hal_m, OPERATIONS["LPV-200"].val_m) == (40.0, 35.0)
    mon = IntegrityMonitor(lim)
    alarm = IntegrityAlarm(lim)
    texts = []
    for k, sig_u in enumerate([8.0, 12.0, 13.0, 9.0]):
        cov = np.diag([0.1, 0.1, (sig_u / K_V_PA) ** 2])
        mon.on_epoch(float(k), SnapshotPL(0.0, 0.0, 8))  # a snapshot that never dominates
        texts.append([(c.axis, c.on, c.text) for c in alarm.update(mon.levels(float(k), cov))])
    # THEN one alarm at 12 m, none at 13 m (still on), one clear at 9 m
    assert texts[0] == [] and texts[2] == []
    assert texts[1] == [("v", True, "integrity alarm: VPL 12.0 m > VAL 10 m")]
    assert texts[3] == [("v", False, "integrity: VPL 9.0 m within VAL 10 m")]
    # AND a snapshot older than its hold is not available: PL inf, both axes alarmed
    pl = mon.levels(3.0 + 1.6, np.diag([0.1, 0.1, 0.1]))
    assert math.isinf(pl.hpl_m) and math.isinf(pl.vpl_m)
    assert {c.axis for c in alarm.update(pl)} == {"h", "v"}
    assert alarm.flags == {"hpl_alarm", "vpl_alarm"}


# ---------------------------------------------------------------- a slow ramp, both estimators

RAMP_T0_S, RAMP_RATE_MPS, RAMP_MAX_M = 20.0, 0.1, 10.0


def _ramped_run(n_sats: int, seed: int):
    run = simulate(SimConfig(seed=seed, duration_s=RAMP_T0_S + RAMP_MAX_M / RAMP_RATE_MPS + 10.0,
                             imu_rate_hz=100, n_sats=n_sats))
    prn = next(iter(run.gnss.values())).sats[0].prn
    out = {}
    for k, ep in run.gnss.items():
        b = min(RAMP_MAX_M, RAMP_RATE_MPS * max(0.0, run.t_rel_s[k] - RAMP_T0_S))
        out[k] = dataclasses.replace(ep, sats=tuple(
            dataclasses.replace(s, pseudorange_m=s.pseudorange_m + b) if s.prn == prn else s
            for s in ep.sats))
    run.gnss = out
    return run, prn


def _run_with_levels(name: str, run, limits, every: int = 10):
    """The estimator driven as the node drives it, with the node's integrity code
    (``snapshot_for_epoch`` at each epoch, ``IntegrityMonitor.levels`` on the output grid)."""
    est = make_estimator(name, EstimatorConfig(), *ORIGIN)
    mon, alarm = IntegrityMonitor(limits, 1.5), IntegrityAlarm(limits)
    rows, touched = [], []
    for k, imu in enumerate(run.imu):
        est.predict(imu)
        ep = run.gnss.get(k)
        if ep is not None:
            recs = est.fuse_gnss(ep)
            touched += [r for r in recs if r.rejected or not r.fused]
            mon.on_epoch(ep.t_s, snapshot_for_epoch(ep, recs, est.solution(),
                                                    run.tangent.r_enu_ecef))
        if k % every == 0:
            sol = est.solution()
            if "initialising" in sol.flags:
                continue
            pl = mon.levels(imu.t_s, sol.pos_cov_enu_m2)
            on = any(c.on for c in alarm.update(pl))
            err = run.tangent.pos_enu(sol.pos_ecef_m) - run.pos_enu_m[k]
            rows.append((run.t_rel_s[k], math.hypot(err[0], err[1]), abs(err[2]), pl.hpl_m,
                         pl.vpl_m, on, sol.sats_excluded))
    return rows, touched


@pytest.mark.parametrize("name", ["ekf", "complementary"])
def test_pl_bounds_the_error_through_a_slow_10m_ramp_until_the_alarm(name):
    # GIVEN 6 satellites (seed 3), LPV-200 limits, and from 20 s a pseudorange ramp of 0.1 m/s on
    # one satellite up to 10 m (held) -- slow enough to stay under the innovation gates a while
    lim = alert_limits("LPV-200")
    run, prn = _ramped_run(6, 3)
    # WHEN the estimator runs with the node's protection levels
    rows, touched = _run_with_levels(name, run, lim)
    t = np.array([r[0] for r in rows])
    first_ok = next(i for i, r in enumerate(rows) if r[3] <= lim.hal_m and r[4] <= lim.val_m)
    alarm_at = next((i for i, r in enumerate(rows) if i > first_ok and r[5]), len(rows))
    span = slice(first_ok, alarm_at)
    h, v = np.array([r[1] for r in rows[span]]), np.array([r[2] for r in rows[span]])
    hpl, vpl = np.array([r[3] for r in rows[span]]), np.array([r[4] for r in rows[span]])
    # THEN from the first available level to the alarm (or the end) every error is inside its
    # level (no tolerance: a bound is a bound), and the levels are available (<= AL) there ...
    assert t[alarm_at - 1] >= RAMP_T0_S + 30.0  # the bound is checked through the ramp
    assert np.all(h <= hpl) and np.all(v <= vpl)
    assert np.all(hpl <= lim.hal_m) and np.all(vpl <= lim.val_m)
    # ... so no sample is misleading, let alone hazardously misleading ...
    assert float(np.max(v / vpl)) < 1.0 and float(np.max(h / hpl)) < 1.0
    # ... and the fault did reach the estimator's detector (the test bites: the ramped satellite
    # rejected or excluded at some epoch)
    assert any(r.source == f"pr:G{prn:02d}" for r in touched) or any(
        prn in r[6] for r in rows)


def test_alarm_is_armed_once_available_and_clears_with_hysteresis():
    # GIVEN GBAS CAT I (VAL 10 m); the filter converging from start: VPL 30, 12, 9.0, then a
    # level hovering at the limit (10.2, 9.7, 10.1) and finally 9.0 m
    lim = alert_limits("GBAS-CAT-I")
    mon = IntegrityMonitor(lim)
    alarm = IntegrityAlarm(lim)
    out = []
    for k, v in enumerate([30.0, 12.0, 9.0, 10.2, 9.7, 10.1, 9.0]):
        mon.on_epoch(float(k), SnapshotPL(0.0, 0.0, 8))
        pl = mon.levels(float(k), np.diag([0.1, 0.1, (v / K_V_PA) ** 2]))
        out.append([(c.axis, c.on) for c in alarm.update(pl)])
    # THEN not yet available at start is flagged but not alarmed (no text), first availability
    # is announced, the loss at 10.2 m is one alarm, 9.7 m (above 0.95 x VAL) does not clear it,
    # 9.0 m does
    assert out[0] == [] and out[1] == [] and alarm.h_alarm is False
    assert out[2] == [("v", False)]
    assert out[3] == [("v", True)] and out[4] == [] and out[5] == []
    assert out[6] == [("v", False)]
