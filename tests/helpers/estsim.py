"""Deterministic sensor simulator for the estimator tests (seeded numpy Generator, no bus).

A trajectory flown in the Earth-fixed ENU frame of the origin (the same frame and Earth model as
nav_computer/ins/earth.py): 50 m/s, an S-turn in heading (coordinated bank) and a gentle climb /
descent.  The IMU senses rates w.r.t. inertial space (Earth rate included) and specific force
f = a + 2 w_ie x v - g(p), with constant biases drawn from the grade's sigmas, white noise,
inclinometers that sense the specific-force direction (so they are corrupted by linear
acceleration, seed III.C.1) and a noisy heading.  Satellites move on straight lines at ~3 km/s
about 22,000 km away; pseudoranges = range to the antenna + a two-state receiver clock (seed eq.
2.26, crystal S1, S2) + white noise, with optional step faults and outages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from archytas.frames import C_MPS, TangentPlane
from nav_computer.estimators.hatch import L1_WAVELENGTH_M
from nav_computer.ins.earth import LocalLevelEarth
from nav_computer.ins.seed_ins import dcm_body_to_enu
from nav_computer.types import GnssEpoch, ImuSample, SatObservation

T0_GPS_S = 1_400_000_000.0
ORIGIN = (math.radians(36.59), math.radians(-121.87), 10.0)  # near Monterey


@dataclass(frozen=True)
class SimConfig:
    seed: int = 1
    duration_s: float = 60.0
    imu_rate_hz: float = 200.0
    gnss_rate_hz: float = 1.0
    n_sats: int = 8
    pr_sigma_m: float = 0.5
    accel_bias_sigma_mps2: float = 1.0e-2
    gyro_bias_sigma_radps: float = 5.0e-6
    accel_noise_mps2_rthz: float = 1.0e-3
    gyro_noise_radps_rthz: float = 3.0e-5
    incl_noise_rad: float = 0.005
    heading_noise_rad: float = 0.01
    clock_s1_s: float = 4e-19
    clock_s2_per_s: float = 1.58e-18
    lever_arm_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    step_prn: int | None = None
    step_t_s: float = 0.0  # since start
    step_m: float = 0.0
    outage: tuple[float, float] | None = None  # (start, end) since start: no epochs
    turn_amp_rad: float = 0.3
    climb_amp_mps: float = 3.0
    # range-rate noise 1-sigma of a Doppler on every satellite (None: no Doppler); the antenna
    # velocity is the CG's (exact with a zero lever arm)
    doppler_sigma_mps: float | None = None
    clock_jump: tuple[float, float] | None = None  # (since start, metres): a receiver clock step
    clock_jump_announced: bool = False  # the jump's epoch carries the receiver's clkReset
    # single-differenced L1 carrier (the RTK estimator's input): range + clock + lambda N_i +
    # white noise of this 1-sigma (None: no carrier); N_i an integer drawn per satellite
    carrier_sigma_m: float | None = None
    # (prn, since start, cycles): a slip the receivers did not flag (same arc)
    carrier_slip: tuple[int, float, float] | None = None
    # (prn, since start): the receivers flag a loss of lock (a new arc, a new N_i)
    carrier_new_arc: tuple[int, float] | None = None
    # a time-correlated code error per satellite (first-order Gauss-Markov: multipath), given to
    # the estimator as SatObservation.sigma_correlated_m
    pr_corr_sigma_m: float = 0.0
    pr_corr_tau_s: float = 100.0


@dataclass
class SimRun:
    cfg: SimConfig
    imu: list[ImuSample]
    gnss: dict[int, GnssEpoch]  # IMU sample index -> epoch at that sample time
    t_rel_s: np.ndarray
    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray
    euler_rad: np.ndarray
    tangent: TangentPlane = field(repr=False)


def _kinematics(t: np.ndarray, cfg: SimConfig):
    V = 50.0
    w_turn = 2 * math.pi / 40.0
    w_climb = 2 * math.pi / 20.0
    # starts wings level (no turn rate at t = 0), so the first inclinometer reading is a fair
    # alignment; the S-turn then banks to ~13 deg
    yaw = math.radians(45.0) + cfg.turn_amp_rad * (1.0 - np.cos(w_turn * t))
    yaw_d = cfg.turn_amp_rad * w_turn * np.sin(w_turn * t)
    yaw_dd = cfg.turn_amp_rad * w_turn**2 * np.cos(w_turn * t)
    vu = cfg.climb_amp_mps * np.sin(w_climb * t)
    vu_d = cfg.climb_amp_mps * w_climb * np.cos(w_climb * t)
    vel = np.stack([V * np.sin(yaw), V * np.cos(yaw), vu], axis=-1)
    acc = np.stack([V * np.cos(yaw) * yaw_d, -V * np.sin(yaw) * yaw_d, vu_d], axis=-1)
    return vel, acc, yaw, yaw_d, yaw_dd, vu, vu_d


def _euler(t: np.ndarray, cfg: SimConfig, g0: float) -> np.ndarray:
    vel, _, yaw, yaw_d, *_ = _kinematics(t, cfg)
    pitch = np.arctan2(vel[:, 2], 50.0)
    roll = np.arctan(50.0 * yaw_d / g0)
    return np.stack([roll, pitch, yaw], axis=-1)


def simulate(cfg: SimConfig) -> SimRun:
    rng = np.random.default_rng(cfg.seed)
    lat0, lon0, alt0 = ORIGIN
    tangent = TangentPlane(lat0, lon0, alt0)
    earth = LocalLevelEarth(lat0, lon0, alt0)
    gravity = earth.gravity_fn()
    g0 = earth.g0_mps2
    wie = np.array(earth.omega_ie_enu_radps)
    dt = 1.0 / cfg.imu_rate_hz
    n = int(round(cfg.duration_s * cfg.imu_rate_hz)) + 1
    t = np.arange(n) * dt
    vel, acc, *_ = _kinematics(t, cfg)
    # position: cumulative integral of the analytic velocity on a 4x finer grid (Simpson)
    fine = np.arange(4 * (n - 1) + 1) * (dt / 4)
    vf, *_ = _kinematics(fine, cfg)
    seg = (vf[0:-1:2] + 4 * vf[1::2] + vf[2::2]) * (dt / 12)  # each covers dt/2
    pos_f = np.vstack([np.zeros(3), np.cumsum(seg, axis=0)])
    pos = pos_f[::2] + np.array([0.0, 0.0, 300.0])
    eul = _euler(t, cfg, g0)
    h = 1e-5
    eul_d = (_euler(t + h, cfg, g0) - _euler(t - h, cfg, g0)) / (2 * h)
    ba = rng.normal(0.0, cfg.accel_bias_sigma_mps2, 3)
    bg = rng.normal(0.0, cfg.gyro_bias_sigma_radps, 3)
    sa = cfg.accel_noise_mps2_rthz / math.sqrt(dt)
    sg = cfg.gyro_noise_radps_rthz / math.sqrt(dt)
    imu: list[ImuSample] = []
    lever = np.array(cfg.lever_arm_body_m)
    ant = np.empty_like(pos)
    for k in range(n):
        r, p, y = eul[k]
        rd, pd, yd = eul_d[k]
        c = np.array(dcm_body_to_enu(r, p, y))
        w_b = np.array([rd - yd * math.sin(p),
                        pd * math.cos(r) + yd * math.sin(r) * math.cos(p),
                        -pd * math.sin(r) + yd * math.cos(r) * math.cos(p)]) + c.T @ wie
        f_enu = acc[k] + 2.0 * np.cross(wie, vel[k]) - np.array(gravity(*pos[k]))
        f_b = c.T @ f_enu
        ant[k] = pos[k] + c @ lever
        am = f_b + ba + rng.normal(0.0, sa, 3)
        gm = w_b + bg + rng.normal(0.0, sg, 3)
        incl_r = math.atan2(-f_b[1], -f_b[2]) + rng.normal(0.0, cfg.incl_noise_rad)
        incl_p = (math.atan2(f_b[0], math.hypot(f_b[1], f_b[2]))
                  + rng.normal(0.0, cfg.incl_noise_rad))
        hdg = y + rng.normal(0.0, cfg.heading_noise_rad)
        imu.append(ImuSample(T0_GPS_S + t[k], dt if k else 0.0, am, gm, incl_r, incl_p, hdg))
    # satellites: spread in azimuth, elevations 15..80 deg
    az = np.radians(np.linspace(0, 360, cfg.n_sats, endpoint=False) + 17.0)
    el = np.radians(np.array([15, 70, 35, 55, 25, 80, 45, 30, 60, 20, 40, 65])[: cfg.n_sats])
    los0 = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=-1)
    sat0 = los0 * 22.0e6
    vdir = np.cross(los0, rng.normal(size=(cfg.n_sats, 3)))
    sat_v = vdir / np.linalg.norm(vdir, axis=1, keepdims=True) * 3000.0
    prns = [3 + 2 * i for i in range(cfg.n_sats)]
    q_c, q_d = C_MPS**2 * cfg.clock_s1_s, C_MPS**2 * cfg.clock_s2_per_s
    clk, drift = 1000.0, 0.5
    gnss: dict[int, GnssEpoch] = {}
    crng = np.random.default_rng([cfg.seed, 77])  # the carrier's own stream (others unchanged)
    mrng = np.random.default_rng([cfg.seed, 78])  # the correlated code error's
    mp = mrng.normal(0.0, cfg.pr_corr_sigma_m, cfg.n_sats)
    amb = crng.integers(-500_000, 500_000, cfg.n_sats)  # integer cycles
    amb2 = crng.integers(-500_000, 500_000, cfg.n_sats)  # after a flagged loss of lock
    step_k = int(round(cfg.imu_rate_hz / cfg.gnss_rate_hz))
    last_t = 0.0
    for k in range(step_k, n, step_k):
        tk = t[k]
        tau = tk - last_t
        qd = np.array([[q_c * tau + q_d * tau**3 / 3, q_d * tau**2 / 2],
                       [q_d * tau**2 / 2, q_d * tau]])
        w = rng.multivariate_normal(np.zeros(2), qd)
        clk, drift = clk + drift * tau + w[0], drift + w[1]
        last_t = tk
        noise = rng.normal(0.0, cfg.pr_sigma_m, cfg.n_sats)
        if cfg.pr_corr_sigma_m > 0.0:
            phi = math.exp(-tau / cfg.pr_corr_tau_s)
            mp = phi * mp + math.sqrt(1.0 - phi * phi) * mrng.normal(0.0, cfg.pr_corr_sigma_m,
                                                                     cfg.n_sats)
            noise = noise + mp
        if cfg.outage is not None and cfg.outage[0] <= tk < cfg.outage[1]:
            continue
        obs = []
        for i in range(cfg.n_sats):
            s_enu = sat0[i] + sat_v[i] * tk
            pr = float(np.linalg.norm(s_enu - ant[k]) + clk + noise[i])
            if cfg.clock_jump is not None and tk >= cfg.clock_jump[0]:
                pr += cfg.clock_jump[1]
            if cfg.step_prn == prns[i] and tk >= cfg.step_t_s:
                pr += cfg.step_m
            dop_hz = None
            if cfg.doppler_sigma_mps is not None:
                e = (s_enu - ant[k]) / np.linalg.norm(s_enu - ant[k])
                rr = float(e @ (sat_v[i] - vel[k])) + drift + rng.normal(0.0, cfg.doppler_sigma_mps)
                dop_hz = -rr / L1_WAVELENGTH_M
            carrier: dict = {}
            if cfg.carrier_sigma_m is not None:
                new_arc = (cfg.carrier_new_arc is not None and cfg.carrier_new_arc[0] == prns[i]
                           and tk >= cfg.carrier_new_arc[1])
                n_i = float(amb2[i] if new_arc else amb[i])
                if cfg.carrier_slip is not None and cfg.carrier_slip[0] == prns[i] \
                        and tk >= cfg.carrier_slip[1]:
                    n_i += cfg.carrier_slip[2]
                rng_i = float(np.linalg.norm(s_enu - ant[k]))
                carrier = {
                    "carrier_sd_m": rng_i + clk + L1_WAVELENGTH_M * n_i
                    + float(crng.normal(0.0, cfg.carrier_sigma_m)),
                    "carrier_sd_sigma_m": cfg.carrier_sigma_m,
                    "carrier_arc": 2 if new_arc else 1,
                }
            obs.append(
                SatObservation(
                    prns[i],
                    tangent.pos_ecef(s_enu),
                    tangent.vec_ecef(sat_v[i]),
                    pr,
                    math.hypot(cfg.pr_sigma_m, cfg.pr_corr_sigma_m),
                    float(el[i]),
                    doppler_hz=dop_hz,
                    sigma_correlated_m=cfg.pr_corr_sigma_m,
                    **carrier,
                )
            )
        announced = (cfg.clock_jump_announced and cfg.clock_jump is not None
                     and tk >= cfg.clock_jump[0] and not any(
                         e.clock_reset for e in gnss.values() if e is not None))
        gnss[k] = GnssEpoch(T0_GPS_S + tk, tuple(obs), True, 2.0, clock_reset=announced)
    return SimRun(cfg, imu, gnss, t, pos, vel, eul, tangent)


@dataclass
class RunResult:
    t_rel_s: np.ndarray
    err_enu_m: np.ndarray  # estimate - truth (body point)
    cov_enu_m2: np.ndarray  # (k, 3, 3)
    vel_err_enu_mps: np.ndarray
    vel_cov_enu: np.ndarray
    flags: list[frozenset]
    excluded: list[tuple[int, ...]]
    records: list


def run_estimator(est, run: SimRun, every: int = 20) -> RunResult:
    ts, errs, covs, verrs, vcovs, flags, excl, recs = [], [], [], [], [], [], [], []
    for k, imu in enumerate(run.imu):
        est.predict(imu)
        ep = run.gnss.get(k)
        if ep is not None:
            recs.extend(est.fuse_gnss(ep))
        if k % every == 0:
            sol = est.solution()
            ts.append(run.t_rel_s[k])
            errs.append(run.tangent.pos_enu(sol.pos_ecef_m) - run.pos_enu_m[k])
            verrs.append(run.tangent.vec_enu(sol.vel_ecef_mps) - run.vel_enu_mps[k])
            covs.append(sol.pos_cov_enu_m2)
            vcovs.append(sol.vel_cov_enu_m2ps2)
            flags.append(sol.flags)
            excl.append(sol.sats_excluded)
    return RunResult(np.array(ts), np.array(errs), np.array(covs), np.array(verrs), np.array(vcovs),
                     flags, excl, recs)
