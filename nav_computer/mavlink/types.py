"""The values the node hands to its MAVLink output: its health (``NavStatus``: HEARTBEAT,
SYS_STATUS, ESTIMATOR_STATUS, ...) and one GNSS epoch's fix (``GpsRaw``: GPS_RAW_INT, GPS2_RAW),
and the ESTIMATOR_STATUS flags derived from the health."""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav2


@dataclass(frozen=True)
class NavStatus:
    """What the node knows about its own health, for HEARTBEAT / SYS_STATUS / ESTIMATOR_STATUS."""

    mode: str  # one of MODES
    imu_healthy: bool
    gps_healthy: bool
    ahrs_healthy: bool
    comm_errors: int = 0
    drop_rate: float = 0.0  # fraction of frames rejected, recent
    pr_test_ratio_max: float = 0.0  # largest pseudorange test ratio of the last epoch
    sat_excluded: bool = False
    # wire / sensor health (every degraded state flagged, cleared on recovery)
    accel_healthy: bool | None = None  # None: as imu_healthy
    gyro_healthy: bool | None = None
    imu_lost: bool = False  # no IMU sample for > imu_lost_after_s (sim)
    gnss_lost: bool = False  # no rover epoch for > 1.5 epoch intervals
    dgps_stale: bool = False  # corrections older than dgps_max_age_s (after some were received)
    mag_healthy: bool | None = None  # heading reference (MAV_SYS_STATUS_SENSOR_3D_MAG)
    # vibration metrics (nav_computer.estimators.checks.imu: high-passed per-axis sigma)
    vibration_accel_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vibration_gyro_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vibration_high: bool = False
    accel_clipping: int = 0  # samples with the accelerometer saturated
    # protection levels (nav_computer.integrity; NaN: not computed yet, inf: not available) and
    # the alarm per axis (PL over the operation's alert limit)
    hpl_m: float = math.nan
    vpl_m: float = math.nan
    hpl_alarm: bool = False
    vpl_alarm: bool = False


@dataclass(frozen=True)
class GpsRaw:
    """One GNSS epoch as GPS_RAW_INT / GPS2_RAW / NAMED_VALUE_INT carry it."""

    fix_type: int  # GPS_FIX_TYPE_*
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    alt_ellipsoid_m: float
    hdop: float
    vdop: float
    ground_speed_mps: float
    cog_deg: float
    satellites: int
    h_acc_m: float
    v_acc_m: float
    vel_acc_mps: float
    dgps_numch: int = 0  # satellites whose pseudorange carried a DGPS correction
    dgps_age_s: float | None = None  # age of the newest corrections (None: never received)
    sats_used: int = 0  # fused by the estimator at this epoch
    sats_excluded: int = 0  # excluded by the integrity checks


def estimator_flags(st: NavStatus) -> int:
    """ESTIMATOR_STATUS.flags from the node's health (PX4 EKF2's meaning of the bits):
    attitude / velocity / relative position while the INS runs on a live IMU; the absolute
    position bits only with a GNSS fix fused (dgps / standalone, rover epochs arriving);
    ``PRED_POS_HORIZ_REL`` alone (no ``POS_HORIZ_ABS``) while coasting on the INS;
    ``GPS_GLITCH`` while a satellite is excluded; ``ACCEL_ERROR`` when the IMU stream is lost
    or its status is bad (the solution then coasts on the last sample).  The flags are the
    estimator's health (PX4's meaning); an operation's integrity availability (a protection
    level over its alert limit) is announced apart: STATUSTEXT, NAMED_VALUE_FLOAT HPL / VPL and
    the nav csv's flags, so a level near the limit does not make the estimate look unhealthy."""
    flags = 0
    imu_ok = st.imu_healthy and not st.imu_lost
    if st.ahrs_healthy and imu_ok and st.gyro_healthy is not False:
        flags |= (mav2.ESTIMATOR_ATTITUDE | mav2.ESTIMATOR_VELOCITY_HORIZ
                  | mav2.ESTIMATOR_VELOCITY_VERT | mav2.ESTIMATOR_POS_HORIZ_REL
                  | mav2.ESTIMATOR_PRED_POS_HORIZ_REL)
        if st.mode in ("dgps", "standalone") and not st.gnss_lost:
            flags |= (mav2.ESTIMATOR_POS_HORIZ_ABS | mav2.ESTIMATOR_PRED_POS_HORIZ_ABS
                      | mav2.ESTIMATOR_POS_VERT_ABS)
    if st.sat_excluded:
        flags |= mav2.ESTIMATOR_GPS_GLITCH
    if not imu_ok or st.accel_healthy is False:
        flags |= mav2.ESTIMATOR_ACCEL_ERROR
    return flags


