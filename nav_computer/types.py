"""Types that flow inside the navigation computer, between drivers, the fusion time horizon and
the estimators (the PX4 EKF2 split: predict, per-sensor control, fuse, checks).

All times are *measurement* times on the bench clock: ``t_s`` is GPS seconds since the GPS epoch
(``GPSTime.seconds``) so that CAN sample times and GNSS epochs share one axis.  Positions are
ECEF unless the name says otherwise; the tangent plane is ENU with the scenario origin.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class ImuSample:
    """One IMU sample decoded from the CAN frames of one sample time (body axes FRD)."""

    t_s: float
    dt_s: float  # time since the previous sample
    accel_body_mps2: np.ndarray  # specific force (3,)
    gyro_body_radps: np.ndarray  # angular rate (3,)
    incl_roll_rad: float  # inclinometer (corrupted by linear acceleration, seed III.C.1)
    incl_pitch_rad: float
    heading_rad: float  # heading reference (see emulators/imu_can docs for which)
    status_ok: bool = True


@dataclass(frozen=True)
class SatObservation:
    """One satellite of one epoch after DGPS correction (nav_computer/dgps.py)."""

    prn: int
    # at transmit time, rotated into the ECEF frame of reception (Sagnac)
    sat_pos_ecef_m: np.ndarray
    sat_vel_ecef_mps: np.ndarray
    pseudorange_m: float  # corrected (DGPS, or standalone with broadcast models)
    sigma_m: float  # 1-sigma of pseudorange_m as the nav computer models it
    elevation_rad: float
    doppler_hz: float | None = None
    carrier_cycles: float | None = None  # L1 carrier [cycles] with pseudorange_m's corrections
    # applied (so pseudorange_m - lambda * carrier_cycles is the receiver's code minus carrier)
    smoothed_pseudorange_m: float | None = None  # Hatch-filtered (seed V.D first step)
    cn0_dbhz: float = 45.0
    # the part of sigma_m that is correlated over minutes (multipath, atmosphere decorrelation,
    # orbit/clock): a filter averaging epochs does not average it down (a "consider" term)
    sigma_correlated_m: float = 0.0
    # single-differenced L1 carrier (rover minus the reference station's, ``dgps.carrier``):
    # rho + c (b_rover - b_base) + lambda (N_rover - N_base) + residuals, metres; None without a
    # usable base carrier or while the rover's half-cycle ambiguity is unresolved
    carrier_sd_m: float | None = None
    carrier_sd_sigma_m: float = 0.0  # its 1-sigma (white part: noise, carrier multipath)
    carrier_sd_corr_sigma_m: float = 0.0  # its correlated part (atmosphere over the baseline)
    # continuity of carrier_sd_m: changes whenever either receiver lost lock (a new ambiguity)
    carrier_arc: int = 0


@dataclass(frozen=True)
class GnssEpoch:
    t_s: float
    sats: tuple[SatObservation, ...]
    differential: bool  # True when DGPS corrections were applied
    correction_age_s: float | None
    # the receiver announced a clock reset at this epoch (RXM-RAWX recStat clkReset: u-blox
    # keeps its clock within +-0.5 ms by 1 ms jumps)
    clock_reset: bool = False


@dataclass
class InnovationRecord:
    """Filled by every fusion (PX4 EKF2's estimator_aid_source habit)."""

    t_s: float
    source: str  # e.g. "pr:G07"
    observation: float
    observation_variance: float
    innovation: float
    innovation_variance: float
    test_ratio: float  # innovation^2 / (gate^2 * innovation_variance)
    fused: bool
    rejected: bool


@dataclass(frozen=True)
class NavSolution:
    t_s: float
    pos_ecef_m: np.ndarray
    vel_ecef_mps: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    pos_cov_enu_m2: np.ndarray  # 3x3, in the local tangent plane
    vel_cov_enu_m2ps2: np.ndarray
    clock_bias_m: float = 0.0
    clock_drift_mps: float = 0.0
    # "coasting", "dgps", "standalone", ...
    flags: frozenset[str] = field(default_factory=frozenset)
    sats_used: tuple[int, ...] = ()
    sats_excluded: tuple[int, ...] = ()
    pos_vel_cov_enu_m2ps: np.ndarray | None = None  # 3x3 position-velocity cross-covariance


class Estimator(Protocol):
    """Same inputs, same outputs for every estimator (``--estimator``)."""

    name: str

    def predict(self, imu: ImuSample) -> None:
        """Propagate to ``imu.t_s`` with one IMU sample (at the delayed fusion horizon)."""

    def fuse_gnss(self, epoch: GnssEpoch) -> list[InnovationRecord]:
        """Fuse one epoch's pseudoranges at ``epoch.t_s`` (== the last predicted time)."""

    def solution(self) -> NavSolution:
        """State at the fusion horizon."""

    def set_config(self, config) -> None:
        """Apply a new ``EstimatorConfig`` from now on (MAVLink PARAM_SET): gates, noise
        densities and integrity settings at the next step, designs at the next epoch."""

    def mark_unmeasured(self, dt_s: float, accel_hold_s: float, gyro_hold_s: float) -> None:
        """The next ``dt_s`` of prediction runs on an input that was not measured (an IMU gap
        or a held sensor, unmeasured for ``*_hold_s`` so far): the covariance grows with it.
        An estimator without an IMU error model ignores it."""

    def unmeasured_s(self) -> float | None:
        """Total time predicted on unmeasured input (None: not modelled)."""

    def bias_estimates(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Accelerometer and gyro bias estimates (body, m/s^2 and rad/s); None if not
        estimated."""

    def raise_bias_uncertainty(self, accel_sigma_mps2: float, gyro_sigma_radps: float) -> bool:
        """Add these 1-sigma to the bias uncertainty (the IMU error model was contradicted);
        False when the estimator has no bias states."""

    def last_clock_jump_m(self) -> float:
        """The size of the newest receiver clock jump the estimator reset its clock for."""

    def report_extra(self, start_gps_s: float = 0.0) -> dict:
        """The estimator's own section(s) of the run's report ({} when it has none; the RTK
        estimator's fix state over time, sim seconds from ``start_gps_s``)."""
