"""The navigation computer's defaults for a scenario: node parameters from the scenario's
configuration, and the filter's IMU tuning from the installed IMU's datasheet
(``archytas.contracts.imu_datasheet``: what a real integrator reads off the sensor's data
sheet, never the emulator's model)."""

from __future__ import annotations

import math
from dataclasses import replace

from archytas.contracts.imu_datasheet import G0, datasheet
from archytas.scenario import Scenario
from nav_computer.estimators import EstimatorConfig
from nav_computer.estimators.checks.imu import ImuCheckConfig
from nav_computer.params import NavParams

# standalone pseudorange 1-sigma beyond receiver noise, by era (SA on in 1994: 5 m Gauss-Markov
# plus ephemeris/clock; SA off today: broadcast orbit and clock ~1.5 m) -- public facts
STANDALONE_SIGMA_BY_PROFILE = {"thesis-1994": 6.0, "modern": 1.5}
# each receiver's code noise from its datasheet, a floor under the wire's prStdev.  A 1994
# receiver reported no per-measurement sigma; its datasheet figure is the seed's receiver noise
# (1.5 m as calibrated to the seed's Table 3.1, archytas.gnss.profiles).  prStdev alone comes
# in factor-2 levels: the nearest to 1.5 m is 1.28 m, 15 % short, which made the thesis EKF's
# per-satellite NIS 1.26 (seed 1994 replay; 0.97 with the floor).  A modern receiver's prStdev
# is its own per-measurement estimate: no floor.
RX_CODE_SIGMA_BY_PROFILE = {"thesis-1994": 1.5, "modern": 0.0}


def _vec3(v) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return x, y, z


def default_params(sc: Scenario) -> tuple[NavParams, EstimatorConfig]:
    nav = NavParams(
        dgps_max_age_s=sc.nav.dgps_max_age_s,
        elev_mask_deg=sc.gnss.elevation_mask_deg,
        output_rate_hz=50.0,
        base_latency_s=sc.gnss.correction_latency_s,  # the datalink's nominal latency (configured)
        standalone_sigma_m=STANDALONE_SIGMA_BY_PROFILE.get(sc.gnss.profile, 5.0),
        rx_code_sigma_m=(float(sc.nav.rx_code_sigma_m) if sc.nav.rx_code_sigma_m is not None
                         else RX_CODE_SIGMA_BY_PROFILE.get(sc.gnss.profile, 0.0)),
        rtcm_to_mavlink=sc.nav.rtcm_to_mavlink,
    )
    est = imu_tuning(EstimatorConfig(gate_sigma=sc.nav.gate_sigma,
                                     lever_arm_body_m=_vec3(sc.aircraft.lever_arm_body_m)),
                     sc.imu.grade)
    return nav, est


def imu_check_config(grade: str, rate_hz: float) -> ImuCheckConfig:
    """Vibration thresholds never below 4x the per-sample white noise the installed IMU's
    datasheet implies (N sqrt(rate), what the metric reads on a clean sensor): the stated
    tactical-grade thresholds otherwise alarm on a noisier IMU in calm air."""
    d = datasheet(grade)
    cfg = ImuCheckConfig()
    k = 4.0 * math.sqrt(rate_hz)
    return replace(cfg, vibe_accel_mps2=max(cfg.vibe_accel_mps2, k * d.accel_noise_mps2_rthz),
                   vibe_gyro_radps=max(cfg.vibe_gyro_radps, k * d.gyro_noise_radps_rthz))


def imu_tuning(cfg: EstimatorConfig, grade: str) -> EstimatorConfig:
    """The filter's IMU noise never tighter than the installed IMU's datasheet: white noise
    densities as published; initial bias sigmas cover the turn-on bias (gyros) and, for the
    accelerometers, the misalignment acting on gravity too (a constant in level flight, which
    the bias states absorb); a sensing threshold (dead band: rates below it, the Earth's among
    them, are not seen) acts as a bias of up to the threshold that changes with the manoeuvre:
    initial sigma threshold / sqrt(3) (uniform) and a bias random walk reaching it in 100 s."""
    d = datasheet(grade)
    acc_bias = math.hypot(max(d.accel_turn_on_bias_mps2, d.accel_bias_instability_mps2),
                          d.misalignment_rad * G0)
    gyro_bias = max(d.gyro_turn_on_bias_radps, d.gyro_bias_instability_radps)
    acc_bias = math.hypot(acc_bias, d.accel_threshold_mps2 / math.sqrt(3.0))
    gyro_bias = math.hypot(gyro_bias, d.gyro_threshold_radps / math.sqrt(3.0))
    return replace(
        cfg,
        accel_bias_rw_mps2_rths=max(cfg.accel_bias_rw_mps2_rths, d.accel_threshold_mps2 / 10.0),
        gyro_bias_rw_radps_rths=max(cfg.gyro_bias_rw_radps_rths, d.gyro_threshold_radps / 10.0),
        accel_noise_mps2_rthz=max(cfg.accel_noise_mps2_rthz, d.accel_noise_mps2_rthz),
        gyro_noise_radps_rthz=max(cfg.gyro_noise_radps_rthz, d.gyro_noise_radps_rthz),
        accel_bias_sigma_mps2=max(cfg.accel_bias_sigma_mps2, acc_bias),
        gyro_bias_sigma_radps=max(cfg.gyro_bias_sigma_radps, gyro_bias))
