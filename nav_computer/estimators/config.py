"""Estimator parameters (one frozen dataclass; the nav computer exposes each field as a MAVLink
parameter, see ``EstimatorConfig.param_table``).

Units are in the names.  Defaults: gate and integrity values of PX4 EKF2 habit (5 sigma), the
seed's complementary-filter design (eq. 4.7, 4.9), the seed's crystal clock (eq. 2.30) and a
tactical-grade IMU (gyro bias ~1 deg/h, accelerometer bias ~1 mg).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

# The seed's sensor-noise covariance of eq. 4.9 (pseudoranges P1..P6, design units).
SEED_RV_DIAG: tuple[float, ...] = (0.11, 1.1, 0.28, 1.1, 0.11, 0.11)
# The seed's process-noise covariance of eq. 4.7: three accelerometer-bias integrators (1.0 each),
# clock difference S1 [s] and clock drift S2 [1/s] (the crystal clock of eq. 2.30).
SEED_RW_DIAG: tuple[float, ...] = (1.0, 1.0, 1.0, 4e-19, 1.58e-18)


@dataclass(frozen=True)
class EstimatorConfig:
    # --- shared -------------------------------------------------------------------------------
    gate_sigma: float = 5.0  # innovation gate (test ratio = nu^2 / (gate^2 S))
    use_accelerometers: bool = True  # the seed's "with / without accelerometers" (IV.C)
    lever_arm_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # GNSS antenna, body FRD
    use_carrier_smoothing: bool = False  # fuse SatObservation.smoothed_pseudorange_m when present
    hatch_window: int = 100  # Hatch filter length M (epochs), seed V.D first step
    pr_sigma_floor_m: float = 0.3  # lower bound on a pseudorange 1-sigma
    min_sats: int = 4
    # clock of the DGPS-corrected pseudoranges (rover minus base), seed eq. 2.26 / 2.30
    clock_s1_s: float = 4e-19
    clock_s2_per_s: float = 1.58e-18
    # --- integrity (checks.py) ----------------------------------------------------------------
    coast_after_s: float = 2.5  # no GNSS fused for this long -> "coasting"
    raim_enabled: bool = True
    raim_min_sats: int = 6  # residual FDE (detection + exclusion) needs >= 6 satellites
    raim_p_false_alarm: float = 1e-4  # per epoch, chi-square threshold of the residual test
    exclusion_hold_s: float = 30.0  # an excluded satellite stays out this long, then probation
    consistency_window: int = 20  # epochs averaged by the NIS consistency monitor
    # the NIS test's false-alarm probability per window, the RAIM's per-epoch 1e-4: the window
    # slides every epoch (~10 independent windows on a 200 s approach, looked at ~180 times):
    # 0.01 per window alarms in 32 % of simulated white consistent approaches (1e-4: 0.5 %,
    # tests/estimators/test_nis_consistency.py), and raised "NIS high" in 3 of 20 nominal
    # approach runs whose whole-run mean NIS was 0.98-0.99 (windows 1.36-1.38 against 1.30)
    consistency_p_false_alarm: float = 1e-4
    # per epoch (single-fault hypothesis); more = detected, not isolated
    raim_max_exclusions: int = 1
    clock_jump_min_m: float = 1.0  # a significant common-mode innovation above this = clock jump
    gnss_reset_after_s: float = 5.0  # GNSS/INS position disagreement this long -> reset to GNSS
    # (PX4 EKF2: GPS fusion timeout, then reset to GPS; the spoofer's weak point, by design)
    trend_window: int = 5  # epochs of the INS-vs-GNSS innovation trend (spoofing) test
    # its false-alarm probability per window, set from a continuity budget and not the RAIM's
    # 1e-4: ICAO Annex 10 allows 8e-6 continuity loss per 15 s of an LPV-200 approach for the
    # whole system, so one detector gets ~1e-6.  Its statistic is chi-square only for white
    # innovations; the ranges' correlated errors (multipath over minutes) fatten its tail: at
    # 1e-4 (threshold 21.1) it alarmed 4 s on seed 19 of the 20-seed approach campaign (T 21.9,
    # a correlated north error; 5,200 windows, 0.5 alarms expected at 1e-4 even if white).  At
    # 1e-6 (30.7) the catalogue's 0.5 m/s spoofer is seen 5 s after its onset instead of 4 s
    # (replayed run G: T 27.1 at +4 s, 45.4 at +5 s)
    trend_p_false_alarm: float = 1e-6
    flag_hold_s: float = 3.0  # one-off events (clock reset, reset to GNSS) stay flagged this long
    # Doppler (pseudorange-rate) velocity fusion (EKF): the snapshot velocity fix of the range
    # rates (drift a nuisance), 1-sigma per range rate (u-blox M8 0.05-0.1 Hz ~ 0.01-0.02 m/s,
    # x 2.5-5 for the antenna's lever-arm motion and receiver dynamics)
    use_doppler: bool = True
    doppler_sigma_mps: float = 0.05
    ins_error_hold_s: float = 5.0  # after an INS error is seen, GNSS/INS disagreement = INS's
    # --- IMU grade (EKF process noise; complementary reported accuracy) -----------------------
    accel_noise_mps2_rthz: float = 1.0e-3  # velocity random walk [m/s/sqrt(s)]
    gyro_noise_radps_rthz: float = 3.0e-5  # angle random walk [rad/sqrt(s)] (~0.1 deg/sqrt(h))
    accel_bias_sigma_mps2: float = 1.0e-2  # initial 1-sigma (~1 mg)
    gyro_bias_sigma_radps: float = 5.0e-6  # initial 1-sigma (~1 deg/h)
    accel_bias_rw_mps2_rths: float = 1.0e-5  # bias random walk [m/s^2/sqrt(s)]
    gyro_bias_rw_radps_rths: float = 1.0e-7  # bias random walk [rad/s/sqrt(s)]
    # --- EKF ----------------------------------------------------------------------------------
    ekf_cov_period_s: float = 0.02  # covariance prediction period (IMU samples accumulated)
    init_pos_sigma_m: float = 10.0
    init_vel_sigma_mps: float = 2.0
    init_tilt_sigma_rad: float = 0.05  # inclinometer alignment (corrupted in manoeuvres)
    init_yaw_sigma_rad: float = 0.1
    init_clock_sigma_m: float = 100.0
    init_clock_drift_sigma_mps: float = 1.0
    # --- RTK (estimators.rtk): integer ambiguity validation (RTKLIB defaults: ratio 3, fix
    # with >= 4 double differences; success rate 0.999: Verhagen & Teunissen's fixed-failure
    # practice, bootstrapped as a lower bound)
    rtk_ratio_threshold: float = 3.0
    rtk_min_success_rate: float = 0.999
    rtk_min_fixed: int = 4
    rtk_fix_and_hold: bool = False
    # correlation time of the code's correlated errors (``rtk._code_variance``): RTCA DO-229's
    # airborne multipath curve is for 100 s smoothed code; station multipath repeats over minutes
    rtk_code_corr_time_s: float = 100.0
    # --- complementary (the seed's design, chapter IV) ----------------------------------------
    comp_rw_accel_bias: float = 1.0  # eq. 4.7 first three diagonal entries
    comp_max_sats: int = 6  # the seed blends six pseudoranges; more -> best-geometry subset
    comp_rv_default: float = 0.28  # eq. 4.9 entry used for a satellite of a non-seed set
    comp_rv_diag: tuple[float, ...] | None = None  # explicit eq. 4.9 (seed geometry), by order
    comp_redesign_angle_rad: float = 0.05  # re-linearise when any line of sight turns this much
    comp_accel_error_psd_m2ps3: float = 4.0e-2  # u error (white) for the reported covariance
    comp_accel_bias_rw_m2ps5: float = 1.0e-4  # u error (bias walk) for the reported covariance
    comp_discretisation: str = "auto"  # "zoh" (eq. 4.3 at the IMU rate), "dare" (seed V.A), auto
    comp_zoh_max_radius: float = 0.95  # auto: ZOH only when its sampled loop is this stable
    ins_crossover_radps: float = 0.1  # seed INS: inclinometer / gyro complementary crossover

    @classmethod
    def param_table(cls) -> list[tuple[str, type]]:
        """(field name, type) of every parameter, for the MAVLink parameter protocol."""
        return [(f.name, type(getattr(cls(), f.name))) for f in fields(cls)]
